"""Child processes of the entry script (and of the tests and benchmarks): start, watch, stop.

Every child runs in its own session (process group), so a signal reaches it and whatever it
started, and never the parent's terminal group.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence

from fliptail_control.app import interrupt

#: The escalation every stop goes through: a clean shutdown, then a firmer one, then a kill.
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)


def signal_group(p: subprocess.Popen, sig: int) -> None:
    """Send ``sig`` to the process group of ``p`` (ignored when it is gone)."""
    try:
        os.killpg(p.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def stop_processes(procs: Iterable[subprocess.Popen], grace: float = 5.0, signals: Sequence[int] = STOP_SIGNALS) -> None:
    """Stop every live process: each signal of ``signals`` in turn to its group, ``grace`` seconds apart."""
    procs = list(procs)
    for sig in signals:
        alive = [p for p in procs if p.poll() is None]
        if not alive:
            return
        for p in alive:
            signal_group(p, sig)
        end = time.monotonic() + grace
        while time.monotonic() < end and any(p.poll() is None for p in alive):
            time.sleep(0.02)


def node_command(module: str, ros_args: Sequence[str]) -> list[str]:
    """The command line of a node run as ``python -m fliptail_sim.ros.start module --ros-args ...`` (a signal while
    the node still imports ends it quietly, see :mod:`fliptail_sim.ros.start`)."""
    return [sys.executable, "-m", "fliptail_sim.ros.start", module, "--ros-args", *ros_args]


class Children:
    """Named child processes: start, find a dead one, stop all (in an order)."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self.commands: dict[str, list[str]] = {}

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        """Start a child with SIGINT and SIGTERM blocked: a stop that comes while its interpreter still starts stays
        pending until :mod:`fliptail_sim.ros.start` is ready to take it quietly (a signal mask is inherited through
        fork and exec; the handlers are not). A stop that comes while the child starts is raised (KeyboardInterrupt)
        once it is recorded (:func:`~fliptail_control.app.interrupt.deferred`), so that the teardown it leads to finds
        the child: a Ctrl-C 0.9 s into ``fliptail up`` left a simulator running that nobody stopped, holding up's output
        pipes open."""
        stops = {signal.SIGINT, signal.SIGTERM}
        with interrupt.deferred():
            old = signal.pthread_sigmask(signal.SIG_BLOCK, stops)
            try:
                p = subprocess.Popen(cmd, env=self.env, start_new_session=True)
                self.procs[name] = p
                self.commands[name] = cmd
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
        return p

    def restart(self, name: str) -> subprocess.Popen:
        """Start ``name`` again with the same command line."""
        return self.start(name, self.commands[name])

    def dead(self) -> tuple[str, int] | None:
        """A child that has exited, and its status."""
        for name, p in self.procs.items():
            code = p.poll()
            if code is not None:
                return name, code
        return None

    def stop(self, grace: float = 5.0, order: Sequence[Sequence[str]] = ()) -> None:
        """Stop every live child; the groups named in ``order`` first, one group at a time (SIGINT to each of the group
        at once, up to ``grace`` seconds for all of them), then the escalation for any left."""
        for group in order:
            alive = [p for name in group if (p := self.procs.get(name)) is not None and p.poll() is None]
            for p in alive:
                signal_group(p, signal.SIGINT)
            end = time.monotonic() + grace
            while time.monotonic() < end and any(p.poll() is None for p in alive):
                time.sleep(0.01)
        stop_processes(self.procs.values(), grace)
