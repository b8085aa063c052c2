"""The entry script's view of the running graph: the simulator's status, the design, the final window.

It reads no high-rate topic (a third reader of every state woken at every step slows the lockstep loop and doubles a
realtime run's state-to-command p99 on two cores): speeds and averages come from the simulator's ``~/status``, whose
averaging window :class:`Holds` keeps at 10 periods of the current design, and the final window's joints, speeds and
torques from the simulator's ``~/trail`` (:mod:`fliptail_sim.trail`), one message when the run reaches its duration,
which :class:`Holds` keeps TRAIL_PERIODS periods long.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from rclpy.context import Context
from std_msgs.msg import Float64MultiArray

from fliptail_control.analysis.steady_state import steady_profile, whole_cycle_mean, whole_cycle_span
from fliptail_control.app.config import ScenarioStep
from fliptail_control.app.report import JointErrors
from fliptail_control.app.up_plan import GraphUnreachable
from fliptail_control.ros.graph_client import GraphClient
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros.spinning import QuietWatch
from fliptail_sim.ros.trail_message import TrailRows, trail_rows
from fliptail_sim.validation import FliptailError

#: Gait periods of the design the simulator's trail keeps: all that the whole-cycle mean of the final 10 reads (so that
#: it is the offline loop's to the last digit), and three more (a world's gait may be a little slower than the design's).
TRAIL_PERIODS = math.ceil(whole_cycle_span(10)) + 3
#: The end of a run: the monitor takes what arrived until nothing has for DRAIN_QUIET s, at most DRAIN_LONGEST s (a
#: fixed 0.5 s wait before, 0.4 s of every run's exit).
DRAIN_QUIET, DRAIN_LONGEST = 0.1, 0.5


class Monitor(GraphClient):
    """Follows ``~/status`` and the latched design; takes the simulator's trail (the final window) at the end."""

    def __init__(self, context: Context | None = None, key: bytes | None = None) -> None:
        super().__init__("up_monitor", namespace=wire.NS, context=context)
        self.design = self.latest(wire.DESIGN, key)  # with the run's key: only what its own nodes publish
        self.status = self.latest(wire.SIM_STATUS, key)
        self.trail: TrailRows | None = None
        self.trails_ignored = 0  # trails that were not this run's end (another publisher's, or of another length)
        self.node.create_subscription(Float64MultiArray, wire.SIM_TRAIL, self._on_trail, rc.LATCHED_QOS)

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

    def _on_trail(self, msg: Float64MultiArray) -> None:
        try:
            rows = trail_rows(msg)
        except ValueError:
            self.trails_ignored += 1
            return
        self.trail = rows

    def take_trail(self, duration: float, period: float, timeout: float = 5.0) -> bool:
        """Wait up to ``timeout`` s for the simulator's trail of a run that reached ``duration`` (its last row at that
        sim time, to a control ``period``); whether it came. A trail that ends elsewhere is not this run's: dropped."""
        def ours() -> bool:
            if self.trail is not None and abs(self.trail.t[-1] - duration) > 0.5 * period:
                self.trail, self.trails_ignored = None, self.trails_ignored + 1
            return self.trail is not None
        return self.spin_until(ours, timeout)

    def whole_cycle_average(self, periods: int = 10) -> float:
        """The mean head speed over the last ``periods`` gait periods of whole ripple cycles (NaN if not covered)."""
        p = self.period()
        if self.trail is None or len(self.trail.t) < 10 or math.isnan(p):
            return math.nan
        return whole_cycle_mean(self.trail.t, self.trail.v, p, periods)

    def drain(self, quiet: float = DRAIN_QUIET, longest: float = DRAIN_LONGEST) -> None:
        """Spin until nothing has arrived for ``quiet`` s, or ``longest`` s have passed: at the end of a run, what the
        simulator published before it exited (its reliable writers waited for this reader's acknowledgements) is in
        this reader's queue, and is taken here."""
        watch = QuietWatch(time.monotonic(), quiet, longest)
        while not watch.done((self.status.count, self.design.count), now := time.monotonic()):
            self.spin_once(min(0.02, max(0.0, watch.started + longest - now)))

    def energy(self, body: dict[str, Any] | None) -> dict[str, Any] | None:
        """The energy measures over the last 10 periods (:func:`~fliptail_control.analysis.energy.recorded_energy`)
        of the simulator's trail, for ``body`` (the world's parameters). None when they do not support them (no
        trail, no body, no design)."""
        from fliptail_control.analysis.energy import recorded_energy
        from fliptail_sim.fliptail import FliptailParameters

        p, tr = self.period(), self.trail
        if not body or tr is None or len(tr.t) < 10 or math.isnan(p):
            return None
        try:
            geometry = FliptailParameters.from_mapping(body)
            return recorded_energy(geometry, tr.t, tr.theta, tr.tau, tr.t, tr.v, p).as_dict()
        except (KeyError, TypeError, ValueError, FliptailError):
            return None

    def joint_errors(self) -> JointErrors | None:
        """Amplitude (%) and phase (deg) error of each joint over the last 10 periods against the design.

        None when the trail does not cover the last 10 periods.
        """
        d = self.design_values()
        if self.trail is None or len(self.trail.t) < 10 or "omega" not in d:
            return None
        try:
            prof = steady_profile(self.trail.t, self.trail.theta, float(d["omega"]), 10, np.radians(d["amplitudes_deg"]),
                                  np.radians(d["phases_deg"]))
        except FliptailError:
            return None
        assert prof.amplitude_error_pct is not None and prof.phase_error_deg is not None
        return {"amplitude_error_pct": prof.amplitude_error_pct.tolist(), "phase_error_deg": prof.phase_error_deg.tolist()}


