"""The entry script's view of the running graph: the simulator's status, the design, the final joints.

It reads no high-rate topic for most of the run (a third reader of every state would slow the
lockstep loop by about a fifth): speeds and averages come from the simulator's ``~/status``, whose
averaging window :class:`Holds` keeps at 10 periods of the current design. Only for the final
10 periods does it subscribe to the joint states, to compare the joints with the design.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np
from geometry_msgs.msg import TwistStamped
from rclpy.context import Context
from sensor_msgs.msg import JointState

from fliptail_control.analysis.steady_state import steady_profile, whole_cycle_mean
from fliptail_control.app.config import ScenarioStep
from fliptail_control.app.report import JointErrors
from fliptail_control.app.up_plan import GraphUnreachable
from fliptail_control.ros.graph_client import GraphClient
from fliptail_sim import cdr, wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros.spinning import QuietWatch
from fliptail_sim.validation import FliptailError
from fliptail_sim.wire import QosSpec

#: Gait periods before the end from which the monitor reads the joints (the final 10, and a margin).
JOINT_WINDOW_PERIODS = 13
#: The monitor's joint-state reader: reliable, as the recorder's, and deep enough for the final window at any control
#: rate. The energy over the final window needs every state of it: a best-effort reader lost some when two graphs
#: shared the two cores (a CI run's recorded graph test), and the window's energy was then refused. A reliable writer
#: with KEEP_LAST history does not block on a slow reader; it re-sends what the reader reports missing.
JOINT_QOS = QosSpec(depth=2000).profile()
#: The end of a run: the monitor takes what arrived until nothing has for DRAIN_QUIET s, at most DRAIN_LONGEST s (a
#: fixed 0.5 s wait before, 0.4 s of every run's exit).
DRAIN_QUIET, DRAIN_LONGEST = 0.1, 0.5


class Monitor(GraphClient):
    """Follows ``~/status`` and the latched design; collects the joints when asked."""

    def __init__(self, context: Context | None = None, key: bytes | None = None) -> None:
        super().__init__("up_monitor", namespace=wire.NS, context=context)
        self.design = self.latest(wire.DESIGN, key)  # with the run's key: only what its own nodes publish
        self.status = self.latest(wire.SIM_STATUS, key)
        self.joints: deque[tuple[float, list[float], list[float]]] = deque(maxlen=200_000)
        self.speeds: deque[tuple[float, float]] = deque(maxlen=400_000)
        self.joint_sub: Any = None
        self.speed_sub: Any = None
        self.received = 0  # joint states and head speeds taken (the deques are bounded: their length stops growing)

    def values(self) -> dict[str, Any]:
        """The simulator's last status values."""
        return self.status.values()

    def _num(self, key: str) -> float:
        v = self.values().get(key)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan

    @property
    def t(self) -> float:
        """The simulator's sim time, s (0 before its first status)."""
        t = self._num("sim_time")
        return 0.0 if math.isnan(t) else t

    @property
    def v(self) -> float:
        """The head speed v in the last status, m/s."""
        return self._num("speed")

    @property
    def average(self) -> float:
        """The simulator's average speed over its window (x_o difference over the window: exact mean of v)."""
        return self._num("average_speed")

    @property
    def held(self) -> bool:
        """Whether the simulator is at a lockstep hold."""
        return self.values().get("held") is True

    def design_values(self) -> dict[str, Any]:
        """The designer's latched design values (empty before the first)."""
        return self.design.values()

    def period(self) -> float:
        """The gait period of the design in force, s (NaN before the first design)."""
        p = self.design_values().get("period_s")
        return float(p) if isinstance(p, (int, float)) else math.nan

    def watch_joints(self) -> None:
        """Read the joint states and head speeds from now on (reliably: the final window's energy needs every state)."""
        if self.joint_sub is None:
            # raw: read from the CDR (fliptail_sim.cdr), a third of the CPU of rclpy's messages, on cores the loop shares
            self.joint_sub = rc.subscription(self.node, JointState, wire.JOINT_STATES, self._on_joints, JOINT_QOS, raw=True)
            self.speed_sub = rc.subscription(self.node, TwistStamped, wire.HEAD_VELOCITY, self._on_speed, JOINT_QOS,
                                             raw=True)

    def _on_speed(self, raw: bytes) -> None:
        try:
            ns, v = cdr.parse_twist_stamped(raw)
        except cdr.CdrError:
            return  # not the simulator's: the fit uses what it can read
        self.speeds.append((wire.seconds(ns), v))
        self.received += 1

    def whole_cycle_average(self, periods: int = 10) -> float:
        """The mean head speed over the last ``periods`` gait periods of whole ripple cycles (NaN if not covered)."""
        p = self.period()
        if len(self.speeds) < 10 or math.isnan(p):
            return math.nan
        data = np.array(sorted(set(self.speeds)))
        return whole_cycle_mean(data[:, 0], data[:, 1], p, periods)

    def _on_joints(self, raw: bytes) -> None:
        try:
            msg = cdr.parse_joint_state(raw)
        except cdr.CdrError:
            return
        self.joints.append((wire.seconds(msg.stamp_ns), list(msg.position), list(msg.effort)))
        self.received += 1

    def drain(self, quiet: float = DRAIN_QUIET, longest: float = DRAIN_LONGEST) -> None:
        """Spin until nothing has arrived for ``quiet`` s, or ``longest`` s have passed: at the end of a run, what the
        simulator published before it exited (its reliable writers waited for this reader's acknowledgements) is in
        this reader's queue, and is taken here."""
        watch = QuietWatch(time.monotonic(), quiet, longest)
        while not watch.done((self.received, self.status.count, self.design.count), now := time.monotonic()):
            self.spin_once(min(0.02, max(0.0, watch.started + longest - now)))

    def energy(self, body: dict[str, Any] | None) -> dict[str, Any] | None:
        """The energy measures over the last 10 periods (:func:`~fliptail_control.analysis.energy.recorded_energy`)
        of the joint states and head speeds received, for ``body`` (the world's parameters). None when they do not
        support them (a state this reader lost, no body, no design)."""
        from fliptail_control.analysis.energy import recorded_energy
        from fliptail_sim.fliptail import FliptailParameters

        p = self.period()
        if not body or len(self.joints) < 10 or len(self.speeds) < 10 or math.isnan(p):
            return None
        data = {j[0]: j for j in self.joints}  # one per stamp: lockstep re-sends a state until it is answered
        joints = [data[k] for k in sorted(data)]
        speeds = np.array(sorted(set(self.speeds)))
        try:
            geometry = FliptailParameters.from_mapping(body)
            return recorded_energy(geometry, np.array([j[0] for j in joints]), np.array([j[1] for j in joints]),
                                   np.array([j[2] for j in joints]), speeds[:, 0], speeds[:, 1], p).as_dict()
        except (KeyError, TypeError, ValueError, FliptailError):
            return None

    def joint_errors(self) -> JointErrors | None:
        """Amplitude (%) and phase (deg) error of each joint over the last 10 periods against the design.

        None when the received joint states do not cover the last 10 periods.
        """
        d = self.design_values()
        if len(self.joints) < 10 or "omega" not in d:
            return None
        t = np.array([j[0] for j in self.joints])
        th = np.array([j[1] for j in self.joints])
        try:
            prof = steady_profile(t, th, float(d["omega"]), 10, np.radians(d["amplitudes_deg"]), np.radians(d["phases_deg"]))
        except FliptailError:
            return None
        assert prof.amplitude_error_pct is not None and prof.phase_error_deg is not None
        return {"amplitude_error_pct": prof.amplitude_error_pct.tolist(), "phase_error_deg": prof.phase_error_deg.tolist()}


