"""The controller node: law (12) on every state, τ published with the state's stamp.

Subscribes ``/fliptail/joint_states`` and ``/fliptail/head_velocity`` (paired by stamp, exact
time), publishes ``/fliptail/torque_command`` (JointState, effort = τ = B⁻¹u). Its parameters
are the complete gain set of (12) (``n, J, Lam, B, v_o, k_c, rho_o, omega, eta, R_dagger``);
a change is accepted only if the whole resulting set is consistent, and the law object is
swapped in one assignment, so no state is ever answered with a half-updated set. The designer
uses ``set_parameters_atomically``.

At start-up the gains come from the parameter file if it sets them, else from the design of the
shared body and settings parameters (the same library call the designer makes).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fliptail_control.ros.settings import declare_body, declare_settings, design_from_values, settings_from_node
from fliptail_control.theory.law import GAIN_NAMES, EntrainmentGains, EntrainmentLaw, GainError
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros import spinning


class ControllerNode(Node):
    def __init__(self) -> None:
        super().__init__(wire.CONTROLLER, namespace=wire.NS)
        self.containment = rc.Containment(self)
        rc.contain_parameter_services(self, self.containment)
        body = declare_body(self)
        # η is both a design setting and a gain: the gain parameter serves as the setting
        declare_settings(self, read_only=True, skip=("eta",))
        self.declare_parameter("eta", 2.0, ParameterDescriptor(description="gain eta of law (12): slope of ε (15)"))
        initial = design_from_values(body, settings_from_node(self)).gains().as_parameters()
        for name in GAIN_NAMES:
            if name in ("n", "eta"):  # n: the body's read-only joint count; eta: declared above
                continue
            desc = ParameterDescriptor(description=f"gain {name} of law (12) (matrices row-major)")
            self.declare_parameter(name, initial[name], desc)
        self.law = EntrainmentLaw(EntrainmentGains.from_parameters(self._gain_values()))
        if self.law.n != body.n:
            raise GainError(f"gains are for n = {self.law.n} joints, the body has n = {body.n}")
        self.spinner = rc.declare_spinner(self)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.names = wire.joint_names(self.law.n)
        self._vel: OrderedDict[int, float] = OrderedDict()
        self._pending: OrderedDict[int, JointState] = OrderedDict()
        self.answered = 0
        self.declare_parameter("wait_for_command_readers", 1, rc.int_range(
            0, 100, "torque_command readers to match before the state subscriptions open (simulator, plus a recorder): "
            "no command is published unread", read_only=True))
        self.command_readers = int(self.get_parameter("wait_for_command_readers").value)
        self.pub = rc.publisher(self, JointState, wire.TORQUE_COMMAND, rc.STREAM_QOS)
        # A lockstep simulator starts when it has matched this node's state subscription, so opening it only
        # after the command's readers are matched means that the first command already reaches all of them.
        self._gate = rc.wall_timer(self, 0.01, self._open_when_matched)
        self._open_when_matched()
        g = self.law.gains
        self.get_logger().info(f"law (12) armed: v_o = {g.v_o:.4g} m/s, k_c = {g.k_c:.4g} N·m/rad, ρ_o = {g.rho_o:.4g}, "
                               f"ω = {g.omega:.4g} rad/s, η = {g.eta:g}")

    def _open_when_matched(self) -> None:
        if self._gate is None or self.pub.get_subscription_count() < self.command_readers:
            return
        self.destroy_timer(self._gate)
        self._gate = None
        guard = self.containment.guard
        rc.subscription(self, TwistStamped, wire.HEAD_VELOCITY, guard("head velocity", self._on_velocity), rc.STREAM_QOS)
        rc.subscription(self, JointState, wire.JOINT_STATES, guard("joint state", self._on_state), rc.STREAM_QOS)

    def _gain_values(self, overrides: dict[str, object] | None = None) -> dict[str, object]:
        vals = {name: self.get_parameter(name).value for name in GAIN_NAMES}
        vals.update(overrides or {})
        return vals

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in GAIN_NAMES}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            gains = EntrainmentGains.from_parameters(self._gain_values(changes))
            if gains.n != len(self.names):
                raise GainError(f"n = {gains.n} does not match the body's {len(self.names)} joints")
            law = EntrainmentLaw(gains)
        except GainError as exc:
            self.get_logger().warning(f"refused gain set: {exc}")
            return SetParametersResult(successful=False, reason=f"refused gain set: {exc}")
        self.law = law  # one assignment: the next state sees the whole new set
        self.get_logger().info(f"new gains: v_o = {gains.v_o:.4g} m/s, k_c = {gains.k_c:.4g} N·m/rad, ω = {gains.omega:.4g} rad/s")
        return SetParametersResult(successful=True)

    # Exact-time pairing of the two state topics (like message_filters' TimeSynchronizer).
    def _on_velocity(self, msg: TwistStamped) -> None:
        ns = wire.ns_from_stamp(msg.header.stamp)
        self._vel[ns] = msg.twist.linear.x
        while len(self._vel) > 100:
            self._vel.popitem(last=False)
        state = self._pending.pop(ns, None)
        if state is not None:
            self._answer(state, msg.twist.linear.x)

    def _on_state(self, msg: JointState) -> None:
        ns = wire.ns_from_stamp(msg.header.stamp)
        v = self._vel.get(ns)
        if v is None:
            self._pending[ns] = msg
            while len(self._pending) > 100:
                self._pending.popitem(last=False)
            return
        self._answer(msg, v)

    def _answer(self, msg: JointState, v: float) -> None:
        law = self.law
        n = law.n
        if len(msg.position) != n or len(msg.velocity) != n:
            self.get_logger().warning(f"ignored joint state with {len(msg.position)} positions for {n} joints",
                                      throttle_duration_sec=5.0)
            return
        tau = law.torque(np.asarray(msg.position), np.asarray(msg.velocity), v)
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name = self.names
        cmd.effort = tau.tolist()
        self.pub.publish(cmd)
        self.answered += 1


def _spin(node: ControllerNode) -> None:
    spinning.spin_node(node, node.spinner)


def main(args: list[str] | None = None) -> int:
    return rc.run_node(ControllerNode, args, _spin)


if __name__ == "__main__":
    raise SystemExit(main())
