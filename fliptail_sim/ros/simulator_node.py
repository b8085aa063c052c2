"""The simulator node: the stepping protocol (:mod:`fliptail_sim.stepping`) on DDS.

Publishes ``/fliptail/joint_states`` (θ, θ', applied τ), ``/fliptail/head_velocity`` (v in
linear.x), ``/clock`` (every ``clock_period`` of sim time), ``~/markers`` (the body as a
visualization_msgs/MarkerArray in frame ``world``, every ``marker_period`` while the topic has a
reader) and the latched ``~/status``; subscribes ``/fliptail/torque_command`` (a JointState whose
effort is τ and whose stamp is the stamp of the state it answers). Lockstep and realtime, command
checks, holds, timeouts and the envelope are the :class:`~fliptail_sim.stepping.Stepper`'s; this
node turns messages into its calls and its states into messages.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import replace
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from fliptail_sim import cdr, wire
from fliptail_sim.envelope import TORQUE_LIMIT_RANGE
from fliptail_sim.mujoco_options import CHOICE_DESCRIPTIONS, FLUIDS, HEADS, OPTION_RANGES, MujocoOptions
from fliptail_sim.mujoco_world import MujocoPlant
from fliptail_sim.plant import make_state, random_initial_state
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros import spinning
from fliptail_sim.ros.diagnostics import SlackTimer
from fliptail_sim.ros.markers import body_markers, clear_markers
from fliptail_sim.ros.trail_message import trail_message
from fliptail_sim.state import dtheta, position, speed, theta
from fliptail_sim.stepping import LOCKSTEP_COMMAND_TIMEOUT, MODES, TORQUE_LIMIT, Envelope, Stepper, SteppingConfig, Verdict
from fliptail_sim.trail import TRAIL_SECONDS_MAX, Trail
from fliptail_sim.validation import ConfigError, FliptailError, FloatArray, choice
from fliptail_sim.worlds import MODELS, WORLD_PARAMETERS, changed_world, hand_over, make_plant

#: Wall seconds between lockstep watchdog checks (start-up, command timeout, re-send, hold expiry): the timeout's resolution.
WATCHDOG_PERIOD = 0.05


#: Wall seconds after which a hold is reported (WARN), at most half of ``hold_timeout``.
HOLD_WARN_AFTER = 5.0

class SensorNoise:
    """White noise on what the simulator publishes (θ, θ', v), seeded: the plant itself stays exact."""

    def __init__(self, sigma: tuple[float, float, float], seed: int) -> None:
        self.sigma = sigma
        self.rng = np.random.default_rng(seed)

    @classmethod
    def from_parameters(cls, sigma: list[float], seed: int) -> SensorNoise | None:
        """The noise ``sensor_noise`` asks for (None for none); a value that is not three σ ≥ 0 is refused."""
        if len(sigma) != 3 or not all(math.isfinite(s) and s >= 0.0 for s in sigma):
            raise ConfigError(f"sensor_noise must be three finite σ ≥ 0 (θ rad, θ' rad/s, v m/s), got {sigma}")
        return None if not any(sigma) else cls((float(sigma[0]), float(sigma[1]), float(sigma[2])), seed)

    def measure(self, th: FloatArray, dth: FloatArray, v: float) -> tuple[FloatArray, FloatArray, float]:
        """The noisy readings of one state."""
        s = self.sigma
        return (th + self.rng.normal(0.0, s[0], th.shape), dth + self.rng.normal(0.0, s[1], dth.shape),
                v + float(self.rng.normal(0.0, s[2])))


def declare_parameters(node: Node) -> None:
    """Declare the simulator's own parameters (the body's are :func:`~fliptail_sim.ros.parameters.declare_body`'s)."""
    ro = True
    d = Envelope()
    node.declare_parameter("model", "bilinear", rc.choice_descriptor(MODELS, "the simulated body: bilinear (1)-(2), the "
                                                                           "nonlinear fliptail of Section V.D, or the "
                                                                           "fliptail in MuJoCo", ro))
    o = MujocoOptions()
    node.declare_parameter("fluid", o.fluid, rc.choice_descriptor(FLUIDS, CHOICE_DESCRIPTIONS["fluid"], ro))
    node.declare_parameter("head", o.head, rc.choice_descriptor(HEADS, CHOICE_DESCRIPTIONS["head"], ro))
    for name, (lo, hi, unit, what) in OPTION_RANGES.items():
        node.declare_parameter(name, getattr(o, name), rc.float_range(lo, hi, f"MuJoCo world, {what}, {unit}", ro))
    node.declare_parameter("mode", "lockstep", rc.choice_descriptor(MODES, "stepping protocol", ro))
    node.declare_parameter("control_period", 0.005, rc.float_range(1e-4, 1.0, "torque hold time, s", ro))
    node.declare_parameter("plant_step", 0.005, rc.float_range(1e-5, 0.1, "RK4 step, s", ro))
    node.declare_parameter("seed", 0, rc.int_range(0, 2**31 - 1, "seed of the random initial state", ro))
    node.declare_parameter("initial_state", [0.0], ParameterDescriptor(
        description="θ (n), θ' (n), v: overrides the seed when it has 2n+1 entries", read_only=ro))
    node.declare_parameter("torque_limit", TORQUE_LIMIT, rc.float_range(*TORQUE_LIMIT_RANGE, "|τ_i| limit, N·m (saturation)"))
    node.declare_parameter("command_timeout", 0.5, rc.float_range(
        1e-3, 60.0, "realtime: sim s the last command is held when answers are missing, then zero torque"))
    node.declare_parameter("lockstep_command_timeout", LOCKSTEP_COMMAND_TIMEOUT, rc.float_range(
        1e-3, 600.0, f"lockstep: wall s without an answer before the plant runs on with zero torque at real-time pace "
        f"(checked every {WATCHDOG_PERIOD:g} s)"))
    node.declare_parameter("clock_period", 0.02, rc.float_range(0.0, 1.0, "sim s between /clock messages (0 = every step)", ro))
    node.declare_parameter("marker_period", 0.05, rc.float_range(0.0, 10.0, "sim s between ~/markers (0 = off)", ro))
    node.declare_parameter("markers_follow_head", True, ParameterDescriptor(
        description="draw ~/markers in frame fliptail_follow that moves with the head, over a grid fixed in the water "
                    "(false: in frame world)", read_only=ro))
    node.declare_parameter("wait_for_subscribers", 1, rc.int_range(1, 100, "readers of both state topics to match before t = 0 "
                                                                         "(writable until t = 0)"))
    node.declare_parameter("wait_for_velocity_readers", 0, rc.int_range(
        0, 100, "readers of head_velocity to match before t = 0 (the designer's speed loop reads it alone); 0 = as "
        "wait_for_subscribers (writable until t = 0)"))
    node.declare_parameter("start_held", False, ParameterDescriptor(
        description="hold t = 0, the readers matched or not, until hold_at is set (fliptail up starts the simulator "
                    "beside the other nodes and sets it once the first design is in)", read_only=ro))
    node.declare_parameter("average_window", 10.0, rc.float_range(0.01, 1e4, "s of sim time behind ~/status average_speed"))
    node.declare_parameter("hold_at", 0.0, rc.float_range(0.0, 1e7, "lockstep: pause at this sim time, before publishing its "
                                                            "state, until the value is moved on (0 = never)"))
    node.declare_parameter("hold_timeout", 60.0, rc.float_range(0.1, 3600.0, "wall s a hold may last before the run goes on "
                                                                      "(read-only: no client can lengthen it)", ro))
    node.declare_parameter("trail_seconds", 0.0, rc.float_range(
        0.0, TRAIL_SECONDS_MAX, "sim s of the latest published states kept and sent once on ~/trail when the run "
        "reaches its duration (0 = none; fliptail up reads its report's final window from it)"))
    node.declare_parameter("status_period", 1.0, rc.float_range(0.01, 60.0, "wall s between ~/status messages", ro))
    node.declare_parameter("duration", 0.0, rc.float_range(0.0, 1e7, "simulated seconds, 0 = run until stopped", ro))
    node.declare_parameter("theta_max", d.theta_max, rc.float_range(0.1, 100.0, "envelope: largest |θ_i|, rad", ro))
    node.declare_parameter("dtheta_max", d.dtheta_max, rc.float_range(0.1, 1e5, "envelope: largest |θ'_i|, rad/s", ro))
    node.declare_parameter("speed_max", d.speed_max, rc.float_range(0.01, 1e3, "envelope: largest |v|, m/s", ro))
    node.declare_parameter("sensor_noise", [0.0, 0.0, 0.0], ParameterDescriptor(
        description="σ of the white noise on the published θ (rad), θ' (rad/s) and v (m/s): a robot's sensors (the plant "
                    "and the applied τ stay exact); 0 = none", read_only=ro))
    node.declare_parameter("realtime_missing_limit", 0.01, rc.float_range(
        0.0, 1.0, "realtime: the largest share of steps without a command before the run is reported short of its "
        "rate (WARN on /diagnostics and ~/status, fliptail up --strict-realtime fails); keeping pace with the wall "
        "clock is always asked"))
    node.declare_parameter("sensor_noise_seed", 0, rc.int_range(0, 2**31 - 1, "seed of the sensor noise", ro))


def initial_state(node: Node, n: int) -> FloatArray:
    """The state at t = 0: ``initial_state`` (θ, θ', v) when it has 2n+1 entries, else random from ``seed``."""
    init = list(node.get_parameter("initial_state").value)
    if len(init) == 2 * n + 1:
        return make_state(init[:n], init[n : 2 * n], init[-1])
    if len(init) <= 1:
        return random_initial_state(n, int(node.get_parameter("seed").value))
    raise ConfigError(f"initial_state must have 2n+1 = {2 * n + 1} entries (θ, θ', v), got {len(init)}")


def stepping_config(node: Node, mode: str, names: tuple[str, ...]) -> SteppingConfig:
    """The stepping protocol's settings from the node's parameters."""
    gp = node.get_parameter
    return SteppingConfig(
        mode=mode, period_ns=round(gp("control_period").value * 1e9), plant_step=float(gp("plant_step").value),  # type: ignore[arg-type]
        names=names, duration=float(gp("duration").value), command_timeout=float(gp("command_timeout").value),
        lockstep_command_timeout=float(gp("lockstep_command_timeout").value),
        torque_limit=float(gp("torque_limit").value), hold_timeout=float(gp("hold_timeout").value),
        envelope=Envelope.from_mapping({k: gp(k).value for k in ("theta_max", "dtheta_max", "speed_max")}),
    )


class SimulatorNode(Node):
    """The simulator: the stepping protocol on DDS, the clock, the status, the markers."""
    def __init__(self) -> None:
        super().__init__(wire.SIMULATOR, namespace=wire.NS)
        self.containment = rc.Containment(self)
        rc.contain_parameter_services(self, self.containment)
        body = rc.declare_body(self, writable=WORLD_PARAMETERS)  # the world may change during a run
        declare_parameters(self)
        self.spinner = rc.declare_spinner(self)

        gp = self.get_parameter
        self.model_kind = choice("model", gp("model").value, MODELS, ConfigError)
        mode = choice("mode", gp("mode").value, MODES, ConfigError)
        self.body = body
        self.n = body.n
        self.names = wire.joint_names(self.n)
        self.mujoco_options = ({k: gp(k).value for k in MujocoOptions.NAMES} if self.model_kind == "mujoco" else None)
        plant = make_plant(body, self.model_kind, self.mujoco_options)
        config = stepping_config(self, mode, tuple(self.names))
        x0 = initial_state(self, self.n)
        # one throw-away step on a plant of its own loads the compiled kernels now (about a second), not at t = 0
        with np.errstate(all="ignore"):
            make_plant(body, self.model_kind, self.mujoco_options).advance(x0, np.zeros(self.n), config.period,
                                                                          config.plant_step)
        # the loop's priority once the start-up work is done (SCHED_FIFO for the kernels' compile would hold a core)
        self.thread_priority_asked, self.thread_priority = rc.declare_thread_priority(self)  # asked, in force
        self.stepper = Stepper(plant, x0, config, self._publish_state,
                               average_window=float(gp("average_window").value))
        self.stepper.hold_at = float(gp("hold_at").value)
        self.noise = SensorNoise.from_parameters(list(gp("sensor_noise").value), int(gp("sensor_noise_seed").value))
        self.clock_period_ns = round(float(gp("clock_period").value) * 1e9)
        self.next_clock_ns = 0
        self.marker_period_ns = round(float(gp("marker_period").value) * 1e9)
        self.markers_follow = bool(gp("markers_follow_head").value)
        self.next_marker_ns = 0
        self.missing_limit = float(gp("realtime_missing_limit").value)
        self.trail = Trail(self.n, config.period, float(gp("trail_seconds").value))
        self._reader_counts(int(gp("wait_for_subscribers").value), int(gp("wait_for_velocity_readers").value))
        self.released = not bool(gp("start_held").value)  # start_held: t = 0 waits for hold_at to be set
        try:
            self.command_key = wire.command_key(os.environ)
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
        if self.command_key is None:
            self.get_logger().warning(f"torque commands are not signed ({wire.COMMAND_KEY_ENV} unset): any publisher on "
                                      f"{wire.TORQUE_COMMAND} reaches the plant (fliptail up signs them; see the README)")
        self.refusals = rc.Throttle()
        self.world_changes = 0  # runtime changes of the world parameters (WORLD_PARAMETERS)
        self.finished = False  # the requested duration was reached and reported
        self.failure_reported = False
        self.held_reported = False
        # a hold longer than this (wall s) is a WARN on /diagnostics and in the log: fliptail up's own last well under it
        self.hold_warn_after = min(HOLD_WARN_AFTER, 0.5 * config.hold_timeout)
        self.long_hold_logged = False

        self.pub_state = rc.publisher(self, JointState, wire.JOINT_STATES, rc.STREAM_QOS)
        self.pub_vel = rc.publisher(self, TwistStamped, wire.HEAD_VELOCITY, rc.STREAM_QOS)
        self.pub_clock = rc.publisher(self, Clock, wire.CLOCK, wire.TOPICS_BY_NAME[wire.CLOCK].qos.profile())
        self.pub_status = rc.publisher(self, DiagnosticStatus, "~/status", rc.LATCHED_QOS)
        self.pub_markers = rc.publisher(self, MarkerArray, "~/markers", wire.MARKER_QOS.profile())
        self.pub_trail = rc.publisher(self, Float64MultiArray, "~/trail", rc.LATCHED_QOS)
        self.state_cdr, self.velocity_cdr = cdr.JointStateWriter(self.names), cdr.TwistWriter(wire.WORLD_FRAME)
        # the controller's commands: n efforts, its signature (or no frame) in frame_id, read at fixed offsets
        self.command_cdr = cdr.JointStateReader(self.names, wire.SIGNATURE_LENGTH if self.command_key else 0, (0, 0, self.n))
        guard = self.containment.guard
        # raw: a command is read straight from its CDR (cdr.JointStateReader), cheaper than rclpy's
        # deserialisation (every period, and under a flood of bad commands); the streams go out as CDR too
        self.sub_cmd = rc.subscription(self, JointState, wire.TORQUE_COMMAND, guard("torque command", self._on_command), rc.STREAM_QOS,
                                       raw=True)
        if mode == "lockstep":
            rc.wall_timer(self, WATCHDOG_PERIOD, guard("lockstep watchdog", self._lockstep_watchdog))
        else:
            self.tick_timer = rc.wall_timer(self, config.period, guard("realtime tick", self._realtime_tick))
            self.grid0 = 0  # realtime: steady ns of step 0 on the timer's grid (one period before step 1 is due)
        # realtime: ~/status and /diagnostics (about 0.25 ms of CPU each) wait for the slack after a step's command, so
        # that they do not hold up the next tick or the command they would overlap (SlackTimer)
        self.status_timer = SlackTimer(self._publish_status, deferred=mode == "realtime")
        rc.wall_timer(self, float(gp("status_period").value), guard("status", self.status_timer.tick))
        self.diagnostics = rc.Diagnostics(self, self._diagnose, deferred=mode == "realtime")
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"{mode} simulation of the {self.model_kind} fliptail, n = {self.n}, κ = {body.kappa:g}, μ_n = {body.mu_n:g}, "
            f"μ_t = {body.mu_t:g}, m_o = {body.m_o:g}, l_o = {body.l_o:g}, control period {config.period * 1e3:g} ms, "
            f"plant step {config.plant_step * 1e3:g} ms, duration {'unbounded' if config.duration == 0 else f'{config.duration:g} s'}"
        )

    # ---------------------------------------------------------------- parameters
    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        st = self.stepper
        changes = {p.name: p.value for p in params}
        hold = changes.get("hold_at")
        if hold is not None and 0.0 < hold < st.config.period:
            return SetParametersResult(successful=False, reason=f"hold_at must be 0 (no hold) or at least one control period "
                                                                f"({st.config.period:g} s), got {hold!r}")
        waits = {k: int(v) for k, v in changes.items() if k in ("wait_for_subscribers", "wait_for_velocity_readers")}
        if waits and st.started:
            return SetParametersResult(successful=False, reason=f"{', '.join(waits)} can change only before t = 0; the "
                                                                f"run has started (t = {st.t:g} s)")
        world = {k: float(v) for k, v in changes.items() if k in WORLD_PARAMETERS}
        if world:
            try:
                body = changed_world(self.body, world)
                plant = make_plant(body, self.model_kind, self.mujoco_options)
            except FliptailError as exc:
                return SetParametersResult(successful=False, reason=f"refused world change {world}: {exc}")
            was = {k: getattr(self.body, k) for k in world}
            self.body, st.plant = body, hand_over(st.plant, plant)  # the next step advances the new world from the state it is in
            self.world_changes += 1
            self.get_logger().info(f"the world changed at sim t = {st.t:.4f} s: " + ", ".join(
                f"{k} {was[k]:g} → {v:g}" for k, v in world.items()))
            self._publish_status()  # the bag has the change at its sim time, not at the next status tick
        cfg = st.config
        st.config = replace(cfg, torque_limit=float(changes.get("torque_limit", cfg.torque_limit)),
                            command_timeout=float(changes.get("command_timeout", cfg.command_timeout)),
                            lockstep_command_timeout=float(changes.get("lockstep_command_timeout",
                                                                       cfg.lockstep_command_timeout)))
        if "average_window" in changes:
            st.set_average_window(float(changes["average_window"]))
        if "trail_seconds" in changes:
            self.trail.resize(float(changes["trail_seconds"]))
        self.missing_limit = float(changes.get("realtime_missing_limit", self.missing_limit))
        if waits:
            self._reader_counts(*(waits.get(k, int(self.get_parameter(k).value))
                                  for k in ("wait_for_subscribers", "wait_for_velocity_readers")))
        if hold is not None:
            st.set_hold_at(float(hold))
            self.released = True  # a start held (start_held) goes on once the readers are matched
        return SetParametersResult(successful=True)

    # ---------------------------------------------------------------- messages
    def _publish_state(self, ns: int) -> None:
        st = self.stepper
        n = self.n
        x = st.state
        if self.marker_period_ns and ns >= self.next_marker_ns:
            if self.pub_markers.get_subscription_count() > 0:  # built only for a viewer (RViz, Foxglove, a recorder)
                self.pub_markers.publish(body_markers(theta(x, n), float(position(x, n)), self.body.l_o,
                                                      rc.stamp_from_ns(ns), self.markers_follow))
            self.next_marker_ns = ns + self.marker_period_ns
        if ns >= self.next_clock_ns:
            self.pub_clock.publish(cdr.clock_bytes(ns))
            self.next_clock_ns = ns + self.clock_period_ns
        th, dth, v = theta(x, n), dtheta(x, n), float(speed(x, n))
        if self.noise is not None:
            th, dth, v = self.noise.measure(th, dth, v)
        # as bytes (fliptail_sim.cdr): the same CDR as the messages, a third of rclpy's CPU per publish
        self.pub_vel.publish(self.velocity_cdr.serialize(ns, v))
        self.pub_state.publish(self.state_cdr.serialize(ns, th, dth, st.tau))
        self.trail.add(ns, v, th, st.tau)

    def _on_command(self, raw: bytes) -> None:
        try:
            cmd = self.command_cdr.read(raw)
        except cdr.CdrError as exc:
            self.stepper.counts["rejected"] += 1
            if (note := self.refusals()) is not None:
                self.get_logger().warning(f"rejected torque command: {exc}; it does not reach the plant{note}")
            return
        key = self.command_key
        trusted = key is None or (len(cmd.effort) == self.n and cmd.frame_id.startswith(wire.SIGNATURE_PREFIX)
                                  and wire.signature_ok(key, cmd.stamp_ns, cmd.effort, cmd.frame_id))
        verdict, reason = self.stepper.on_command(cmd.stamp_ns, cmd.effort, cmd.names, trusted)
        if verdict in (Verdict.REJECTED, Verdict.FOREIGN) and (note := self.refusals()) is not None:
            self.get_logger().warning(f"{verdict.value} torque command (stamp {cmd.stamp_ns * 1e-9:.9f} s): {reason}; it does not "
                                      f"reach the plant{note}")
        self._after_step()
        if verdict is Verdict.QUEUED and not self.status_timer.in_slack():  # one of the two per slack at most
            self.diagnostics.in_slack()

    def _held_line(self, held_for: float) -> str:
        st = self.stepper
        return (f"held at t = {st.t:.3f} s for {held_for:.1f} s of wall time (hold_at {st.hold_at:g} s); released after "
                f"hold_timeout {st.config.hold_timeout:g} s")

    def _lockstep_watchdog(self) -> None:
        st = self.stepper
        if st.held and not self.long_hold_logged and st.clock() - st.hold_start > self.hold_warn_after:
            self.long_hold_logged = True  # once per hold: fliptail up's own holds end within a fraction of a second
            self.get_logger().warning(self._held_line(st.clock() - st.hold_start))
        elif not st.held:
            self.long_hold_logged = False
        if not st.started and not st.done:
            if self._readers_matched():
                st.start()
            return
        line = st.watchdog()
        if line:
            self.get_logger().warning(line)
        self._after_step()

    def _reader_counts(self, subscribers: int, velocity: int) -> None:
        """The readers t = 0 waits for: ``subscribers`` of both state topics, at least as many of head_velocity."""
        self.wait_for_subscribers = subscribers
        self.wait_for_velocity_readers = max(subscribers, velocity)

    def _readers_matched(self) -> bool:
        """Whether t = 0 may come: the start released (``start_held``) and the controller and every reader asked for
        matched; in both modes."""
        return (self.released and self.sub_cmd.get_publisher_count() > 0
                and self.pub_state.get_subscription_count() >= self.wait_for_subscribers
                and self.pub_vel.get_subscription_count() >= self.wait_for_velocity_readers)

    def _realtime_tick(self) -> None:
        if not self.stepper.started and not self._readers_matched():
            return
        # the tick's own time on the timer's grid: the next call's, one period back (a late callback, or a second one
        # for one period, still names the period it is for; the stepper catches up or waits accordingly)
        until = self.tick_timer.time_until_next_call()
        period = self.stepper.config.period_ns
        now = time.monotonic_ns()
        grid = now + until - period if until is not None else None
        due = None
        if self.stepper.k == 0:  # until the first step: step 1 is due at the next grid time after the last one passed
            # (a first callback may come long after its own)
            self.grid0 = (now if grid is None else grid + (now - grid) // period * period) - period
        elif grid is not None:
            due = round((grid - self.grid0) / period)
        line = self.stepper.tick(due)
        if line:
            self.get_logger().warning(line)
        self._after_step()

    def _after_step(self) -> None:
        st = self.stepper
        if st.resumed is not None:
            t, wall = st.resumed
            st.resumed = None
            self.get_logger().info(f"torque commands are back at t = {t:.3f} s after {wall:.2f} s of zero torque")
        if st.held and not self.held_reported:
            self._publish_status()  # tell the waiting client at once that the hold is reached
        self.held_reported = st.held
        if not st.done:
            return
        if st.failure is not None:
            if not self.failure_reported:
                self.failure_reported = True
                self.get_logger().error(f"the simulation diverged: {st.failure}")
                self._publish_status()
            return
        if not self.finished:
            if self.trail.seconds > 0:
                self.pub_trail.publish(trail_message(self.trail.rows(), self.n))
            final = self._publish_status()
            rt = (f"; state to command p50 {final['latency_p50_ms']:.3f} ms, p99 {final['latency_p99_ms']:.3f} ms, "
                  f"{100 * st.missing_share():.2f} % of the steps without a command" if st.config.mode == "realtime" else "")
            self.get_logger().info(f"reached the duration {st.config.duration:g} s after {st.counts['steps']} steps "
                                   f"({final['steps_per_second']} steps/s, {final['cpu_per_step_us']} µs of CPU per step{rt})")
            self.finished = True

    # ---------------------------------------------------------------- status
    def status_values(self) -> dict[str, object]:
        """The stepper's status values, with the simulated world and what was contained."""
        vals = self.stepper.status_values()
        vals.update(realtime_shortfalls=self.stepper.realtime_shortfalls(self.missing_limit),
                    realtime_missing_limit=self.missing_limit, thread_priority=self.thread_priority,
                    model=self.model_kind, world={k: getattr(self.body, k) for k in self.body.FIELDS},
                    world_changes=self.world_changes, **self.containment.counts)
        plant = self.stepper.plant
        if self.mujoco_options is not None and isinstance(plant, MujocoPlant):
            x, y, yaw = plant.pose()
            vals.update(mujoco=self.mujoco_options, head_pose=[x, y, yaw], chain_asymmetry=plant.asymmetry())
        return vals

    def _level(self) -> tuple[bytes, str]:
        """The simulator's health: ERROR diverged; WARN zero torque, late or refused commands, saturation, held long."""
        st = self.stepper
        c = st.counts
        steps = max(1, c["steps"])
        if st.failure is not None:
            return DiagnosticStatus.ERROR, f"diverged: {st.failure}"
        if st.timed_out:
            return DiagnosticStatus.WARN, "zero torque: commands timed out"
        notes = st.realtime_shortfalls(self.missing_limit)
        if st.config.mode == "lockstep" and c["late"] + c["missing"] > 0.05 * steps:
            notes.append(f"{100 * (c['late'] + c['missing']) / steps:.1f} % of commands late or missing")
        if c["saturated"] > 0.01 * steps:
            notes.append(f"torque saturated in {100 * c['saturated'] / steps:.1f} % of the steps")
        if c["rejected"] or c["foreign"]:
            notes.append(f"{c['rejected']} malformed and {c['foreign']} foreign commands refused")
        if c["hold_timeouts"]:
            notes.append(f"{c['hold_timeouts']} holds expired")
        if (note := rc.priority_note(self.thread_priority_asked, self.thread_priority)) is not None:
            notes.append(note)
        if st.held and (held_for := st.clock() - st.hold_start) > self.hold_warn_after:
            notes.append(self._held_line(held_for))
        state = "finished" if st.done else ("held" if st.held else ("waiting for its readers" if not st.started else "running"))
        return (DiagnosticStatus.WARN if notes else DiagnosticStatus.OK), "; ".join([state, *notes])

    def _diagnose(self) -> tuple[bytes, str, dict[str, object]]:
        level, message = self._level()
        return level, message, self.status_values()

    def _publish_status(self) -> dict[str, object]:
        """Publish ``~/status``; returns the values it carried."""
        msg = DiagnosticStatus(name="fliptail/simulator", hardware_id="fliptail_sim")
        msg.level, msg.message = self._level()
        vals = self.status_values()
        msg.values = rc.signed_values(self.command_key, msg.name, msg.message, vals)
        self.pub_status.publish(msg)
        return vals


    def destroy_node(self) -> None:
        """Clear the body from every viewer (DELETEALL) before the node goes, however the run ended."""
        if self.marker_period_ns and self.context.ok() and self.pub_markers.get_subscription_count() > 0:
            self.pub_markers.publish(clear_markers(self.get_clock().now().to_msg()))
            self.pub_markers.wait_for_all_acked(Duration(seconds=0.5))
        super().destroy_node()


def _spin(node: SimulatorNode) -> None:
    spinning.spin_node(node, node.spinner, lambda: node.finished)
    if node.finished:
        # deliver the last states and the final status to every reader before the process goes
        for pub in (node.pub_state, node.pub_vel, node.pub_trail, node.pub_status):
            pub.wait_for_all_acked(Duration(seconds=2.0))


def main(args: list[str] | None = None) -> int:
    """Run the simulator node (``ros2 run fliptail simulator``)."""
    return rc.run_node(SimulatorNode, args, _spin)


if __name__ == "__main__":
    raise SystemExit(main())
