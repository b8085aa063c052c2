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