class Holds:
    """Where a lockstep run pauses (the simulator's ``hold_at``): at each scenario step, so that it takes
    effect at exactly its time. Also keeps the simulator's averaging window at 10 periods of the current design and
    its trail at TRAIL_PERIODS."""

    def __init__(self, duration: float, lockstep: bool, pending: list[ScenarioStep]) -> None:
        self.duration = duration
        self.lockstep = lockstep
        self.pending = pending  # the scenario steps still to come (the caller pops them)
        self.period = math.nan
        self.target: object = None
        self.handled = -1.0  # sim time of the last hold dealt with
        self.sent: dict[str, float] | None = None

    def design_changed(self, mon: Monitor) -> bool:
        """Take up a new design; whether the window and the holds moved (the speed loop's redesigns move the
        period by fractions of a percent: those are let be, so that the loop is not held up by parameter calls)."""
        period, target = mon.period(), mon.design_values().get("target_speed")
        if not math.isnan(self.period) and abs(period / self.period - 1) < 0.01 and target == self.target:
            return False
        self.period, self.target = period, target
        return True

    def next_hold(self, mon: Monitor) -> float:
        """The next sim time to hold at: the next scenario step not yet dealt with (0 = none)."""
        if not self.lockstep:
            return 0.0
        times = [t for t in ([self.pending[0].t] if self.pending else []) if t > self.handled + 1e-9]
        return min(times) if times else 0.0

    def sim_parameters(self, mon: Monitor) -> dict[str, float]:
        """The simulator parameters this plan asks for: the averaging window, the trail and the next hold."""
        return {"average_window": 10 * self.period, "trail_seconds": min(TRAIL_PERIODS * self.period, self.duration),
                "hold_at": self.next_hold(mon)}

    def sync(self, mon: Monitor) -> None:
        """Send :meth:`sim_parameters` to the simulator when they changed (this releases a hold that is done)."""
        vals = self.sim_parameters(mon)
        if vals != self.sent:
            ok, why = mon.set_parameters(wire.SIMULATOR_NODE, vals, timeout=30.0)
            if not ok:
                raise GraphUnreachable(f"could not set the simulator's {vals}: {why}")
            self.sent = vals
