"""The control pair's ``thread_priority`` (issue 21): SCHED_FIFO for every thread of a node's process, or a refusal
that says why and leaves the scheduler as it was. Each case that changes a scheduler runs in a child process, so that
pytest itself keeps the default one."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from fliptail_control.app.up import UpOptions
from fliptail_control.app.up_plan import make_plan
from fliptail_sim.ros import priority
from fliptail_sim.validation import ConfigError


def fifo_permitted(prio: int) -> bool:
    """Whether this system lets a process here take SCHED_FIFO at ``prio``, asked of the kernel by a child process
    directly (not through the code under test)."""
    probe = f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({prio}))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


_CHILD = r"""
import json, os, sys, threading
from fliptail_sim.ros.priority import apply_thread_priority
stop = threading.Event()
early = [threading.Thread(target=stop.wait) for _ in range(3)]
for t in early:
    t.start()
refused = apply_thread_priority(int(sys.argv[1]))
late = threading.Thread(target=stop.wait)
late.start()
tids = sorted(int(t) for t in os.listdir('/proc/self/task'))
seen = {str(t): [os.sched_getscheduler(t), os.sched_getparam(t).sched_priority] for t in tids}
stop.set()
print(json.dumps({"refused": refused, "seen": seen, "late": late.native_id}))
"""


def _child(prio: int) -> dict:
    import json

    out = subprocess.run([sys.executable, "-c", _CHILD, str(prio)], capture_output=True, text=True, check=True, timeout=60)
    return json.loads(out.stdout)


def test_zero_leaves_the_default_scheduler():
    got = _child(0)
    assert got["refused"] is None
    assert {tuple(v) for v in got["seen"].values()} == {(os.SCHED_OTHER, 0)}


def test_a_priority_moves_every_thread_and_those_started_later_or_says_why_not():
    got = _child(7)
    policies = {tuple(v) for v in got["seen"].values()}
    assert len(got["seen"]) >= 5  # the main thread, three before, one after
    if fifo_permitted(7):
        assert got["refused"] is None
        assert policies == {(os.SCHED_FIFO, 7)}, got  # the thread started after inherited it
        assert got["seen"][str(got["late"])] == [os.SCHED_FIFO, 7]
    else:
        assert "refused" in got["refused"] and "ulimit -r 7" in got["refused"], got
        assert policies == {(os.SCHED_OTHER, 0)}, got


def test_a_refusal_midway_moves_the_threads_back(monkeypatch):
    calls: list[tuple[int, int, int]] = []

    def fake(tid: int, policy: int, param: os.sched_param) -> None:
        if policy == os.SCHED_FIFO and len(calls) == 2:
            raise PermissionError(1, "Operation not permitted")
        calls.append((tid, policy, param.sched_priority))

    monkeypatch.setattr(priority, "process_threads", lambda: [11, 12, 13, 14])
    monkeypatch.setattr(os, "sched_setscheduler", fake)
    monkeypatch.setattr(os, "sched_getscheduler", lambda tid: os.SCHED_BATCH if tid == 12 else os.SCHED_OTHER)
    monkeypatch.setattr(os, "sched_getparam", lambda tid: os.sched_param(0))
    why = priority.apply_thread_priority(30)
    assert why is not None and "SCHED_FIFO at priority 30 refused" in why and "Operation not permitted" in why
    assert "RLIMIT_RTPRIO of at least 30" in why
    # each moved thread gets back what it had (12 ran under SCHED_BATCH)
    assert calls == [(11, os.SCHED_FIFO, 30), (12, os.SCHED_FIFO, 30), (11, os.SCHED_OTHER, 0), (12, os.SCHED_BATCH, 0)]


@pytest.mark.parametrize("bad", [-1, 100])
def test_a_priority_out_of_range_is_refused(bad):
    with pytest.raises(ValueError, match="0 \\(the default scheduler\\) to 99"):
        priority.apply_thread_priority(bad)
    with pytest.raises(ConfigError, match="--thread-priority"):
        make_plan(UpOptions(thread_priority=bad, mode="realtime"), environ={})


def test_up_gives_the_priority_to_the_control_pair_only():
    plan = make_plan(UpOptions(thread_priority=20, mode="realtime"), environ={})
    assert plan.sim_over["thread_priority"] == 20 and plan.controller["thread_priority"] == 20
    assert "thread_priority" not in plan.designer_over
    assert "thread_priority" not in make_plan(UpOptions(mode="realtime"), environ={}).sim_over


class _Node:
    """What declare_thread_priority asks of a node: a parameter's declaration and a logger."""

    def __init__(self, value: int) -> None:
        self.value, self.lines = value, []

    def declare_parameter(self, name, default, descriptor):
        assert name == "thread_priority" and default == 0 and descriptor.read_only
        return type("P", (), {"value": self.value})()

    def get_logger(self):
        node = self
        return type("L", (), {"warning": lambda _s, m: node.lines.append(("WARN", m)),
                              "info": lambda _s, m: node.lines.append(("INFO", m))})()


def test_a_node_refused_its_priority_says_so_and_reports_the_default_scheduler(monkeypatch):
    from fliptail_sim.ros import parameters

    monkeypatch.setattr(priority, "apply_thread_priority", lambda p: f"SCHED_FIFO at priority {p} refused by the system")
    node = _Node(20)
    assert parameters.declare_thread_priority(node) == (20, 0)
    assert node.lines == [("WARN", "SCHED_FIFO at priority 20 refused by the system")]
    assert parameters.priority_note(20, 0) == "thread_priority 20 refused by the system: the default scheduler"
    assert parameters.priority_note(20, 20) is None and parameters.priority_note(0, 0) is None


def test_a_node_granted_its_priority_says_so(monkeypatch):
    from fliptail_sim.ros import parameters

    monkeypatch.setattr(priority, "apply_thread_priority", lambda p: None)
    node = _Node(20)
    assert parameters.declare_thread_priority(node) == (20, 20)
    assert node.lines and node.lines[0][0] == "INFO" and "SCHED_FIFO at priority 20" in node.lines[0][1]
    quiet = _Node(0)
    assert parameters.declare_thread_priority(quiet) == (0, 0) and quiet.lines == []
