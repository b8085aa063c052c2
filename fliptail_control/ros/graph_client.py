"""Client side of the running graph: what ``ros2 param set`` / ``ros2 topic echo`` would do.

A :class:`GraphClient` is a node of its own with plain blocking methods (in the manner of
nav2_simple_commander), spun by one executor that it owns. ``fliptail set-speed``,
``fliptail status`` and the entry script's monitor use it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros.spinning import make_executor

#: What discovery names an endpoint whose node it has not heard of yet.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def publishers_of(node: Node, topic: str) -> list[str]:
    """The full names of the nodes that publish ``topic``, as discovery lists them (endpoints whose node discovery has
    not named yet are left out: they cannot be told apart)."""
    return sorted({f"{e.node_namespace.rstrip('/')}/{e.node_name}" for e in node.get_publishers_info_by_topic(topic)
                   if e.node_name != UNKNOWN_NODE})


class Latest:
    """Keeps the last message of a latched DiagnosticStatus topic, and how many came.

    With the run's ``key`` only messages signed with it count (:func:`fliptail_sim.wire.status_signed`): what a
    foreign publisher on the same topic sends is counted in ``ignored`` and never shown.
    """

    def __init__(self, node: Node, topic: str, key: bytes | None = None) -> None:
        self.msg: DiagnosticStatus | None = None
        self.count = 0
        self.ignored = 0
        self.key = key
        self.topic = topic
        self._node = node
        self._decoded: tuple[int, dict[str, Any]] = (0, {})
        node.create_subscription(DiagnosticStatus, topic, self._cb, rc.LATCHED_QOS)

    def _cb(self, msg: DiagnosticStatus) -> None:
        if self.key is not None and not wire.status_signed(self.key, msg):
            self.ignored += 1
            return
        self.msg = msg
        self.count += 1

    def foreign_publishers(self, own: str) -> list[str]:
        """Publishers of the topic other than ``own`` (the node that should be its only one)."""
        return [p for p in publishers_of(self._node, self.topic) if p != own]

    def values(self) -> dict[str, Any]:
        """The last message's values (decoded once per message); empty before the first."""
        if self.msg is None:
            return {}
        if self._decoded[0] != self.count:
            self._decoded = (self.count, wire.decode_values(self.msg.values))
        return self._decoded[1]


LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


class DiagnosticsListener:
    """The last entry of every node on ``/diagnostics``: name -> {level, message, values}."""

    def __init__(self, node: Node, key: bytes | None = None) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.entries: dict[str, dict[str, Any]] = {}
        self.key = key
        self.ignored = 0
        node.create_subscription(DiagnosticArray, wire.DIAGNOSTICS, self._cb, wire.DIAGNOSTICS_QOS.profile())

    def _cb(self, msg: Any) -> None:
        for st in msg.status:
            if self.key is not None and not wire.status_signed(self.key, st):
                self.ignored += 1  # not the run's own (a node of another run, or a forgery)
                continue
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            self.entries[st.name] = {"level": LEVELS.get(level, str(level)), "message": st.message,
                                     "values": wire.decode_values(st.values)}


class GraphClient:
    """A node that talks to the fliptail graph: parameters of its nodes, its latched descriptions."""

    def __init__(self, name: str, namespace: str = "", context: Context | None = None) -> None:
        self.node = Node(name, namespace=namespace, context=context)
        self.executor = make_executor("events", self.node.context)
        self.executor.add_node(self.node)
        # parameter clients by (node, atomically), kept for the client's life: a client made per call has to be
        # discovered by the node again each time, and a node that answers before it has matched the new client's reply
        # reader loses the answer (rmw_fastrtps "failed to send response (timeout)"; seen under load in lockstep up)
        self._parameter_clients: dict[tuple[str, bool], Any] = {}

    def spin_once(self, timeout: float = 0.05) -> None:
        """Take what is ready, waiting at most ``timeout`` s."""
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``cond()`` holds or ``timeout`` seconds pass; whether it holds."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.spin_once(min(0.05, max(0.0, end - time.monotonic())))
        return bool(cond())

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin_once(min(0.05, max(0.0, end - time.monotonic())))

    def latest(self, topic: str, key: bytes | None = None) -> Latest:
        """The last message of a latched DiagnosticStatus topic (only the ones signed with ``key``, when given)."""
        return Latest(self.node, topic, key)

    def diagnostics(self, key: bytes | None = None) -> DiagnosticsListener:
        """Every node's last /diagnostics entry (only the ones signed with ``key``, when given)."""
        return DiagnosticsListener(self.node, key)

    def set_parameters(self, target: str, values: Mapping[str, object], timeout: float = 30.0,
                       label: str | None = None) -> tuple[bool, str]:
        """Set parameters of the node ``target`` (full name): one through ``set_parameters``, several
        through ``set_parameters_atomically``. Returns (accepted, reason); ``label`` names the node in reasons."""
        label = label or target
        params = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        atomically = len(params) > 1
        kind: Any = SetParametersAtomically if atomically else SetParameters
        cli = self._parameter_clients.get((target, atomically))
        if cli is None:
            service = "set_parameters_atomically" if atomically else "set_parameters"
            cli = self._parameter_clients[target, atomically] = self.node.create_client(kind, f"{target}/{service}")
        req = kind.Request(parameters=params)
        if not cli.wait_for_service(timeout_sec=min(timeout, 10.0)):
            return False, f"{label} is not running in this ROS domain"
        fut = cli.call_async(req)
        self.executor.spin_until_future_complete(fut, timeout_sec=timeout)
        if not fut.done():
            cli.remove_pending_request(fut)
            return False, f"{label} did not answer within {timeout:g} s"
        res = fut.result()
        results = res.results if hasattr(res, "results") else [res.result]
        for r in results:
            if not r.successful:
                return False, r.reason
        return True, ""

    def set_designer(self, values: Mapping[str, object], timeout: float = 30.0) -> tuple[bool, str]:
        """Set designer parameters (see :meth:`set_parameters`)."""
        return self.set_parameters(wire.DESIGNER_NODE, values, timeout, label=f"the designer ({wire.DESIGNER_NODE})")

    def close(self) -> None:
        """Destroy the client's executor and node."""
        for cli in self._parameter_clients.values():
            self.node.destroy_client(cli)
        self._parameter_clients.clear()
        self.executor.shutdown()
        self.node.destroy_node()


def ros_init_for_client(context: Context, domain: int) -> None:
    """rclpy.init of ``context`` on ``domain`` for a command-line client: Python's own Ctrl-C handling (KeyboardInterrupt)."""
    import rclpy
    import rclpy.signals

    from fliptail_sim.ros.running import use_fastdds_profile

    use_fastdds_profile()
    rclpy.init(args=[], context=context, domain_id=domain, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
