"""A stop that lands inside a callback is quiet (issue 22, item 2).

rclpy's EventsExecutor logs an exception raised by a callback as ``[FATAL] Exception in 'subscriptions' callback``
followed by ``Error occurred at:`` and the stack. A Ctrl-C during a callback, or a publish into a context that a
signal has just shut down, raised exactly that in about one stop in three. Here both are staged in a real node on
the real executor (a subprocess on a private domain), deterministically: the contained callback must end quietly
and the spin must end as on the signal itself.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from graph_helpers import graph_env, private_domain

SCRIPT = r"""
import sys
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
from fliptail_sim.ros import plumbing as rc, spinning

rclpy.init()
node = Node("stop_probe")
contained = rc.Containment(node)
kind = sys.argv[1]

def on_message(_msg):
    if kind == "interrupt":
        raise KeyboardInterrupt  # a Ctrl-C while the callback runs
    rclpy.try_shutdown()  # a signal shut the context down while the callback was publishing
    raise RuntimeError("publisher's context is invalid")

node.create_subscription(String, "/stop_probe", contained.guard("probe", on_message), 10)
pub = node.create_publisher(String, "/stop_probe", 10)
node.create_timer(0.05, lambda: pub.publish(String(data="x")) if rclpy.ok() else None)
spinning.spin_node(node, "events")
print("spin ended", contained.counts["contained_errors"])
node.destroy_node()
spinning.shutdown()
"""


@pytest.mark.parametrize("kind", ["interrupt", "closed_context"])
def test_a_stop_inside_a_callback_prints_nothing(kind):
    p = subprocess.run([sys.executable, "-c", SCRIPT, kind], env=graph_env(private_domain()), capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    assert "FATAL" not in p.stderr and "Error occurred at" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert "spin ended 0" in p.stdout  # a stop is not counted as a contained error


def test_a_node_asked_for_its_stacks_writes_them_and_goes_on():
    """``kill -USR1`` on a node (fliptail_sim.ros.running registers faulthandler for it): every thread's stack on its
    stderr, and the node runs on to a clean Ctrl-C. The graph tests ask a node that does not end for it."""
    import signal
    import time

    from fliptail_control.app.processes import node_command

    p = subprocess.Popen(node_command("fliptail_control.ros.controller_node", []), env=graph_env(private_domain()),
                         stderr=subprocess.PIPE, text=True)
    try:
        assert p.stderr is not None
        first = []
        for line in iter(p.stderr.readline, ""):  # until it is up (the handler is registered before rclpy.init)
            first.append(line)
            if "armed" in line:
                break
        p.send_signal(signal.SIGUSR1)
        time.sleep(1.0)
        alive = p.poll() is None
        p.send_signal(signal.SIGINT)
        err = "".join(first) + p.communicate(timeout=30)[1]
    finally:
        if p.poll() is None:
            p.kill()
    assert alive and p.returncode == 0, err[-3000:]
    assert "Current thread" in err and "controller_node.py" in err, err[-3000:]
