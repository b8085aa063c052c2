"""The designer node: target speed in, natural oscillation and gains out; the outer speed loop.

Its parameters ``target_speed``, ``strategy`` (amplitude | stiffness), ``alpha``, ``eta``,
``method``, ``kappa_min``/``kappa_max``, ``alpha_max`` are set through the standard parameter
services (``ros2 param set /fliptail/designer target_speed 0.26`` on a full ROS install, or
``fliptail set-speed 0.26``). Each request is designed in the set-parameters callback:

* an infeasible or invalid request is refused with the reason and changes nothing;
* a feasible one is pushed to the controller with ``set_parameters_atomically`` (one gain set,
  applied whole); if the controller refuses or cannot be reached, the request is refused too, so
  the designer's parameters always describe the gains in force;
* the accepted design is published, latched, on ``~/natural_oscillation``
  (diagnostic_msgs/DiagnosticStatus, values JSON-encoded) and logged.

The speed loop (``speed_loop: true``; :mod:`fliptail_control.theory.speed_loop`): the designer
reads ``/fliptail/head_velocity`` and moves the design speed v_cmd so that the measured average
reaches ``target_speed``; every update goes to the controller as one gain set. With
``redesign_barrier`` (lockstep) each push also names the sim time of the next update
(``gains_due_at``), and the controller answers that state only with the new gains, so a lockstep
run matches the offline loop. Disabling the loop keeps the design in force. With ``speed_loop_twin`` (read-only, on
by default) the loop's search for the world's fastest gait swims the twin's guess first
(:mod:`fliptail_control.offline.twin`): the designer then reads ``/fliptail/joint_states`` too while the loop runs,
pairs each state with its head velocity, and feeds the loop in the offline loop's order (the state before, with the
torque applied from it, then the new head speed), so a lockstep run still matches the offline loop with its twin.

Whenever the controller (re)appears, the designer pushes the design in force to it.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterEvent, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import qos_profile_parameter_events

from fliptail_control.offline.twin import Twin
from fliptail_control.policy.requests import LOOP_SETTINGS, SETTINGS, decide, design_from_values
from fliptail_control.policy.safety import load_kernel, steady_violation
from fliptail_control.ros.controller_link import ControllerLink
from fliptail_control.ros.settings import declare_body, declare_limits, declare_settings, settings_from_node
from fliptail_control.ros.world_watch import WorldWatch
from fliptail_control.theory.describe import design_text, loop_text
from fliptail_control.theory.design import Design, design_from_gains
from fliptail_control.theory.identification import WorldEstimator
from fliptail_control.theory.law import GAIN_NAMES, EntrainmentGains
from fliptail_control.theory.speed_loop import DEFAULT_GAIN, DEFAULT_UPDATE_PERIODS, SpeedLoop, SpeedLoopState
from fliptail_control.theory.world_design import IDENTIFY_HORIZON, PRIORITIES
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros import spinning
from fliptail_sim.validation import ConfigError, FliptailError, choice

CONTROLLER_DIAGNOSTICS = f"fliptail: {wire.CONTROLLER}"  # the controller's entry on /diagnostics
#: Sim seconds between the identified world's publications with the design (identify: true). In sim time: a wall-clock
#: timer left a lockstep run 25 s long, 2 s of wall time on a fast machine, with no estimate in its report.
WORLD_PUBLISH_PERIOD = 5.0



def design_message(design: Design, target_speed: float, loop: SpeedLoopState | None,
                   foreign: dict[str, float] | None = None, key: bytes | None = None,
                   world: dict[str, Any] | str | None = None) -> DiagnosticStatus:
    """The latched description: the design's summary, the user's target, v_cmd, the speed loop's state, and the gains in
    force on the controller when they are not this design (``foreign``, level WARN)."""
    s: dict[str, Any] = dict(design.summary())
    s["v_cmd"] = s["v_o"]
    s["target_speed"] = target_speed
    s["speed_loop"] = loop if loop is not None else {"enabled": False}
    s["body"] = {k: getattr(design.body, k) for k in design.body.FIELDS}
    st = DiagnosticStatus(name="fliptail/natural_oscillation", hardware_id="fliptail_designer", level=DiagnosticStatus.OK)
    st.message = design_text(s, target_speed) + (f"; {loop_text(loop)}" if loop else "")
    if loop is not None and loop["saturated"] and not loop["on_target"]:
        st.level = DiagnosticStatus.WARN
    s["gains_in_force"] = foreign if foreign is not None else "this design"
    if world is not None:
        s["world_identified"] = world  # the online identification's estimate (identify: true)
    if foreign is not None:
        st.level = DiagnosticStatus.WARN
        st.message += f"; the controller runs other gains (v_o {foreign['v_o']:.4g} m/s, k_c {foreign['k_c']:.4g} N·m/rad)"
    st.values = rc.signed_values(key, st.name, st.message, dict(s))
    return st


def gain_parameters(design: Design, extra: dict[str, object] | None = None) -> list[Any]:
    """The gain set as parameter messages (``n`` is the body's, read-only, and is not sent), with the body it is for
    (``gains_body``: the model's, or the world as identified) and ``extra``."""
    b = design.body
    values = ({k: v for k, v in design.gains().as_parameters().items() if k != "n"}
              | {"gains_body": [float(b.m_o), float(b.mu_n), float(b.mu_t), float(b.kappa)]} | (extra or {}))
    return [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]


class DesignerNode(Node):
    """The designer: the natural oscillation for the request in force, pushed to the controller; the speed loop."""

    def __init__(self) -> None:
        super().__init__(wire.DESIGNER, namespace=wire.NS)
        self.containment = rc.Containment(self)
        rc.contain_parameter_services(self, self.containment)
        self.body = declare_body(self)
        declare_settings(self, read_only=False)
        self.declare_parameter("push_timeout", 3.0, rc.float_range(0.1, 60.0, "s to wait for the controller"))
        self.declare_parameter("speed_loop", False, ParameterDescriptor(
            description="the outer speed loop: move the design speed v_cmd until the measured average speed is target_speed"))
        self.declare_parameter("speed_loop_gain", DEFAULT_GAIN, rc.float_range(
            0.05, 2.0, "speed loop: fraction of the speed error added to v_cmd per update (integral action)"))
        self.declare_parameter("speed_loop_periods", DEFAULT_UPDATE_PERIODS,
                               rc.int_range(1, 20, "speed loop: gait periods between updates"))
        self.declare_parameter("redesign_barrier", True, ParameterDescriptor(
            description="speed loop: each redesign names the sim time of the next (the controller's gains_due_at), so a lockstep "
                        "run applies it at exactly that instant; off in realtime"))
        self.limits = declare_limits(self)
        self.declare_parameter("identify", False, ParameterDescriptor(
            description="identify the world online (m_o, μ_n, μ_t, κ of the bilinear model) from the joint states, head "
                        "velocity and applied torques; the estimate goes out on ~/natural_oscillation and /diagnostics",
            read_only=True))
        self.declare_parameter("identify_priority", "speed", ParameterDescriptor(
            description="with identify: what the speed loop keeps where no natural oscillation of the identified body "
                        "reaches the target (low drag): speed (the model's design, on target) or shape (the world's "
                        "own natural oscillation at the identified design path's end, reported out of reach)",
            additional_constraints=f"one of {', '.join(PRIORITIES)}", read_only=True))
        self.declare_parameter("speed_loop_twin", True, ParameterDescriptor(
            description="speed loop: when the target is out of reach, the search for the world's fastest gait swims "
                        "first the fastest design of the world's twin (the exact body identified from the streams and "
                        "simulated, offline/twin.py); the designer then reads the joint states while the loop runs",
            read_only=True))
        self.key = rc.run_key()
        self.model = self.body.model()
        self.design = design_from_values(self.body, settings_from_node(self))
        if (unsafe := steady_violation(self.design, self.limits)) is not None:
            raise ConfigError(f"the designer's initial design is not safe to swim: {unsafe}")
        self.target = float(self.get_parameter("target_speed").value)
        self.foreign: dict[str, float] | None = None  # gains in force that are not this design (set by someone else)
        self.controller_gains: dict[str, object] = {}
        self.loop: SpeedLoop | None = None
        self.loop_sub: Any = None
        self.controller_seen = False
        self.link = ControllerLink(self.context, on_error=self.containment.error)
        self._adopting = False
        self._adopt_design_in_force(float(self.get_parameter("push_timeout").value))
        self.identify = bool(self.get_parameter("identify").value)
        self.priority = choice("identify_priority", str(self.get_parameter("identify_priority").value), PRIORITIES,
                               ConfigError)
        self.twin = bool(self.get_parameter("speed_loop_twin").value)
        self.world = WorldWatch(self, self.body) if self.identify else None
        #: the paired state streams the loop is fed from: the identification's, or the twin's own while the loop runs
        self.streams: WorldWatch | None = self.world
        self.world_published = -math.inf  # sim time of the estimate last published (WorldWatch.updated)
        self.estimate_published = False  # whether that publication carried an estimate ("not yet" before the first)
        if self.world is not None:
            self.world.on_estimate = self._publish_world
        self.pub = self.create_publisher(DiagnosticStatus, "~/natural_oscillation", rc.LATCHED_QOS)
        self._follow: dict[str, Any] = {}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.create_subscription(ParameterEvent, "/parameter_events", self.containment.guard("parameter events", self._on_event),
                                 qos_profile_parameter_events)
        self.controller_instance: str | None = None
        self.create_subscription(DiagnosticArray, wire.DIAGNOSTICS, self.containment.guard("diagnostics", self._on_diagnostics),
                                 wire.DIAGNOSTICS_QOS.profile())
        guard = self.containment.guard
        rc.wall_timer(self, 0.2, guard("controller watch", self._watch_controller))
        self.refused = 0
        self._log_push, self._log_refusal = rc.Throttle(5.0), rc.Throttle(1.0)
        self.diagnostics = rc.Diagnostics(self, self._diagnose)
        if bool(self.get_parameter("speed_loop").value):
            self._start_loop(self._loop_settings({}))
        self.publish_design()
        self._log_design("initial design")
        threading.Thread(target=self._load_kernel, name="designer_kernel", daemon=True).start()

    def _load_kernel(self) -> None:
        """The switch checks' compiled loop, loaded once the initial design is out (:func:`~.safety.load_kernel`)."""
        try:
            load_kernel(self.design, self.limits)
        except Exception as exc:  # the checks stay on the Python loop: the same verdicts, slower
            self.get_logger().warning(f"the compiled loop could not be loaded ({type(exc).__name__}: {exc}); switch checks "
                                      "run on the Python loop")

    # ------------------------------------------------------------------ the design in force
    def _adopt_design_in_force(self, timeout: float) -> None:
        """A designer that (re)starts beside a running controller takes up the gains in force instead of pushing its
        file's design over them (a restarted designer must not undo a set-speed)."""
        values = self.link.gains_in_force(timeout)
        if values is None:
            return  # no controller yet: it gets this design when it appears
        self.controller_gains = values
        try:
            gains = EntrainmentGains.from_parameters({"n": self.body.n, **values})
            if np.allclose(gains.R_dagger, self.design.gains().R_dagger) and gains.v_o == self.design.oscillation.v_o:
                return
            design = design_from_gains(self.body, gains, str(self.get_parameter("method").value))
        except FliptailError as exc:
            self.get_logger().warning(f"the controller's gains are not a design of this body ({exc}); pushing this node's design")
            return
        self.design, self.target = design, design.target_speed
        self._adopting = True
        try:
            self.set_parameters([Parameter("target_speed", value=design.target_speed), Parameter("target_kappa_eff", value=0.0),
                                 Parameter("strategy", value=design.strategy),
                                 Parameter("alpha", value=design.alpha), Parameter("eta", value=design.eta)])
        finally:
            self._adopting = False
        self.controller_seen = True
        self.get_logger().info(f"took up the design in force on the controller: v_o {design.target_speed:.4g} m/s, κ_eff "
                               f"{design.kappa_eff:.4g}, α {design.alpha:.4g} rad")

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        """A restarted controller shows a new ``instance`` on /diagnostics (about once a second). This catches the
        restarts whose parameter declarations went out before the designer's /parameter_events subscription matched
        the new process (a volatile topic: those events are simply lost)."""
        for status in msg.status:
            if status.name != CONTROLLER_DIAGNOSTICS:
                continue
            instance = next((kv.value for kv in status.values if kv.key == "instance"), None)
            if instance is None:
                continue
            if self.controller_instance is not None and instance != self.controller_instance:
                self.get_logger().info("the controller restarted (a new instance on /diagnostics): pushing the design in force")
                self.controller_seen = False  # the watch pushes the design in force to it
            elif self.controller_instance is None and self.controller_seen:
                # the first controller this designer hears of may not be the one it pushed to or took its design from:
                # one restarted just after this designer did, before its /diagnostics came, is only told by its gains.
                # Asked off the executor: a redesign due meanwhile must not wait for the answer
                threading.Thread(target=self._check_first_controller, args=(self.design,), name="designer_first_controller",
                                 daemon=True).start()
            self.controller_instance = instance

    def _check_first_controller(self, design: Design) -> None:
        """Push the design in force again when the controller's gain parameters (the last set pushed, whatever its
        barrier) are not ``design``'s, and ``design`` is still in force (a push since has set them anyway). A stop that
        comes while it asks (the context going down under the service call) ends it quietly: a fresh-clone CI run's
        Ctrl-C at that moment printed this thread's traceback."""
        try:
            values = self.link.gains_in_force(1.0)
        except Exception as exc:
            if spinning.interrupted(exc, self.context):
                return
            raise
        if values is None or design is not self.design or self._same_gains(values):
            return
        self.get_logger().info("the controller's gains are not the design in force (a controller that started after "
                               "this designer's push): pushing the design in force")
        self.controller_seen = False  # the watch pushes the design in force to it

    def _same_gains(self, values: dict[str, object]) -> bool:
        """Whether gain parameters ``values`` are the design in force's (to 1e-12)."""
        mine = self.design.gains().as_parameters()
        return all(np.allclose(np.asarray(values[k], dtype=float), np.asarray(mine[k], dtype=float), rtol=1e-12, atol=0.0)
                   for k in GAIN_NAMES if k != "n" and k in values)

    def _on_event(self, msg: ParameterEvent) -> None:
        """Follow the controller's gains; flag a gain set in force that is not this node's design."""
        if msg.node != wire.CONTROLLER_NODE:
            return
        if any(p.name in GAIN_NAMES for p in msg.new_parameters):  # declared: a controller (re)started
            self.controller_seen = False  # the watch pushes the design in force to it
            self.controller_gains = {}
        for p in (*msg.new_parameters, *msg.changed_parameters):
            if p.name in GAIN_NAMES:
                self.controller_gains[p.name] = parameter_value_to_python(p.value)
        if not all(k in self.controller_gains for k in GAIN_NAMES if k != "n"):
            return
        same = self._same_gains(self.controller_gains)
        foreign = None if same else {k: float(self.controller_gains[k]) for k in ("v_o", "k_c", "rho_o", "omega", "eta")}  # type: ignore[arg-type]
        if foreign != self.foreign:
            self.foreign = foreign
            if foreign is not None:
                self.get_logger().warning(f"the gains in force on the controller are not this design (someone else set them: "
                                          f"v_o {foreign['v_o']:.4g} m/s, k_c {foreign['k_c']:.4g} N·m/rad)")
            self.publish_design()

    # ------------------------------------------------------------------ describing
    def loop_state(self) -> SpeedLoopState | None:
        """The speed loop's state, or None when it is off."""
        return None if self.loop is None else self.loop.state()

    def publish_design(self) -> None:
        """Publish the design in force on the latched ``~/natural_oscillation``."""
        world = self.world.summary() if self.world is not None else None
        self.pub.publish(design_message(self.design, self.target, self.loop_state(), self.foreign, self.key, world))
        self.world_published = self.world.updated if self.world is not None else -math.inf
        self.estimate_published = self.world is not None and self.world.estimate is not None

    def _publish_world(self) -> None:
        """A new estimate of the world goes out with the design in force: the first one at once, then one every
        WORLD_PUBLISH_PERIOD s of sim time (a run whose sim time went back, a new one, at once again)."""
        w = self.world
        if w is None or w.estimate is None:
            return
        if not self.estimate_published or not 0.0 <= w.updated - self.world_published < WORLD_PUBLISH_PERIOD:
            self.publish_design()

    def _log_design(self, what: str) -> None:
        loop = "" if self.loop is None else f"; speed loop on (gain {self.loop.gain:g}, every {self.loop.update_periods} periods)"
        self.get_logger().info(f"{what}: {design_text(self.design.summary(), self.target)}{loop}")

    # ------------------------------------------------------------------ the controller
    def _barrier(self) -> dict[str, object]:
        """The redesign barrier to send with a push: the next update's sim time, or none."""
        if self.loop is not None and bool(self.get_parameter("redesign_barrier").value) and not math.isnan(self.loop.next_update):
            return {"gains_due_at": float(self.loop.next_update)}
        return {"gains_due_at": 0.0}

    def push(self, design: Design, barrier: dict[str, object] | None = None) -> str | None:
        """Send ``design``'s gains to the controller as one atomic set; None on success, else the reason."""
        return self.link.push(gain_parameters(design, barrier if barrier is not None else self._barrier()),
                              float(self.get_parameter("push_timeout").value))

    def _watch_controller(self) -> None:
        """Push the design in force whenever the controller (re)appears: a restarted one starts from the file's gains.

        A restart shows as the controller declaring its parameters again (/parameter_events): DDS may go on listing the
        dead controller's services for a while, so their presence alone does not tell a new controller from the old.
        """
        ready = self.link.ready()
        if ready and not self.controller_seen:
            err = self.link.push(gain_parameters(self.design, self._barrier()), 1.0)
            if err is None:
                self.get_logger().info("the controller is up: the design in force is pushed to it")
            else:
                rc.warn_throttled(self, self._log_push, f"the design in force could not be pushed to the controller yet: {err}")
                ready = False  # try again at the next tick
        self.controller_seen = ready

    # ------------------------------------------------------------------ the speed loop
    def _loop_settings(self, changes: dict[str, Any]) -> dict[str, Any]:
        vals = {k: self.get_parameter(k).value for k in LOOP_SETTINGS}
        vals.update({k: v for k, v in changes.items() if k in LOOP_SETTINGS})
        return vals

    def _start_loop(self, vals: dict[str, Any]) -> None:
        settings = settings_from_node(self)
        # with identify on, the loop designs for the world as identified (its own estimator, the offline loop's horizon);
        # with the twin, its search swims the twin's guess first (the same twin as the offline loop's)
        estimator = WorldEstimator(self.body, horizon=IDENTIFY_HORIZON) if self.identify else None
        guide = Twin(self.body, self.limits.control_period) if self.twin else None
        self.loop = SpeedLoop.from_design(self.design, self.target, (float(settings["kappa_min"]), float(settings["kappa_max"])),
                                          float(settings["alpha_max"]), float(vals["speed_loop_gain"]),
                                          int(vals["speed_loop_periods"]), estimator, guide, self.priority)
        self._wire_loop()

    def _stop_loop(self) -> None:
        self.loop = None
        self._wire_loop()

    def _wire_loop(self) -> None:
        """Feed the loop in force (or nothing): from the paired state streams when it has a twin or an estimator (the
        offline loop's order), else from its own head-velocity subscription; the twin's streams close with the loop."""
        loop = self.loop
        paired = loop is not None and (loop.guide is not None or loop.estimator is not None)
        if paired and self.streams is None:
            self.streams = WorldWatch(self, self.body, identify=False)
        if self.streams is not None:
            feeds = (loop.sample, loop.break_window, self._observe) if paired and loop is not None else (None, None, None)
            self.streams.sink, self.streams.sink_gap, self.streams.sink_velocity = feeds
            if not paired and self.streams is not self.world:
                self.streams.close()
                self.streams = None
        if (loop is None or paired) and self.loop_sub is not None:
            self.destroy_subscription(self.loop_sub)
            self.loop_sub = None
        elif loop is not None and not paired and self.loop_sub is None:
            self.loop_sub = rc.subscription(self, TwistStamped, wire.HEAD_VELOCITY,
                                            self.containment.guard("speed loop", self._on_velocity), rc.STREAM_QOS)

    def _on_velocity(self, msg: TwistStamped) -> None:
        self._observe(wire.seconds_from_stamp(msg.header.stamp), msg.twist.linear.x)

    def _observe(self, t: float, v: float) -> None:
        """A head-speed sample for the loop (its own subscription's, or a paired state's: :attr:`streams`)."""
        loop = self.loop
        if loop is None:
            return
        scheduled, updates = loop.next_update, loop.updates
        new = loop.observe(t, v)
        if new is None and loop.updates == updates and loop.next_update == scheduled:
            return
        # an update (moved or not), a postponement or the first schedule: the controller learns the next instant
        if new is not None:
            self.design = new
        err = self.push(self.design)
        if err is not None:
            rc.warn_throttled(self, self._log_push, f"speed loop: redesign not pushed: {err}", "error")
        if new is not None or loop.updates != updates:
            self.publish_design()

    # ------------------------------------------------------------------ requests
    def _refuse(self, changes: dict[str, Any], why: str) -> SetParametersResult:
        reason = f"refused {changes}: {why}"
        self.refused += 1
        rc.warn_throttled(self, self._log_refusal, reason)
        return SetParametersResult(successful=False, reason=reason)

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        """A request: decided by :func:`~fliptail_control.policy.requests.decide`, then the loop follows it and the
        controller takes the design; any refusal on the way leaves everything as it was."""
        if self._adopting:
            return SetParametersResult(successful=True)  # the parameters follow the design taken up from the controller
        changes = {p.name: p.value for p in params}
        if not any(k in SETTINGS or k in LOOP_SETTINGS for k in changes):
            return SetParametersResult(successful=True)
        loop_changes = {k: v for k, v in changes.items() if k in LOOP_SETTINGS}
        vals = self._loop_settings(loop_changes)
        loop_on = bool(vals["speed_loop"])
        try:
            decision = decide(self.body, settings_from_node(self), self.design, changes, self.loop, loop_on, self.limits)
        except FliptailError as exc:
            return self._refuse(changes, str(exc))
        design, target, values = decision.design, decision.target, decision.values
        old = (self.design, self.target, self.loop)
        self.design, self.target = design, target
        only_target = {k for k in changes if k in SETTINGS} <= {"target_speed"}
        try:
            if not loop_on:
                self._stop_loop()
            elif self.loop is not None and only_target and not (set(loop_changes) - {"speed_loop"}):
                self.loop.set_target(target)
            else:
                self._start_loop(vals)  # a new design path from this design (or new loop settings)
        except FliptailError as exc:
            self.design, self.target, self.loop = old
            self._wire_loop()
            return self._refuse(changes, str(exc))
        err = self.push(design)
        if err is not None:
            self.design, self.target, self.loop = old
            self._wire_loop()  # the old loop fed as before (or none)
            return self._refuse(changes, err)
        # the settings that follow from the request (a κ_eff request's speed and strategy, a speed request clearing a
        # κ_eff request) are set once the request itself is (post-set callback)
        self._follow = {k: values[k] for k in ("target_speed", "target_kappa_eff", "strategy")
                        if k not in changes and values[k] != self.get_parameter(k).value}
        self.publish_design()
        self._log_design("design in force kept" if decision.kept else "new design")
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, _params: list[Parameter]) -> None:
        follow, self._follow = self._follow, {}
        if not follow or self._adopting:
            return
        self._adopting = True
        try:
            self.set_parameters([Parameter(k, value=v) for k, v in follow.items()])
        finally:
            self._adopting = False

    def _diagnose(self) -> tuple[bytes, str, dict[str, object]]:
        """The design in force, the target and the speed loop: WARN when the controller runs other gains, the loop is
        out of reach, or requests were refused."""
        d = self.design
        loop = self.loop_state()
        values: dict[str, object] = {"target_speed": self.target, "v_cmd": d.oscillation.v_o, "kappa_eff": d.kappa_eff, "alpha": d.alpha,
                                     "period_s": d.oscillation.period, "strategy": d.strategy, "controller_up": self.controller_seen,
                                     "gains_in_force": self.foreign if self.foreign is not None else "this design",
                                     "speed_loop": loop if loop is not None else {"enabled": False}, "refused": self.refused,
                                     "world_identified": self.world.summary() if self.world is not None else "off",
                                     **self.containment.counts}
        notes = []
        if self.streams is not None:
            values["streams_lost"] = lost = self.streams.losses()
            if lost["gaps"] or lost["dropped"]:
                notes.append(f"the state streams lost states ({lost['gaps']} gaps, {lost['dropped']} halves unpaired): "
                             "the identification and the loop's measurement went without them")
        if self.foreign is not None:
            notes.append("the controller runs gains that are not this design")
        if loop is not None and loop["saturated"] and not loop["on_target"]:
            notes.append(loop["message"])
        if not self.controller_seen:
            notes.append("no controller")
        if self.refused:
            notes.append(f"{self.refused} requests refused")
        message = design_text(d.summary(), self.target)
        return (DiagnosticStatus.WARN if notes else DiagnosticStatus.OK), "; ".join([message, *notes]), values

    def destroy_node(self) -> None:
        """Close the line to the controller, then the node."""
        self.link.close()
        super().destroy_node()


def _spin(node: DesignerNode) -> None:
    spinning.spin_node(node, "events")


def main(args: list[str] | None = None) -> int:
    """Run the designer node (``ros2 run fliptail designer``)."""
    return rc.run_node(DesignerNode, args, _spin)


if __name__ == "__main__":
    raise SystemExit(main())
