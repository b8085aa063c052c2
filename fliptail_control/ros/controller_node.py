"""The controller node: law (12) on every state, τ published with the state's stamp.

Subscribes ``/fliptail/joint_states`` and ``/fliptail/head_velocity`` (paired by stamp, exact
time), publishes ``/fliptail/torque_command`` (JointState, effort = τ = B⁻¹u). Its parameters
are the complete gain set of (12) (``inertia`` J, ``stiffness_skew`` Λ, ``actuation`` B, ``v_o``,
``k_c``, the per-motor ``k_c_motor``, ``rho_o``, ``omega``, ``eta``, ``r_dagger`` R†); a change is accepted only if the whole
resulting set is law (12)'s for the body ``gains_body`` names (this node's body, or a world the designer identified
inside the read-only ``identify_ranges`` around it, :mod:`~fliptail_control.theory.world_design`): J, Λ, B that
body's, ρ_o, ω and R† those of the natural oscillation of K(v_o) + B diag(k_c + k_c,i) Bᵀ
(:func:`~fliptail_control.theory.law.check_gains`), and the
law object is swapped in one assignment, so no state is ever answered with a half-updated set. The
designer uses ``set_parameters_atomically``.

Redesign barrier (lockstep determinism of the speed loop): with ``gains_due_at`` > 0 the state
stamped at or after that sim time is answered only when the next request carrying ``gains_due_at``
arrives (the designer's redesign for that instant, and the time of the next one), or after
``gains_wait_timeout`` wall seconds with the gains in force. A lockstep simulator waits for that
answer, so the new gains take effect at exactly the instant the offline loop applies them.

At start-up the gains come from the parameter file if it sets them, else from the design of the
shared body and settings parameters (the same library call the designer makes).
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fliptail_control.policy.pairing import GAINS_WAIT_TIMEOUT, Pairing
from fliptail_control.ros.settings import declare_body, declare_settings, design_from_values, settings_from_node
from fliptail_control.theory.identification import PARAMETERS
from fliptail_control.theory.law import (
    GAIN_NAMES,
    GAIN_RANGES,
    GAIN_UNITS,
    EntrainmentGains,
    EntrainmentLaw,
    GainError,
    check_gains,
    limited,
)
from fliptail_control.theory.tracking import BANDWIDTH_RANGE, CONTROLLERS, DEFAULT_BANDWIDTH, TrackingLaw, TrackingRule
from fliptail_control.theory.world_design import IDENTIFY_RANGES, in_ranges
from fliptail_sim import cdr, wire
from fliptail_sim.envelope import TORQUE_LIMIT, TORQUE_LIMIT_RANGE
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.model import LocomotorModel
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros import spinning
from fliptail_sim.validation import ConfigError, FliptailError

#: What each gain parameter is, in the paper's symbols.
GAIN_DESCRIPTIONS: dict[str, str] = {
    "inertia": "J of (1), n x n row-major (must be the body's)",
    "stiffness_skew": "Λ of K(v) = K_o + vΛ, n x n row-major (must be the body's)",
    "actuation": "B of u = Bτ, n x n row-major (must be the body's)",
    "v_o": "v_o, the speed the oscillation equation is frozen at in (12), m/s",
    "k_c": "k_c, stiffness compensation −k_c BBᵀθ in (12), the same on every motor, N·m/rad",
    "k_c_motor": "k_c,i, per-motor stiffness compensation on top of k_c: −B diag(k_c + k_c,i) Bᵀθ in (12), n gains "
                 "in [-10, 10] N·m/rad, head to tail (all 0: none; the efficient strategy's)",
    "rho_o": "ρ_o, critical damping (5) of K(v_o) + B diag(k_c + k_c,i) Bᵀ, 1/s",
    "omega": "ω = √Re λ_o, natural frequency, rad/s",
    "eta": "η, slope of ε(x) = ρ_o + η(ω − x) (15), s",
    "r_dagger": "R† = 2 [Im ℓ, Re ℓ]ᵀ of (12), 2 x n row-major (ℓ* z = 1, ‖z‖ = α)",
}


class ControllerNode(Node):
    """The controller: law (12) answering each paired state with its torque command; the gains whole or not at all."""

    def __init__(self) -> None:
        super().__init__(wire.CONTROLLER, namespace=wire.NS)
        self.containment = rc.Containment(self)
        rc.contain_parameter_services(self, self.containment)
        body = declare_body(self)
        self.model = body.model()
        # η is both a design setting and a gain: the gain parameter serves as the setting
        declare_settings(self, read_only=True, skip=("eta",))
        lo, hi = GAIN_RANGES["eta"]
        self.declare_parameter("eta", 2.0, rc.float_range(lo, hi, f"gain eta of law (12): {GAIN_DESCRIPTIONS['eta']}"))
        initial = design_from_values(body, settings_from_node(self)).gains().as_parameters()
        for name in GAIN_NAMES:
            if name in ("n", "eta"):  # n: the body's read-only joint count; eta: declared above
                continue
            text = f"gain {name} of law (12): {GAIN_DESCRIPTIONS[name]}"
            desc = (rc.float_range(*GAIN_RANGES[name], f"{text} (in {GAIN_UNITS[name]})") if name in GAIN_RANGES
                    else ParameterDescriptor(description=text))
            self.declare_parameter(name, initial[name], desc)
        self.declare_parameter("gains_due_at", 0.0, rc.float_range(0.0, 1e7, "redesign barrier: the state stamped at or after "
                                                                        "this sim time waits for the next gain set (0 = none)"))
        self.declare_parameter("gains_wait_timeout", GAINS_WAIT_TIMEOUT, rc.float_range(0.1, 600.0, "wall s a state waits at the redesign "
                                                                               "barrier before the gains in force answer it "
                                                                               "(read-only: no client can lengthen it)", read_only=True))
        self.body = body
        self.declare_parameter("gains_body", [body.m_o, body.mu_n, body.mu_t, body.kappa], ParameterDescriptor(
            description="the body (m_o kg, μ_n N·s/m, μ_t N·s/m, κ) the gain set is law (12)'s for: the model's, or the "
                        "world as the designer identified it, inside the identification ranges (identify_ranges)"))
        self.declare_parameter("identify_ranges", [x for name in PARAMETERS for x in IDENTIFY_RANGES[name]],
                               ParameterDescriptor(description="the bodies gains_body may name: [lo, hi] factors on the "
                                                   "model's m_o, μ_n, μ_t (of μ_n), κ, in that order", read_only=True))
        flat = [float(x) for x in self.get_parameter("identify_ranges").value]
        self.ranges = {name: (flat[2 * i], flat[2 * i + 1]) for i, name in enumerate(PARAMETERS)}
        self.declare_parameter("law", CONTROLLERS[0], rc.choice_descriptor(
            CONTROLLERS, "the control law: entrainment (law (12)) or tracking (the gain set's natural oscillation as a "
            "fixed periodic command, tracked by computed-torque PD feedback, theory/tracking.py)", read_only=True))
        self.declare_parameter("tracking_bandwidth", DEFAULT_BANDWIDTH, rc.float_range(
            *BANDWIDTH_RANGE, "tracking law: error bandwidth ω_c as a multiple of the gait frequency ω (critically "
            "damped on the model)", read_only=True))
        self.declare_parameter("command_limit", TORQUE_LIMIT, rc.float_range(
            *TORQUE_LIMIT_RANGE, "the motors' limit |τ_i|, N·m (the simulator's torque_limit by default): a torque of the law with a "
            "larger entry is scaled down whole, its direction kept, before it is sent"))
        self.command_limit = float(self.get_parameter("command_limit").value)
        self.kind = str(self.get_parameter("law").value)
        if self.kind not in CONTROLLERS:
            raise ConfigError(f"law must be one of {', '.join(CONTROLLERS)}, got {self.kind!r}")
        self.bandwidth = float(self.get_parameter("tracking_bandwidth").value)
        gains = EntrainmentGains.from_parameters(self._gain_values())
        gains_model = self._gains_model(self.get_parameter("gains_body").value)
        self.alpha = check_gains(gains, gains_model)
        self.law: EntrainmentLaw | TrackingLaw = self._law(gains, gains_model, None)
        self.pairing: Pairing[cdr.JointStateReading] = Pairing(self._publish, float(self.get_parameter("gains_wait_timeout").value),
                                                    float(self.get_parameter("gains_due_at").value))
        self.counts = {"answered": 0, "limited": 0, "refused_gain_sets": 0, "malformed_states": 0}
        # the cost of a command: CPU of the answering callback (state in, command out), and of the whole process
        self.command_cpu_ns: deque[int] = deque(maxlen=5000)
        self.cpu_at_first: tuple[float, int] | None = None  # (process CPU s, answered) at the first answer
        self._log_refusal, self._log_gains, self._log_state = rc.Throttle(1.0), rc.Throttle(5.0), rc.Throttle(5.0)
        self.spinner = rc.declare_spinner(self)
        self.thread_priority_asked, self.thread_priority = rc.declare_thread_priority(self)  # asked, in force
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.names = wire.joint_names(self.law.n)
        try:
            self.command_key = wire.command_key(os.environ)  # signs every command (see wire.sign_command)
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
        self.declare_parameter("wait_for_command_readers", 1, rc.int_range(
            0, 100, "torque_command readers to match before the state subscriptions open (simulator, plus a recorder): "
            "no command is published unread", read_only=True))
        self.command_readers = int(self.get_parameter("wait_for_command_readers").value)
        self.pub = rc.publisher(self, JointState, wire.TORQUE_COMMAND, rc.STREAM_QOS)
        self.command_cdr = cdr.JointStateWriter(self.names)
        self.state_cdr = cdr.JointStateReader(self.names)  # the simulator's states: one layout, read at fixed offsets
        # A lockstep simulator starts when it has matched this node's state subscription, so opening it only
        # after the command's readers are matched means that the first command already reaches all of them.
        self._gate: Any = rc.wall_timer(self, 0.01, self._open_when_matched)
        self._open_when_matched()
        rc.wall_timer(self, 0.1, self.containment.guard("redesign barrier", self._barrier_watch))
        self.diagnostics = rc.Diagnostics(self, self._diagnose)
        g = self.law.gains
        what = "law (12)" if self.kind == "entrainment" else "tracking law"
        self.get_logger().info(f"{what} armed: v_o = {g.v_o:.4g} m/s, {g.compensation_text()}, ρ_o = {g.rho_o:.4g}, "
                               f"ω = {g.omega:.4g} rad/s, η = {g.eta:g}")

    def _open_when_matched(self) -> None:
        if self._gate is None or self.pub.get_subscription_count() < self.command_readers:
            return
        self.destroy_timer(self._gate)
        self._gate = None
        guard = self.containment.guard
        # raw: both streams are read from their CDR and the command goes out as CDR (fliptail_sim.cdr), at about a
        # third of the CPU rclpy spends converting messages
        rc.subscription(self, TwistStamped, wire.HEAD_VELOCITY, guard("head velocity", self._on_velocity), rc.STREAM_QOS,
                        raw=True)
        rc.subscription(self, JointState, wire.JOINT_STATES, guard("joint state", self._on_state), rc.STREAM_QOS, raw=True)

    def _gain_values(self, overrides: dict[str, object] | None = None) -> dict[str, object]:
        vals = {name: self.get_parameter(name).value for name in GAIN_NAMES}
        vals.update(overrides or {})
        return vals

    def _gains_model(self, values: Any) -> LocomotorModel:
        """The model of the body a gain set is for (``gains_body``): refused (GainError) outside the identification
        ranges around this node's body."""
        items = [float(x) for x in values]
        if len(items) != len(PARAMETERS):
            raise GainError(f"gains_body must be {len(PARAMETERS)} numbers (m_o, μ_n, μ_t, κ), got {len(items)}")
        try:
            body = FliptailParameters(self.body.n, items[0], self.body.l_o, items[1], items[2], items[3])
        except FliptailError as exc:
            raise GainError(f"gains_body is not a body: {exc}") from exc
        if (why := in_ranges(body, self.body, self.ranges)) is not None:
            raise GainError(f"gains_body: {why}")
        return self.model if body == self.body else body.model()

    def _law(self, gains: EntrainmentGains, model: LocomotorModel, previous: EntrainmentLaw | TrackingLaw | None
             ) -> EntrainmentLaw | TrackingLaw:
        """The law of a checked gain set: law (12), or its tracking law continuing the phase of the law in force."""
        if self.kind == "entrainment":
            return EntrainmentLaw(gains)
        return TrackingRule(model, self.bandwidth).law(gains, previous)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in GAIN_NAMES}
        names = {p.name for p in params}
        body_values = next((p.value for p in params if p.name == "gains_body"), None)
        if changes or body_values is not None:
            try:
                gains = EntrainmentGains.from_parameters(self._gain_values(changes))
                if body_values is None:
                    body_values = self.get_parameter("gains_body").value
                gains_model = self._gains_model(body_values)
                alpha = check_gains(gains, gains_model)
                law = self._law(gains, gains_model, self.law)
            except GainError as exc:
                self.counts["refused_gain_sets"] += 1
                rc.warn_throttled(self, self._log_refusal, f"refused gain set: {exc}")
                return SetParametersResult(successful=False, reason=f"refused gain set: {exc}")
            self.law, self.alpha = law, alpha  # one assignment: the next state sees the whole new set
            rc.warn_throttled(self, self._log_gains, f"new gains: v_o = {gains.v_o:.4g} m/s, {gains.compensation_text()}, "
                                                     f"ω = {gains.omega:.4g} rad/s, α = {alpha:.4g} rad", "info")
        if "command_limit" in names:
            self.command_limit = float(next(p.value for p in params if p.name == "command_limit"))
        if "gains_due_at" in names:  # the redesign for the parked instant has come (with the time of the next one)
            self.pairing.set_barrier(float(next(p.value for p in params if p.name == "gains_due_at")))
        return SetParametersResult(successful=True)

    def _malformed(self, what: str, exc: cdr.CdrError) -> None:
        self.counts["malformed_states"] += 1
        rc.warn_throttled(self, self._log_state, f"ignored malformed {what}: {exc}")

    def _on_velocity(self, raw: bytes) -> None:
        self._timed(self._take_velocity, raw)

    def _on_state(self, raw: bytes) -> None:
        self._timed(self._take_state, raw)

    def _timed(self, take: Callable[[bytes], None], raw: bytes) -> None:
        """Take one half of a state; when it completes the pair and the command goes out, keep the callback's CPU."""
        t0 = time.thread_time_ns()
        answered = self.counts["answered"]
        take(raw)
        if self.counts["answered"] != answered:
            self.command_cpu_ns.append(time.thread_time_ns() - t0)
            if self.cpu_at_first is None:
                self.cpu_at_first = (time.process_time(), self.counts["answered"])

    def _take_velocity(self, raw: bytes) -> None:
        try:
            ns, v = cdr.parse_twist_stamped(raw)
        except cdr.CdrError as exc:
            self._malformed("head velocity", exc)
            return
        self.pairing.on_velocity(ns, v)

    def _take_state(self, raw: bytes) -> None:
        try:
            msg = self.state_cdr.read(raw)
        except cdr.CdrError as exc:
            self._malformed("joint state", exc)
            return
        n = self.law.n
        if len(msg.position) != n or len(msg.velocity) != n:
            rc.warn_throttled(self, self._log_state, f"ignored joint state with {len(msg.position)} positions for {n} joints")
            return
        self.pairing.on_state(msg.stamp_ns, msg)

    def _publish(self, msg: cdr.JointStateReading, v: float) -> None:
        stamp_ns = msg.stamp_ns
        raw = self.law.torque(np.asarray(msg.position), np.asarray(msg.velocity), v, wire.seconds(stamp_ns))
        tau = limited(raw, self.command_limit)  # within the motors' limit, the law's direction kept
        if tau is not raw:
            self.counts["limited"] += 1
        effort = tau.tolist()
        frame = wire.sign_command(self.command_key, stamp_ns, effort) if self.command_key is not None else ""
        self.pub.publish(self.command_cdr.serialize(stamp_ns, (), (), effort, frame))
        self.counts["answered"] += 1

    def command_cost(self) -> dict[str, float]:
        """µs of CPU per command: the answering callback's p50 and p99 (reading the state, law (12), writing and
        publishing the command; the executor's taking of the two messages is not in it), and the whole process's
        CPU over the commands answered since the first (every thread: DDS, timers, diagnostics)."""
        cpu = np.fromiter(self.command_cpu_ns, float, len(self.command_cpu_ns)) * 1e-3
        p50, p99 = (float(x) for x in np.percentile(cpu, (50, 99))) if cpu.size else (float("nan"), float("nan"))
        first = self.cpu_at_first
        n = self.counts["answered"] - first[1] if first is not None else 0
        per = 1e6 * (time.process_time() - first[0]) / n if first is not None and n > 0 else float("nan")
        return {"command_cpu_p50_us": round(p50, 1), "command_cpu_p99_us": round(p99, 1),
                "process_cpu_per_command_us": round(per, 1)}

    def _barrier_watch(self) -> None:
        line = self.pairing.watch()
        if line is not None:
            self.get_logger().warning(line)

    def _diagnose(self) -> tuple[bytes, str, dict[str, object]]:
        """Gains in force and what was refused or timed out: WARN when a gain set was refused or a barrier timed out."""
        g = self.law.gains
        values: dict[str, object] = {"law": self.kind, "command_limit": self.command_limit,
                                     "v_o": g.v_o, "k_c": g.k_c, "k_c_motor": g.k_c_motor.tolist(), "rho_o": g.rho_o,
                                     "omega": g.omega, "eta": g.eta,
                                     "alpha": self.alpha, "gains_due_at": self.pairing.gains_due_at,
                                     "parked": self.pairing.parked is not None, "signed": self.command_key is not None,
                                     "barrier_timeouts": self.pairing.barrier_timeouts,
                                     "thread_priority": self.thread_priority, **self.counts,
                                     **self.containment.counts}
        notes = []
        if self.counts["refused_gain_sets"]:
            notes.append(f"{self.counts['refused_gain_sets']} gain sets refused")
        if self.pairing.barrier_timeouts:
            notes.append(f"{self.pairing.barrier_timeouts} redesign barriers timed out")
        if self.counts["limited"] > 0.01 * max(1, self.counts["answered"]):  # as the simulator warns of its saturation
            notes.append(f"{100 * self.counts['limited'] / self.counts['answered']:.1f} % of the commands scaled down to "
                         f"command_limit {self.command_limit:g} N·m")
        if (note := rc.priority_note(self.thread_priority_asked, self.thread_priority)) is not None:
            notes.append(note)
        if self.containment.counts["refused_requests"] or self.containment.counts["contained_errors"]:
            notes.append(f"{self.containment.counts['refused_requests']} requests refused, "
                         f"{self.containment.counts['contained_errors']} errors contained")
        values.update(self.command_cost())
        what = "law (12)" if self.kind == "entrainment" else f"tracking (bandwidth {self.bandwidth:g} ω)"
        message = f"{what} at v_o {g.v_o:.4g} m/s, {g.compensation_text()}, α {self.alpha:.4g} rad; {self.counts['answered']} answered"
        return (DiagnosticStatus.WARN if notes else DiagnosticStatus.OK), "; ".join([message, *notes]), values


def _spin(node: ControllerNode) -> None:
    spinning.spin_node(node, node.spinner)


def main(args: list[str] | None = None) -> int:
    """Run the controller node (``ros2 run fliptail controller``)."""
    return rc.run_node(ControllerNode, args, _spin)


if __name__ == "__main__":
    raise SystemExit(main())
