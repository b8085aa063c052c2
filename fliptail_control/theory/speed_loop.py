"""The outer speed loop (the paper's future work): hold the measured average speed at the target.

Theorem 4.1 makes the closed loop under (12) swim at f(v_o, α) = v_o, the design speed, but only on
the model the design was made on. On a world that differs (drag, stiffness, mass, the nonlinear
body at large amplitude, the zero-order hold) the loop still entrains, at a speed v̄ ≠ v_o. The
speed loop closes a second loop around that: it measures the average head speed over each
completed period of the gait and moves the design speed v_cmd that the designer designs for,

    v_cmd ← clamp(v_cmd + g (v* − v̄), v_min, v_max)                          (integral action)

every ``update_periods`` periods, v̄ being the mean of v over the last whole period (in steady state
every period has the same mean, and the last carries the least of the previous redesign's
transient). The clamp is the anti-windup: v_cmd never leaves the speeds the design path reaches,
so a target the world cannot reach leaves the loop at the best reachable design, saying so, with
no integrator to unwind when the target comes back within reach.

The design path (:class:`DesignPath`) turns v_cmd into a design with the designer's two knobs:
stiffness first (κ_eff = κ + k_c/2.5e-4 in [κ_min, κ_max] at the base amplitude α_0, the design
card's k_c knob), then amplitude once κ saturates (α up to α_max at κ_max; below the κ_min end, α
down to α_min at κ_min), and back in the reverse order when the speed must fall: one monotone
curve through (κ_eff, α) on which the design speed grows. Every point on it is a natural
oscillation consistent with its own v_o (Theorem 3.1); the loop only picks which.

The same object runs in the designer node and in the offline closed loop
(:func:`fliptail_control.offline.closed_loop.simulate`), fed the same samples, so a lockstep run
with the loop on still matches the offline loop.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TypedDict

import numpy as np
from scipy.optimize import brentq

from fliptail_control.analysis.steady_state import period_mean, ripple_crossings
from fliptail_control.theory.consistency import consistent_speed, fastest_consistent_speed, speed_function
from fliptail_control.theory.design import (
    DEFAULT_ALPHA_MAX,
    DEFAULT_KAPPA_RANGE,
    Design,
    design_amplitude,
    design_stiffness,
)
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim.fliptail import STIFFNESS_PER_KAPPA, FliptailParameters
from fliptail_sim.validation import ConfigError, FliptailError, in_range, increasing_pair, integer, positive

#: Defaults of the loop (README, "The speed loop", says how they were chosen).
DEFAULT_GAIN = 0.7
DEFAULT_UPDATE_PERIODS = 2
#: Periods after a redesign that are not measured (the gait re-entrains).
SETTLE_PERIODS = 1
#: An update waits (at most MAX_POSTPONE periods) while the last two one-period means differ by more than this.
STEADY_TOLERANCE = 0.02
MAX_POSTPONE = 3
#: The largest move of v_cmd in one update, relative to v_cmd (a rate limit against a transient misread).
MAX_STEP = 0.1
#: Gain adaptation: after an overshoot (the error changed sign) the gain in effect halves, down to gain/16;
#: while the error keeps its sign it grows back by a quarter per update, up to the gain set.
GAIN_DOWN, GAIN_UP, GAIN_FLOOR = 0.5, 1.25, 1.0 / 16.0
#: The smallest amplitude the path may go down to below the κ_min end (rad).
DEFAULT_ALPHA_MIN = 0.1
#: Relative error under which the loop reports itself on target.
ON_TARGET = 0.01


@dataclass(frozen=True)
class PathPoint:
    """A point of the design path: closed-loop stiffness κ_eff and amplitude α, and its design speed."""

    kappa_eff: float
    alpha: float
    speed: float


@dataclass(frozen=True)
class DesignPath:
    """The designs the speed loop chooses from, ordered by design speed (see the module docstring)."""

    body: FliptailParameters
    alpha0: float
    eta: float = 2.0
    method: str = "exact"
    kappa_range: tuple[float, float] = (0.5, 10.0)
    alpha_range: tuple[float, float] = (DEFAULT_ALPHA_MIN, DEFAULT_ALPHA_MAX)
    low: PathPoint = field(init=False)  # the slow end (κ_min and the smallest amplitude with a consistent speed)
    low_knee: PathPoint = field(init=False)
    high_knee: PathPoint = field(init=False)
    high: PathPoint = field(init=False)  # the fast end: κ_max and the amplitude of the fastest design there

    def __post_init__(self) -> None:
        k_lo, k_hi = increasing_pair("kappa range", self.kappa_range, "", ConfigError)
        a_lo, a_hi = increasing_pair("alpha range", self.alpha_range, "rad", ConfigError)
        a0 = positive("alpha0", self.alpha0, "rad", ConfigError)
        if not a_lo <= a0 <= a_hi:
            raise ConfigError(f"the base amplitude α_0 = {a0:g} rad must lie in the alpha range [{a_lo:g}, {a_hi:g}] rad")
        s = object.__setattr__
        s(self, "low_knee", self._point(k_lo, a0))
        s(self, "high_knee", self._point(k_hi, a0))
        s(self, "high", self._fastest(k_hi, a0, a_hi))
        # the slow end: the smallest amplitude down to alpha_min at κ_min that still has a consistent speed (at small
        # α on a body with tangential drag the consistent speed falls below the speeds where (5) has an oscillation)
        low = self.low_knee
        for alpha in np.geomspace(a_lo, a0, 9)[:-1]:
            try:
                low = self._point(k_lo, float(alpha))
                break
            except ConfigError:
                continue
        s(self, "low", low)

    def k_c(self, kappa_eff: float) -> float:
        """The stiffness compensation k_c = 2.5e-4 (κ_eff − κ) of a closed-loop κ_eff, N·m/rad."""
        return STIFFNESS_PER_KAPPA * (kappa_eff - self.body.kappa)

    def _fastest(self, kappa_eff: float, a_lo: float, a_hi: float) -> PathPoint:
        """The fastest design at κ_eff over α in [a_lo, a_hi]: the amplitude knob stops where a larger amplitude
        no longer swims faster (:func:`~fliptail_control.theory.consistency.fastest_consistent_speed`)."""
        model = self.body.model().with_stiffness_compensation(self.k_c(kappa_eff))
        best = fastest_consistent_speed(model, a_lo, a_hi, self.method)
        if best is None:
            raise ConfigError(f"the speed loop's design path has no consistent speed at κ_eff = {kappa_eff:g} for α in "
                              f"[{a_lo:g}, {a_hi:g}] rad")
        return PathPoint(kappa_eff, best[0], best[1])

    def _point(self, kappa_eff: float, alpha: float) -> PathPoint:
        model = self.body.model().with_stiffness_compensation(self.k_c(kappa_eff))
        try:
            v = consistent_speed(model, alpha, self.method)
        except FliptailError as exc:
            raise ConfigError(f"the speed loop's design path has no consistent speed at κ_eff = {kappa_eff:g}, α = {alpha:g} rad: "
                              f"{exc}") from exc
        return PathPoint(kappa_eff, alpha, v)

    @property
    def bounds(self) -> tuple[float, float]:
        """The slowest and the fastest design speed on the path (m/s)."""
        return self.low.speed, self.high.speed

    def design(self, v_cmd: float) -> Design:
        """The design on the path whose design speed is ``v_cmd`` (clamped to :attr:`bounds`)."""
        v = min(max(float(v_cmd), self.low.speed), self.high.speed)
        if self.low_knee.speed <= v <= self.high_knee.speed:  # the stiffness knob at α_0
            lo, hi = self.kappa_range
            pad = 1e-9 * (hi - lo)  # the knees themselves are inside the bracket
            return design_stiffness(self.body, v, self.alpha0, self.eta, self.method, (lo - pad, hi + pad))
        if v > self.high_knee.speed:  # κ at κ_max, α from α_0 up to the fastest design's
            kappa, a_lo, a_hi = self.high_knee.kappa_eff, self.alpha0, self.high.alpha
        else:  # κ at κ_min, α from the slow end's up to α_0
            kappa, a_lo, a_hi = self.low_knee.kappa_eff, self.low.alpha, self.alpha0
        k_c = self.k_c(kappa)
        model = self.body.model().with_stiffness_compensation(k_c)
        f = speed_function(self.method)
        osc = natural_oscillation(model, v, 1.0)
        # v = f(v, α) on the segment: f(v, ·) − v changes sign between its ends (the design speed grows along it);
        # at an end (a knee, the fastest design) it is zero to rounding
        def g(a: float) -> float:
            return f(model, v, a, osc) - v

        g_lo, g_hi = g(a_lo), g(a_hi)
        tol = 1e-9 * v
        if abs(g_hi) <= tol or abs(g_lo) <= tol:
            alpha = a_hi if abs(g_hi) <= abs(g_lo) else a_lo
        else:
            alpha = brentq(g, a_lo, a_hi, xtol=1e-13, rtol=1e-12)
        return design_amplitude(self.body, v, self.eta, self.method, alpha=alpha, k_c=k_c, both_alphas=False)


@lru_cache(maxsize=64)
def design_path(body: FliptailParameters, alpha0: float, eta: float = 2.0, method: str = "exact",
                kappa_range: tuple[float, float] = (0.5, 10.0),
                alpha_range: tuple[float, float] = (DEFAULT_ALPHA_MIN, DEFAULT_ALPHA_MAX)) -> DesignPath:
    """A :class:`DesignPath`, computed once per set of arguments (its ends take about a second)."""
    return DesignPath(body, alpha0, eta, method, kappa_range, alpha_range)


class SpeedLoopState(TypedDict):
    """What the loop says of itself (the designer's latched message carries it)."""

    enabled: bool
    target_speed: float
    v_cmd: float
    measured_speed: float  # mean of v over the last period measured, m/s (NaN before the first)
    error_pct: float
    updates: int
    on_target: bool
    saturated: str  # "", "high" (the fastest design is not fast enough), "low"
    reachable_speed: float | None  # when saturated: what the best reachable design measures
    message: str
    next_update: float  # sim s
    gain: float  # the gain in effect (halved after each overshoot, recovering while the error keeps its sign)
    knob: str  # "stiffness" or "amplitude": which knob moves at the current v_cmd
    kappa_eff: float
    alpha: float


class SpeedLoop:
    """The regulator: head-speed samples in, a new design out when an update is due.

    Parameters
    ----------
    path : the designs it may choose (:class:`DesignPath`).
    design : the design in force when the loop starts (its v_o is the first v_cmd).
    target : the user's target speed v* (m/s).
    gain : g of the integral action, in (0, 2]: the fraction of the speed error added to v_cmd per update.
    update_periods : periods of the gait between updates (the last of them is measured).
    """

    def __init__(self, path: DesignPath, design: Design, target: float, gain: float = DEFAULT_GAIN,
                 update_periods: int = DEFAULT_UPDATE_PERIODS) -> None:
        self.path = path
        self.design = design
        self.target = positive("target speed", target, "m/s", ConfigError)
        self.gain = in_range("speed loop gain", gain, 0.0, 2.0, "", ConfigError, lo_open=True)
        self.update_periods = integer("speed loop update interval (periods)", update_periods, 1, 100, ConfigError)
        self.v_cmd = float(design.oscillation.v_o)
        self.measured = math.nan
        self.updates = 0
        self.saturated = ""
        self.last_t = math.nan
        self.next_update = math.nan
        self.measure_from = math.nan  # the measured window starts here (a period after the last redesign)
        self.postponed = 0
        self.gain_now = self.gain  # the gain in effect (see GAIN_DOWN)
        self.last_error = math.nan
        self._t: deque[float] = deque()
        self._v: deque[float] = deque()

    @classmethod
    def from_design(cls, design: Design, target: float, kappa_range: tuple[float, float] = DEFAULT_KAPPA_RANGE,
                    alpha_max: float = DEFAULT_ALPHA_MAX, gain: float = DEFAULT_GAIN,
                    update_periods: int = DEFAULT_UPDATE_PERIODS) -> SpeedLoop:
        """The loop from the design in force, on the design path through it: κ_eff in ``kappa_range`` at the design's
        α, then α from DEFAULT_ALPHA_MIN up to ``alpha_max`` (widened to hold the design's own α). The one way every
        caller (designer node, offline runs, studies, benchmarks) builds it."""
        d = design
        path = design_path(d.body, d.alpha, d.eta, d.method, (float(kappa_range[0]), float(kappa_range[1])),
                           (min(DEFAULT_ALPHA_MIN, d.alpha), max(float(alpha_max), d.alpha)))
        return cls(path, d, target, gain, update_periods)

    @property
    def period(self) -> float:
        """The gait period of the design in force, s."""
        return self.design.oscillation.period

    def _schedule(self, t: float, redesigned: bool) -> None:
        self.next_update = t + self.update_periods * self.period
        if redesigned or math.isnan(self.measure_from):
            self.measure_from = t + min(SETTLE_PERIODS, self.update_periods - 1) * self.period
        else:
            self.measure_from = t

    def observe(self, t: float, v: float) -> Design | None:
        """One head-speed sample (sim time t, v in m/s), in time order. Returns the new design when the loop moved."""
        if self._t and t <= self._t[-1]:
            return None  # a repeat (a re-sent state): the sample is already in
        self._t.append(t)
        self._v.append(v)
        self.last_t = t
        horizon = min(t - 3.0 * self.period, self.measure_from if not math.isnan(self.measure_from) else t)
        while len(self._t) > 2 and self._t[1] < horizon:
            self._t.popleft()
            self._v.popleft()
        if math.isnan(self.next_update):
            self._schedule(t, False)
            return None
        if t < self.next_update - 1e-12:
            return None
        return self._update(t)

    def _update(self, t: float) -> Design | None:
        tt = np.fromiter(self._t, float)
        vv = np.fromiter(self._v, float)
        T = self.period
        tc = ripple_crossings(tt, vv, T)
        if tc.size >= 5:  # two gait periods (four ripple cycles) against each other: is the gait periodic yet?
            last, before = period_mean(tt, vv, tc[-3], tc[-1]), period_mean(tt, vv, tc[-5], tc[-3])
            if abs(last - before) > STEADY_TOLERANCE * abs(last) and self.postponed < MAX_POSTPONE:
                self.postponed += 1  # not yet: measure one more period
                self.next_update = t + T
                return None
        self.postponed = 0
        since = tc[tc >= min(self.measure_from, t - T) - 1e-12]
        if since.size < 2:
            since = tc[-2:]  # the window holds less than a whole cycle: the last whole one
        self.measured = (period_mean(tt, vv, float(since[0]), float(since[-1])) if since.size >= 2
                         else period_mean(tt, vv, t - T, t))
        self.updates += 1
        error = self.target - self.measured
        if not math.isnan(self.last_error) and error * self.last_error < 0.0:
            self.gain_now = max(self.gain_now * GAIN_DOWN, self.gain * GAIN_FLOOR)
        elif not math.isnan(self.last_error):
            self.gain_now = min(self.gain_now * GAIN_UP, self.gain)
        self.last_error = error
        step = self.gain_now * error
        limit = MAX_STEP * self.v_cmd
        return self._move(self.v_cmd + min(max(step, -limit), limit), t)

    def _move(self, v_new: float, t: float) -> Design | None:
        lo, hi = self.path.bounds
        self.saturated = "high" if v_new > hi else ("low" if v_new < lo else "")
        v_new = min(max(v_new, lo), hi)
        moved = None
        if v_new != self.v_cmd:
            self.design = self.path.design(v_new)
            self.v_cmd = v_new
            moved = self.design
        self._schedule(t, moved is not None)
        return moved

    def set_target(self, target: float) -> Design | None:
        """A new target: v_cmd moves by the same amount at once (the integral's correction is kept)."""
        target = positive("target speed", target, "m/s", ConfigError)
        shift = target - self.target
        self.target = target
        self.last_error = math.nan  # a new set point: a sign change of the error is no overshoot
        self.gain_now = self.gain
        t = self.last_t if not math.isnan(self.last_t) else 0.0
        return self._move(self.v_cmd + shift, t)

    def state(self, enabled: bool = True) -> SpeedLoopState:
        """What the loop says of itself (the designer's latched message carries it)."""
        err = 100 * (self.measured / self.target - 1) if not math.isnan(self.measured) else math.nan
        on = (not math.isnan(err)) and abs(err) < 100 * ON_TARGET
        if self.saturated == "high" and not on:
            msg = (f"the target {self.target:.4g} m/s is out of reach: the fastest design (κ_eff {self.path.high.kappa_eff:g}, "
                   f"α {self.path.high.alpha:g} rad) swims at {self.measured:.4g} m/s")
        elif self.saturated == "low" and not on:
            msg = (f"the target {self.target:.4g} m/s is out of reach: the slowest design (κ_eff {self.path.low.kappa_eff:g}, "
                   f"α {self.path.low.alpha:g} rad) swims at {self.measured:.4g} m/s")
        elif math.isnan(err):
            msg = "measuring the first period"
        else:
            msg = f"{'on target' if on else 'converging'}: measured {self.measured:.4g} m/s ({err:+.2f} %)"
        d = self.design
        knob = "stiffness" if self.path.low_knee.speed <= self.v_cmd <= self.path.high_knee.speed else "amplitude"
        return {
            "enabled": enabled, "target_speed": self.target, "v_cmd": self.v_cmd, "measured_speed": self.measured,
            "error_pct": err, "updates": self.updates, "on_target": on, "saturated": self.saturated,
            "reachable_speed": self.measured if self.saturated and not on else None, "message": msg,
            "next_update": self.next_update, "gain": self.gain_now, "knob": knob, "kappa_eff": d.kappa_eff, "alpha": d.alpha,
        }