class Holds:
    """Where a lockstep run pauses (the simulator's ``hold_at``): at each scenario step, so that it takes
    effect at exactly its time, and one period before the final 10, where the monitor starts reading
    the joints. Also keeps the simulator's averaging window at 10 periods of the current design."""

    def __init__(self, duration: float, lockstep: bool, pending: list[ScenarioStep]) -> None:
        self.duration = duration
        self.lockstep = lockstep
        self.pending = pending  # the scenario steps still to come (the caller pops them)
        self.period = math.nan
        self.target: object = None
        self.joint_time = 0.0
        self.handled = -1.0  # sim time of the last hold dealt with
        self.joints_ready = False  # the monitor's joint reader is matched: no hold at joint_time needed
        self.sent: dict[str, float] | None = None

    def design_changed(self, mon: Monitor) -> bool:
        """Take up a new design; whether the window and the holds moved (the speed loop's redesigns move the
        period by fractions of a percent: those are let be, so that the loop is not held up by parameter calls)."""
        period, target = mon.period(), mon.design_values().get("target_speed")
        if not math.isnan(self.period) and abs(period / self.period - 1) < 0.01 and target == self.target:
            return False
        self.period, self.target = period, target
        # the final 10 periods, and three before them: the whole-cycle mean needs a crossing before the window, and the
        # simulator's writer may match this reader a little after the reader sees it (the first states
        # after the hold then never reach it)
        self.joint_time = self.duration - JOINT_WINDOW_PERIODS * self.period
        return True

    def next_hold(self, mon: Monitor) -> float:
        """The next sim time to hold at: the next scenario step, or the start of the joint window (0 = none)."""
        if not self.lockstep:
            return 0.0
        times = [self.pending[0].t] if self.pending else []
        if not self.joints_ready and self.joint_time > 0.0:
            times.append(self.joint_time)
        times = [t for t in times if t > self.handled + 1e-9]
        return min(times) if times else 0.0

    def sim_parameters(self, mon: Monitor) -> dict[str, float]:
        """The simulator parameters this plan asks for: the averaging window and the next hold."""
        return {"average_window": 10 * self.period, "hold_at": self.next_hold(mon)}

    def sync(self, mon: Monitor) -> None:
        """Send :meth:`sim_parameters` to the simulator when they changed (this releases a hold that is done)."""
        vals = self.sim_parameters(mon)
        if vals != self.sent:
            ok, why = mon.set_parameters(wire.SIMULATOR_NODE, vals, timeout=30.0)
            if not ok:
                raise GraphUnreachable(f"could not set the simulator's {vals}: {why}")
            self.sent = vals
