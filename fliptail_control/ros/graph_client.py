"""Client side of the running graph: what ``ros2 param set`` / ``ros2 topic echo`` would do.

Used by ``fliptail set-speed``, ``fliptail status`` and the entry script's monitor.
"""

from __future__ import annotations

import json
import time

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter

from fliptail_sim.ros import plumbing as rc

DESIGNER = f"{rc.NS}/{rc.DESIGNER}"
SIMULATOR = f"{rc.NS}/{rc.SIMULATOR}"
SIM_STATUS = f"{SIMULATOR}/status"
DESIGN_TOPIC = f"{DESIGNER}/natural_oscillation"


def decode_design(msg: DiagnosticStatus) -> dict[str, object]:
    return {kv.key: json.loads(kv.value) for kv in msg.values}


def decode_status(msg: DiagnosticStatus) -> dict[str, object]:
    out: dict[str, object] = {}
    for kv in msg.values:
        try:
            out[kv.key] = float(kv.value) if kv.key not in ("mode", "model", "fallback") else kv.value
        except ValueError:
            out[kv.key] = kv.value
    return out


def spin_until(node: Node, cond, timeout: float) -> bool:
    import rclpy

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        rclpy.spin_once(node, timeout_sec=0.05)
    return bool(cond())


def set_node_parameters(node: Node, target: str, values: dict[str, object], timeout: float = 30.0,
                        label: str | None = None) -> tuple[bool, str]:
    """Set parameters of the node ``target`` (full name): one through ``set_parameters``, several atomically. (ok, reason).

    ``label`` names the node in the reasons (default: its full name).
    """
    label = label or target
    import rclpy

    params = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    if len(params) == 1:
        cli = node.create_client(SetParameters, f"{target}/set_parameters")
        req = SetParameters.Request(parameters=params)
    else:
        cli = node.create_client(SetParametersAtomically, f"{target}/set_parameters_atomically")
        req = SetParametersAtomically.Request(parameters=params)
    try:
        if not cli.wait_for_service(timeout_sec=min(timeout, 10.0)):
            return False, f"{label} is not running in this ROS domain"
        fut = cli.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout)
        if not fut.done():
            return False, f"{label} did not answer within {timeout:g} s"
        res = fut.result()
        results = res.results if hasattr(res, "results") else [res.result]
        for r in results:
            if not r.successful:
                return False, r.reason
        return True, ""
    finally:
        node.destroy_client(cli)


def set_designer_parameters(node: Node, values: dict[str, object], timeout: float = 30.0) -> tuple[bool, str]:
    """Set designer parameters (see ``set_node_parameters``)."""
    return set_node_parameters(node, DESIGNER, values, timeout, label=f"the designer ({DESIGNER})")


class Latest:
    """Keeps the last message of a latched DiagnosticStatus topic."""

    def __init__(self, node: Node, topic: str) -> None:
        self.msg: DiagnosticStatus | None = None
        self.count = 0
        node.create_subscription(DiagnosticStatus, topic, self._cb, rc.LATCHED_QOS)

    def _cb(self, msg: DiagnosticStatus) -> None:
        self.msg = msg
        self.count += 1
