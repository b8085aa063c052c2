"""The control pair's scheduling: ``thread_priority``, SCHED_FIFO for every thread of a node's process.

A robot runs its control loop at a real-time priority so that nothing else on the machine delays a step: ros2_control's
``ros2_control_node`` has the same ``thread_priority`` parameter (SCHED_FIFO, or a warning and the default scheduler
when the system refuses it). The simulator and the controller take it as a read-only parameter, 0 (the default: the
default scheduler, nothing asked of the system) or 1-99. Every thread the process has is moved, the DDS threads that
take the messages in as well as the executor's, and the threads it starts later inherit the policy.

Linux grants SCHED_FIFO to a process with CAP_SYS_NICE (root) or an RLIMIT_RTPRIO at least the priority
(``ulimit -r``, or ``@realtime - rtprio 99`` in /etc/security/limits.conf). The kernel's real-time throttling (95 % of
each second by default, /proc/sys/kernel/sched_rt_runtime_us) keeps a runaway FIFO thread from taking a core whole.
The README ("the control pair at a robot's priority", under "The graph at a robot's rates") gives what it
changes, measured beside the bare echo.
"""

from __future__ import annotations

import os

__all__ = ["PRIORITY_RANGE", "apply_thread_priority", "process_threads"]

#: The priorities ``thread_priority`` takes: 0 = the default scheduler (SCHED_OTHER), 1-99 = SCHED_FIFO at it.
PRIORITY_RANGE = (0, 99)


def process_threads() -> list[int]:
    """The thread ids of this process (Linux: /proc/self/task)."""
    return sorted(int(t) for t in os.listdir("/proc/self/task"))


def apply_thread_priority(priority: int) -> str | None:
    """Put every thread of this process under SCHED_FIFO at ``priority`` (0: leave the scheduler alone).

    Returns None when it is in force (or 0 was asked), else why the system refused, with what would allow it; a
    refusal changes nothing (the threads moved before it get their own policy and priority back)."""
    lo, hi = PRIORITY_RANGE
    if not lo <= priority <= hi:
        raise ValueError(f"thread_priority must be {lo} (the default scheduler) to {hi} (SCHED_FIFO), got {priority}")
    if priority == 0:
        return None
    moved: list[tuple[int, int, int]] = []  # (thread, its policy before, its priority before)
    try:
        for tid in process_threads():
            try:
                before = (tid, os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:
                continue  # the thread ended meanwhile
            moved.append(before)
    except OSError as exc:
        for tid, policy, prio in moved:
            try:
                os.sched_setscheduler(tid, policy, os.sched_param(prio))
            except OSError:
                pass
        return (f"SCHED_FIFO at priority {priority} refused by the system ({exc.strerror or exc}): the node runs under "
                f"the default scheduler; allow it with CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority} "
                f"(`ulimit -r {priority}`, or rtprio in /etc/security/limits.conf)")
    return None
