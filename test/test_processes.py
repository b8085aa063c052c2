"""Stopping up's children (fliptail_control.app.processes.Children.stop): group by group, each group at once."""

from __future__ import annotations

import os
import sys
import time

from fliptail_control.app.processes import Children

#: A child that, on SIGINT, notes the wall time it got it and exits 0.4 s later (a node shutting down).
CHILD = """
import signal, sys, time
def on_int(*_):
    with open(sys.argv[1], "w") as fh:
        fh.write(repr(time.time()))
    time.sleep(0.4)
    sys.exit(0)
signal.signal(signal.SIGINT, on_int)
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
open(sys.argv[1] + ".ready", "w").close()
while True:
    time.sleep(0.05)
"""


def test_children_stop_group_by_group_and_each_group_at_once(tmp_path):
    names = ("simulator", "controller", "designer", "recorder")
    children = Children(dict(os.environ))
    for name in names:
        children.start(name, [sys.executable, "-c", CHILD, str(tmp_path / name)])
    try:
        end = time.monotonic() + 30.0
        while not all((tmp_path / f"{n}.ready").exists() for n in names) and time.monotonic() < end:
            time.sleep(0.05)
        assert all((tmp_path / f"{n}.ready").exists() for n in names)
        children.stop(grace=5.0, order=(("simulator",), ("controller", "designer"), ("recorder",)))
    finally:
        children.stop(grace=1.0)
    got = {n: float((tmp_path / n).read_text()) for n in names}
    assert all(p.poll() == 0 for p in children.procs.values())
    # the next group is signalled only once the one before has exited (0.4 s after its signal)
    assert got["controller"] - got["simulator"] >= 0.35 and got["recorder"] - got["designer"] >= 0.35, got
    # within a group, at once: not one exit (0.4 s) apart
    assert abs(got["controller"] - got["designer"]) < 0.2, got


def test_a_stop_that_comes_while_a_child_starts_leaves_the_child_known(monkeypatch):
    """A SIGINT while a child starts (blocked there, so pending) is raised as KeyboardInterrupt once the signals are
    unblocked, and by then the child is recorded: the teardown that follows finds it and stops it (recorded after the
    unblock, a Ctrl-C 0.9 s into ``fliptail up`` left a simulator running that nobody stopped)."""
    import signal
    import subprocess

    import pytest

    real = subprocess.Popen

    def popen_under_a_ctrl_c(*args, **kw):
        os.kill(os.getpid(), signal.SIGINT)  # blocked by Children.start: it stays pending
        return real(*args, **kw)

    from fliptail_control.app import interrupt

    handler = signal.getsignal(signal.SIGINT)
    monkeypatch.setitem(interrupt._seen, "sigint", False)
    interrupt.take()  # as fliptail up has it
    children = Children(dict(os.environ))
    try:
        monkeypatch.setattr(subprocess, "Popen", popen_under_a_ctrl_c)
        with pytest.raises(KeyboardInterrupt):
            children.start("simulator", [sys.executable, "-c", "import time; time.sleep(60)"])
        monkeypatch.setattr(subprocess, "Popen", real)
        assert "simulator" in children.procs and children.procs["simulator"].poll() is None
    finally:
        signal.signal(signal.SIGINT, handler)
        for p in children.procs.values():  # its signals blocked (as a node's are until it starts): SIGKILL
            p.kill()
            p.wait(10)
