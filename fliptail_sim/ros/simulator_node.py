"""The simulator node: integrates the plant with the torque held over each control period.

Publishes ``/fliptail/joint_states`` (θ, θ', applied τ), ``/fliptail/head_velocity`` (v in
linear.x), ``/clock`` (every ``clock_period`` of sim time), ``~/markers`` (the body as a
visualization_msgs/MarkerArray in frame ``world``, every ``marker_period`` while the topic has a
reader) and the latched ``~/status``;
subscribes ``/fliptail/torque_command`` (a JointState whose effort is τ and whose stamp is the
stamp of the state it answers).

Modes
-----
lockstep : publish the state at t_k, wait for the command stamped t_k, advance one control
    period. Deterministic for a given seed. If no answer comes within ``command_timeout`` wall
    seconds, the plant runs on with zero torque at real-time pace until answers return.
realtime : advance on a wall-clock timer. A tick without the answer to the previous state is
    counted ``missing`` and holds the last command; an answer arriving after its tick is counted
    ``late`` (and dropped); after ``command_timeout`` simulated seconds without a command, zero torque.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_system_default
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from fliptail_sim.geometry import chain_points
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import BilinearPlant, make_state, random_initial_state
from fliptail_sim.ros import plumbing as rc


def body_markers(theta: np.ndarray, x_o: float, l_o: float, stamp) -> MarkerArray:
    """The body for RViz/Foxglove: both chains as line strips and the head as a sphere, frame ``world``."""
    pts = chain_points(theta, x_o, l_o)
    arr = MarkerArray()
    for i, sign in enumerate((1.0, -1.0)):
        m = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, id=i, ns="fliptail_chain")
        m.header.stamp = stamp
        m.header.frame_id = "world"
        m.scale.x = 0.2 * l_o
        m.color.r, m.color.g, m.color.b, m.color.a = 0.1, 0.4, 0.9, 1.0
        m.pose.orientation.w = 1.0
        m.points = [Point(x=float(px), y=float(sign * py), z=0.0) for px, py in pts]
        arr.markers.append(m)
    head = Marker(type=Marker.SPHERE, action=Marker.ADD, id=2, ns="fliptail_head")
    head.header.stamp = stamp
    head.header.frame_id = "world"
    head.pose.position.x = float(x_o)
    head.pose.orientation.w = 1.0
    head.scale.x = head.scale.y = head.scale.z = 0.8 * l_o
    head.color.r, head.color.g, head.color.b, head.color.a = 0.9, 0.3, 0.1, 1.0
    arr.markers.append(head)
    return arr


#: Wall seconds between lockstep watchdog checks (start-up, command timeout, re-send): the timeout's resolution.
WATCHDOG_PERIOD = 0.05


class SimulatorNode(Node):
    def __init__(self) -> None:
        super().__init__(rc.SIMULATOR, namespace=rc.NS)
        body = rc.declare_body(self)
        ro = True
        self.declare_parameter("model", "bilinear", ParameterDescriptor(description="bilinear | nonlinear (Section V.D)", read_only=ro))
        self.declare_parameter("mode", "lockstep", ParameterDescriptor(description="lockstep | realtime", read_only=ro))
        self.declare_parameter("control_period", 0.005, rc.float_range(1e-4, 1.0, "torque hold time, s", ro))
        self.declare_parameter("plant_step", 0.005, rc.float_range(1e-5, 0.1, "RK4 step, s", ro))
        self.declare_parameter("seed", 0, rc.int_range(0, 2**31 - 1, "seed of the random initial state", ro))
        self.declare_parameter("initial_state", [0.0], ParameterDescriptor(
            description="θ (n), θ' (n), v: overrides the seed when it has 2n+1 entries", read_only=ro))
        self.declare_parameter("torque_limit", 0.5, rc.float_range(0.0, 1e3, "|τ_i| limit, N·m (0 = none)"))
        self.declare_parameter("command_timeout", 0.5, rc.float_range(
            1e-3, 60.0, f"s before zero torque (lockstep: wall s, checked every {WATCHDOG_PERIOD:g} s; realtime: sim s)"))
        self.declare_parameter("clock_period", 0.02, rc.float_range(0.0, 1.0, "sim s between /clock messages (0 = every step)", ro))
        self.declare_parameter("marker_period", 0.05, rc.float_range(0.0, 10.0, "sim s between ~/markers (0 = off)", ro))
        self.declare_parameter("wait_for_subscribers", 1, rc.int_range(1, 100, "readers of both state topics to match before t = 0", ro))
        self.declare_parameter("average_window", 10.0, rc.float_range(0.01, 1e4, "s of sim time behind ~/status average_speed"))
        self.declare_parameter("hold_at", 0.0, rc.float_range(0.0, 1e7, "lockstep: pause at this sim time, before publishing its "
                                                                "state, until the value is moved on (0 = never)"))
        self.declare_parameter("status_period", 1.0, rc.float_range(0.01, 60.0, "wall s between ~/status messages", ro))
        self.declare_parameter("duration", 0.0, rc.float_range(0.0, 1e7, "simulated seconds, 0 = run until stopped", ro))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        gp = self.get_parameter
        model_kind = self.model_kind = gp("model").value
        if model_kind not in ("bilinear", "nonlinear"):
            raise ValueError(f"model must be 'bilinear' or 'nonlinear', got {model_kind!r}")
        self.mode = gp("mode").value
        if self.mode not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        self.n = body.n
        self.names = rc.joint_names(self.n)
        self.plant = BilinearPlant(body.model()) if model_kind == "bilinear" else NonlinearFliptail(body)
        self.period_ns = round(gp("control_period").value * 1e9)
        self.period = self.period_ns * 1e-9
        self.plant_step = float(gp("plant_step").value)
        self.torque_limit = float(gp("torque_limit").value)
        self.timeout = float(gp("command_timeout").value)
        self.duration = float(gp("duration").value)
        self.avg_window = float(gp("average_window").value)
        self.hold_at = float(gp("hold_at").value)
        self.held = False
        self.clock_period_ns = round(float(gp("clock_period").value) * 1e9)
        self.next_clock_ns = 0
        self.marker_period_ns = round(float(gp("marker_period").value) * 1e9)
        self.next_marker_ns = 0
        self.wait_for_subscribers = int(gp("wait_for_subscribers").value)
        self.l_o = body.l_o
        self.track: deque[tuple[float, float]] = deque(maxlen=self._track_length())
        init = list(gp("initial_state").value)
        if len(init) == 2 * self.n + 1:
            self.state = make_state(init[: self.n], init[self.n : 2 * self.n], init[-1])
        elif len(init) <= 1:
            self.state = random_initial_state(self.n, int(gp("seed").value))
        else:
            raise ValueError(f"initial_state must have 2n+1 = {2 * self.n + 1} entries (θ, θ', v), got {len(init)}")

        self.k = 0  # step counter: sim time = k · period
        self.tau = np.zeros(self.n)
        self.last_valid_cmd: tuple[int, np.ndarray] | None = None  # (stamp ns, τ)
        self.pending_cmd: np.ndarray | None = None  # answer to the current state (lockstep/realtime)
        self.fallback = False
        self.done = False
        self.counts = dict(steps=0, commands=0, rejected=0, stale=0, late=0, missing=0, saturated=0, timeouts=0)
        self.latency = deque(maxlen=5000)
        self.sent_wall: dict[int, float] = {}
        self.wait_start = time.monotonic()
        self.last_send = 0.0
        self.started = False
        self.timed_out = False
        self.first_step_wall = self.last_step_wall = 0.0
        self.first_step_cpu = 0.0
        self.last_answered_ns = -1

        self.pub_state = rc.publisher(self, JointState, rc.JOINT_STATES, rc.STREAM_QOS)
        self.pub_vel = rc.publisher(self, TwistStamped, rc.HEAD_VELOCITY, rc.STREAM_QOS)
        self.pub_clock = rc.publisher(self, Clock, "/clock", qos_profile_system_default)
        self.pub_status = rc.publisher(self, DiagnosticStatus, "~/status", rc.LATCHED_QOS)
        self.pub_markers = rc.publisher(self, MarkerArray, "~/markers", 10)
        self.sub_cmd = rc.subscription(self, JointState, rc.TORQUE_COMMAND, self._on_command, rc.STREAM_QOS)
        if self.mode == "lockstep":
            rc.wall_timer(self, WATCHDOG_PERIOD, self._lockstep_watchdog)
        else:
            rc.wall_timer(self, self.period, self._realtime_tick)
        rc.wall_timer(self, float(gp("status_period").value), self._publish_status)
        self.get_logger().info(
            f"{self.mode} simulation of the {model_kind} fliptail, n = {self.n}, κ = {body.kappa:g}, control period "
            f"{self.period * 1e3:g} ms, plant step {self.plant_step * 1e3:g} ms, duration "
            f"{'unbounded' if self.duration == 0 else f'{self.duration:g} s'}"
        )

    # ---------------------------------------------------------------- parameters
    def _on_set_parameters(self, params):
        from rcl_interfaces.msg import SetParametersResult

        for p in params:
            if p.name == "torque_limit":
                self.torque_limit = float(p.value)
            elif p.name == "command_timeout":
                self.timeout = float(p.value)
            elif p.name == "average_window":
                self.avg_window = float(p.value)
                self.track = deque(self.track, maxlen=self._track_length())
            elif p.name == "hold_at":
                self.hold_at = float(p.value)
                if self.held and not self._hold_reached():
                    self.held = False
                    self._publish_state()  # go on: the state at the hold time goes out now
                    self.wait_start = time.monotonic()
        return SetParametersResult(successful=True)

    def _track_length(self) -> int:
        """Samples of (t, x_o) spanning ``average_window`` (to the nearest control period)."""
        return max(2, round(self.avg_window / self.period) + 1)

    def _hold_reached(self) -> bool:
        return self.mode == "lockstep" and self.hold_at > 0.0 and self.k * self.period >= self.hold_at - 1e-12

    # ---------------------------------------------------------------- helpers
    @property
    def stamp_ns(self) -> int:
        return self.k * self.period_ns

    def _publish_state(self) -> None:
        ns = self.stamp_ns
        stamp = rc.stamp_from_ns(ns)
        n = self.n
        x = self.state
        if self.marker_period_ns and ns >= self.next_marker_ns:
            if self.pub_markers.get_subscription_count() > 0:  # built only for a viewer (RViz, Foxglove, a recorder)
                self.pub_markers.publish(body_markers(x[:n], float(x[2 * n + 1]), self.l_o, stamp))
            self.next_marker_ns = ns + self.marker_period_ns
        if ns >= self.next_clock_ns:
            self.pub_clock.publish(Clock(clock=stamp))
            self.next_clock_ns = ns + self.clock_period_ns
        self.track.append((ns * 1e-9, float(x[2 * n + 1])))
        vel = TwistStamped()
        vel.header.stamp = stamp
        vel.header.frame_id = "world"
        vel.twist.linear.x = float(x[2 * n])
        self.pub_vel.publish(vel)
        js = JointState()
        js.header.stamp = stamp
        js.name = self.names
        js.position = x[:n].tolist()
        js.velocity = x[n : 2 * n].tolist()
        js.effort = self.tau.tolist()
        now = time.monotonic()
        self.sent_wall[ns] = now
        if len(self.sent_wall) > 2000:
            for key in sorted(self.sent_wall)[:1000]:
                del self.sent_wall[key]
        self.pub_state.publish(js)
        self.last_send = now

    def _validate(self, msg: JointState) -> np.ndarray | None:
        n = self.n
        effort = msg.effort
        reason = None
        if len(effort) != n:
            reason = f"effort has {len(effort)} entries, the body has {n} joints"
        elif msg.name and list(msg.name) != self.names:
            reason = f"joint names {list(msg.name)} do not match {self.names}"
        elif not all(map(math.isfinite, effort)):  # on the message's own array: ten times cheaper than numpy here
            reason = "effort contains NaN or infinity"
        if reason is not None:
            self.counts["rejected"] += 1
            self.get_logger().warning(f"rejected torque command (stamp {msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}): "
                                      f"{reason}; it does not reach the plant")
            return None
        return np.asarray(effort, dtype=float)

    def _saturate(self, tau: np.ndarray) -> np.ndarray:
        lim = self.torque_limit
        if lim > 0.0 and max(map(abs, tau)) > lim:
            self.counts["saturated"] += 1
            self.get_logger().warning(f"torque saturated at ±{lim:g} N·m (|τ| max {np.abs(tau).max():.3g})",
                                      throttle_duration_sec=5.0)
            return np.clip(tau, -lim, lim)
        return tau

    def _advance(self, tau: np.ndarray) -> None:
        self.tau = self._saturate(tau)
        self.state = self.plant.advance(self.state, self.tau, self.period, self.plant_step)
        self.k += 1
        self.counts["steps"] += 1
        if self.counts["steps"] == 1:
            self.first_step_wall = time.monotonic()
            self.first_step_cpu = time.process_time()
        self.last_step_wall = time.monotonic()
        if self.duration > 0 and self.k * self.period >= self.duration - 1e-12:
            self._publish_state()
            final = self._publish_status()
            self.get_logger().info(f"reached the duration {self.duration:g} s after {self.counts['steps']} steps "
                                   f"({final['steps_per_second']} steps/s, {final['cpu_per_step_us']} µs of CPU per step)")
            self.done = True
            return
        if self._hold_reached():
            self.held = True  # the state at this time is published when hold_at moves on
            self._publish_status()
            return
        self._publish_state()
        self.wait_start = time.monotonic()

    # ---------------------------------------------------------------- commands
    def _on_command(self, msg: JointState) -> None:
        if self.done:
            return
        ns = rc.ns_from_stamp(msg.header.stamp)
        tau = self._validate(msg)
        if tau is None:
            return
        sent = self.sent_wall.get(ns)
        if sent is not None and ns > self.last_answered_ns:
            self.latency.append(time.monotonic() - sent)  # every first answer, on time or not
            self.last_answered_ns = ns
        if ns != self.stamp_ns:
            # an answer to an earlier state: a repeat (lockstep re-send) or too late (realtime)
            self.counts["late" if self.mode == "realtime" and ns == self.stamp_ns - self.period_ns else "stale"] += 1
            return
        self.counts["commands"] += 1
        self.last_valid_cmd = (ns, tau)
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info("torque commands are back: resuming")
        if self.mode == "lockstep":
            self.fallback = False
            self._advance(tau)
        else:
            self.pending_cmd = tau

    def _lockstep_watchdog(self) -> None:
        if self.done or self.held:
            return
        now = time.monotonic()
        if not self.started:
            matched = min(self.pub_state.get_subscription_count(), self.pub_vel.get_subscription_count())
            if self.sub_cmd.get_publisher_count() > 0 and matched >= self.wait_for_subscribers:
                self.started = True
                self.wait_start = now
                self._publish_state()
            return
        waited = now - self.wait_start
        # Before the first answer the plant has not started: wait (re-sending) without a timeout.
        if self.last_valid_cmd is not None and waited > self.timeout:
            if not self.timed_out:
                self.timed_out = True
                self.counts["timeouts"] += 1
                self.get_logger().warning(f"no torque command for {waited:.2f} s: applying zero torque until commands return")
            # run on with zero torque at real-time pace (one period per period of wall time)
            steps = max(1, int((now - self.last_send) / self.period))
            for _ in range(min(steps, 20)):
                self.counts["missing"] += 1
                self._advance(np.zeros(self.n))
                if self.done:
                    return
            self.wait_start = now - self.timeout - 1e-3  # stay in fall-back until an answer arrives
        elif now - self.last_send > 0.2:
            self._publish_state()  # re-send: a state may precede discovery of its reader

    def _realtime_tick(self) -> None:
        if self.done:
            return
        if not self.started:
            self.started = True
            self._publish_state()
            return
        if self.pending_cmd is not None:
            tau = self.pending_cmd
        else:
            # no answer to the state published one period ago: hold the last command until the timeout
            self.counts["missing"] += 1
            last = self.last_valid_cmd
            if last is not None and (self.stamp_ns - last[0]) * 1e-9 <= self.timeout:
                tau = last[1]
            else:
                if not self.timed_out and last is not None:
                    self.timed_out = True
                    self.counts["timeouts"] += 1
                    self.get_logger().warning(f"no torque command for {self.timeout:g} s: applying zero torque")
                tau = np.zeros(self.n)
        self.pending_cmd = None
        self._advance(tau)

    # ---------------------------------------------------------------- status
    def status_values(self) -> dict[str, str]:
        lat = np.array(self.latency) * 1e3
        vals = {k: str(v) for k, v in self.counts.items()}
        (t0, x0), (t1, x1) = (self.track[0], self.track[-1]) if self.track else ((0.0, 0.0), (0.0, 0.0))
        vals.update(
            average_speed=f"{(x1 - x0) / (t1 - t0):.12g}" if t1 > t0 else "nan",
            average_window=f"{t1 - t0:.6f}",
            mode=self.mode,
            model=self.model_kind,
            steps_per_second=(f"{(self.counts['steps'] - 1) / (self.last_step_wall - self.first_step_wall):.2f}"
                              if self.last_step_wall > self.first_step_wall else "nan"),
            cpu_per_step_us=(f"{1e6 * (time.process_time() - self.first_step_cpu) / (self.counts['steps'] - 1):.1f}"
                             if self.counts["steps"] > 1 else "nan"),
            sim_time=f"{self.k * self.period:.6f}",
            speed=f"{self.state[2 * self.n]:.6f}",
            head_position=f"{self.state[2 * self.n + 1]:.6f}",
            latency_p50_ms=f"{np.percentile(lat, 50):.4f}" if lat.size else "nan",
            latency_p99_ms=f"{np.percentile(lat, 99):.4f}" if lat.size else "nan",
            fallback=str(self.timed_out),
            held=str(self.held),
        )
        return vals

    def _publish_status(self) -> dict[str, str]:
        """Publish ``~/status``; returns the values it carried."""
        st = DiagnosticStatus(name="fliptail/simulator", hardware_id="fliptail_sim")
        st.level = DiagnosticStatus.WARN if self.timed_out else DiagnosticStatus.OK
        st.message = "zero torque: commands timed out" if self.timed_out else "running"
        vals = self.status_values()
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        self.pub_status.publish(st)
        return vals


def _spin(node: SimulatorNode) -> None:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor

    if node.mode == "lockstep":
        # the command stream on the fast lane; services, parameters and timers through the executor
        with rc.FastLane(node, (rc.TORQUE_COMMAND,)) as lane:
            lane.spin_until(lambda: node.done)
    else:
        # realtime is paced by its tick timer, which the ordinary executor serves on time
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        try:
            while rclpy.ok() and not node.done:
                ex.spin_once(timeout_sec=0.05)
        finally:
            ex.shutdown()
    if node.done:
        # deliver the last states and the final status to every reader before the process goes
        for pub in (node.pub_state, node.pub_vel, node.pub_status):
            pub.wait_for_all_acked(Duration(seconds=2.0))


def main(args: list[str] | None = None) -> int:
    return rc.run_node(SimulatorNode, args, _spin)


if __name__ == "__main__":
    raise SystemExit(main())
