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
