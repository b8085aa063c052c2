"""The designer node: target speed in, natural oscillation and gains out.

Its parameters ``target_speed``, ``strategy`` (amplitude | stiffness), ``alpha``, ``eta``,
``method``, ``kappa_min``/``kappa_max`` are set through the standard parameter services
(``ros2 param set /fliptail/designer target_speed 0.26`` on a full ROS install, or
``fliptail set-speed 0.26``). Each request is designed in the set-parameters callback:

* an infeasible or invalid request is refused with the reason and changes nothing;
* a feasible one is pushed to the controller with ``set_parameters_atomically`` (one gain
  set, applied whole); if the controller refuses or cannot be reached, the request is refused
  too, so the designer's parameters always describe the gains in force;
* the accepted design is published, latched, on ``~/natural_oscillation``
  (diagnostic_msgs/DiagnosticStatus, values JSON-encoded) and logged.
"""

from __future__ import annotations

import threading

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from fliptail_control.ros.settings import SETTINGS, declare_body, declare_settings, design_from_values, settings_from_node
from fliptail_control.theory.design import Design
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.validation import FliptailError

CONTROLLER_SET = f"{wire.CONTROLLER_NODE}/set_parameters_atomically"


def design_message(design: Design) -> DiagnosticStatus:
    s = design.summary()
    st = DiagnosticStatus(name="fliptail/natural_oscillation", hardware_id="fliptail_designer", level=DiagnosticStatus.OK)
    st.message = (f"v_o {s['v_o']:.4g} m/s, period {s['period_s']:.4g} s, α {s['alpha']:.4g} rad, "
                  f"κ_eff {s['kappa_eff']:.4g} ({s['strategy']})")
    st.values = [KeyValue(key=k, value=v) for k, v in wire.encode_values(s)]
    return st


def gain_parameters(design: Design) -> list:
    """The gain set as parameter messages (``n`` is the body's, read-only, and is not sent)."""
    return [Parameter(k, value=v).to_parameter_msg() for k, v in design.gains().as_parameters().items() if k != "n"]


class DesignerNode(Node):
    def __init__(self) -> None:
        super().__init__(wire.DESIGNER, namespace=wire.NS)
        self.containment = rc.Containment(self)
        rc.contain_parameter_services(self, self.containment)
        self.body = declare_body(self)
        declare_settings(self, read_only=False)
        self.declare_parameter("push_timeout", 3.0, rc.float_range(0.1, 60.0, "s to wait for the controller"))
        self.design = design_from_values(self.body, settings_from_node(self))
        self._group = ReentrantCallbackGroup()
        # One push at a time, newest design wins: the initial push must not overwrite a request that came first.
        self._push_lock = threading.Lock()
        self._pushed = False
        self.client = self.create_client(SetParametersAtomically, CONTROLLER_SET, callback_group=self._group)
        self.pub = self.create_publisher(DiagnosticStatus, "~/natural_oscillation", rc.LATCHED_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._initial_push = rc.wall_timer(self, 0.2, self._push_initial, callback_group=self._group)
        self.pub.publish(design_message(self.design))
        self._log_design("initial design")

    def _log_design(self, what: str) -> None:
        s = self.design.summary()
        self.get_logger().info(
            f"{what}: target {s['target_speed']:.4g} m/s ({s['strategy']}), v_o {s['v_o']:.4g} m/s, period {s['period_s']:.4f} s, "
            f"α {s['alpha']:.4f} rad, κ_eff {s['kappa_eff']:.4g}, k_c {s['k_c']:.4g} N·m/rad, ρ_o {s['rho_o']:.4f}"
        )

    def _push(self, design: Design, timeout: float) -> str | None:
        """Send the gains to the controller atomically; None on success, else the reason."""
        if not self.client.wait_for_service(timeout_sec=timeout):
            return f"the controller ({CONTROLLER_SET}) is not reachable; nothing was changed"
        req = SetParametersAtomically.Request(parameters=gain_parameters(design))
        done = threading.Event()
        fut = self.client.call_async(req)
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            fut.cancel()
            return f"the controller did not answer within {timeout:g} s; nothing was changed"
        res = fut.result().result
        if not res.successful:
            return f"the controller refused the gains: {res.reason}"
        return None

    def _push_initial(self) -> None:
        self._initial_push.cancel()
        timeout = float(self.get_parameter("push_timeout").value) * 10
        self.client.wait_for_service(timeout_sec=timeout)
        with self._push_lock:
            if self._pushed:  # a set_parameters request has already pushed a newer design
                return
            err = self._push(self.design, timeout)
            self._pushed = err is None
        if err is not None:
            self.get_logger().error(f"initial gains not pushed: {err}")

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in SETTINGS}
        if not changes:
            return SetParametersResult(successful=True)
        values = settings_from_node(self)
        values.update(changes)
        try:
            design = design_from_values(self.body, values)
        except FliptailError as exc:
            reason = f"refused {changes}: {exc}"
            self.get_logger().warning(reason)
            return SetParametersResult(successful=False, reason=reason)
        with self._push_lock:
            err = self._push(design, float(self.get_parameter("push_timeout").value))
            if err is not None:
                self.get_logger().warning(f"refused {changes}: {err}")
                return SetParametersResult(successful=False, reason=err)
            self.design = design
            self._pushed = True
            self.pub.publish(design_message(design))
        self._log_design("new design")
        return SetParametersResult(successful=True)


def _spin(node: Node) -> None:
    ex = MultiThreadedExecutor(num_threads=3)
    ex.add_node(node)
    try:
        ex.spin()
    finally:
        ex.shutdown()


def main(args: list[str] | None = None) -> int:
    return rc.run_node(DesignerNode, args, _spin)


if __name__ == "__main__":
    raise SystemExit(main())
