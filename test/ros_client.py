"""A test's own ROS client on a private domain: a node on its own executor thread, with blocking service calls."""

from __future__ import annotations

import math
import os
import threading
import time

import rclpy
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc


class Client:
    """The hostile client: a node on its own executor thread, with blocking service calls, on the graph's domain with
    localhost discovery. With ``states`` it reads the joint states (a reliable reader the lockstep simulator answers
    to); without, it stays off the streams (graph_helpers.Watch)."""

    def __init__(self, domain: int, name: str = "fuzz", states: bool = True) -> None:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # read by rclpy.init: this process's own discovery
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.ex = SingleThreadedExecutor(context=self.context)
        self.ex.add_node(self.node)
        self.states: list[JointState] = []
        self.non_finite = 0
        if states:
            self.node.create_subscription(JointState, wire.JOINT_STATES, self._on_state, rc.STREAM_QOS)
        self.clients: dict[tuple[str, str], object] = {}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.ex.spin_once(timeout_sec=0.02)

    def _on_state(self, msg: JointState) -> None:
        if not all(map(math.isfinite, [*msg.position, *msg.velocity, *msg.effort])):
            self.non_finite += 1
        self.states.append(msg)
        if len(self.states) > 4000:
            del self.states[:2000]

    def call(self, node: str, srv_type, name: str, request, timeout: float = 10.0):
        key = (node, name)
        if key not in self.clients:
            self.clients[key] = self.node.create_client(srv_type, f"{node}/{name}")
        cli = self.clients[key]
        assert cli.wait_for_service(timeout_sec=timeout), f"{node}/{name} is gone"
        fut = cli.call_async(request)
        end = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.002)
        assert fut.done(), f"{node}/{name} did not answer within {timeout} s"
        return fut.result()

    def get(self, node: str, names: list[str]) -> dict[str, object]:
        res = self.call(node, GetParameters, "get_parameters", GetParameters.Request(names=names))
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values, strict=False)}

    def declared(self, node: str) -> list[str]:
        res = self.call(node, ListParameters, "list_parameters", ListParameters.Request())
        return [n for n in res.result.names if not n.startswith("qos_overrides")]

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
