"""The speed loop's design path: the designs it chooses from, ordered by design speed.

The design path turns v_cmd into a design with the designer's two knobs:
stiffness first (κ_eff = κ + k_c/2.5e-4 in [κ_min, κ_max] at the base amplitude α_0, the design
card's k_c knob), then amplitude once κ saturates (α up to α_max at κ_max; below the κ_min end, α
down to α_min at κ_min), and back in the reverse order when the speed must fall: one monotone
curve through (κ_eff, α) on which the design speed grows. Every point on it is a natural
oscillation consistent with its own v_o (Theorem 3.1); the loop only picks which. Where the body has no
consistent speed at an end of the κ_eff range at α_0 (a low-drag body at κ_eff = 10), the knee is the feasible
κ_eff nearest to that end. A design with per-motor compensation (the efficient strategy) keeps its k_c,i
(``k_c_motor``) all along the path: the knob moves the uniform k_c on top of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
from scipy.optimize import brentq

from fliptail_control.theory.consistency import consistent_speed, fastest_consistent_speed, speed_function
from fliptail_control.theory.design import (
    DEFAULT_ALPHA_MAX,
    Design,
    design_amplitude,
    design_stiffness,
)
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim.fliptail import STIFFNESS_PER_KAPPA, FliptailParameters
from fliptail_sim.validation import ConfigError, FliptailError, increasing_pair, positive

__all__ = ["DEFAULT_ALPHA_MIN", "DesignPath", "PathPoint", "design_path"]

#: The smallest amplitude the path may go down to below the κ_min end (rad).
DEFAULT_ALPHA_MIN = 0.1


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
    k_c_motor: tuple[float, ...] = ()
    low_knee: PathPoint = field(init=False)
    high_knee: PathPoint = field(init=False)

    def __post_init__(self) -> None:
        k_lo, k_hi = increasing_pair("kappa range", self.kappa_range, "", ConfigError)
        a_lo, a_hi = increasing_pair("alpha range", self.alpha_range, "rad", ConfigError)
        a0 = positive("alpha0", self.alpha0, "rad", ConfigError)
        if not a_lo <= a0 <= a_hi:
            raise ConfigError(f"the base amplitude α_0 = {a0:g} rad must lie in the alpha range [{a_lo:g}, {a_hi:g}] rad")
        object.__setattr__(self, "low_knee", self._knee(k_lo, k_hi, a0))
        object.__setattr__(self, "high_knee", self._knee(k_hi, self.low_knee.kappa_eff, a0))

    def _knee(self, end: float, other: float, alpha: float) -> PathPoint:
        """The path's knee at the κ_eff range's ``end``; where the body has no consistent speed there at α_0 (a
        low-drag body is too stiff at κ_max = 10 for any), the feasible κ_eff nearest to it, by bisection towards
        ``other``, the range's other end (which must be feasible)."""
        try:
            return self._point(end, alpha)
        except ConfigError:
            if other == end:
                raise
        good = self._point(other, alpha)  # raises when the whole range is infeasible at α_0
        bad = end
        for _ in range(30):
            if abs(bad - good.kappa_eff) <= 1e-2 * abs(end - other):  # 7 halvings: κ_eff to 0.1 of 10
                break
            mid = 0.5 * (bad + good.kappa_eff)
            try:
                good = self._point(mid, alpha)
            except ConfigError:
                bad = mid
        return good

    # The ends cost a second or more each (a scan of consistent speeds over α): they are found when the loop first
    # goes past a knee, not when a path is made (a loop that designs for the identified world makes a path per world).
    @cached_property
    def high(self) -> PathPoint:
        """The fast end: κ_max and the amplitude of the fastest design there."""
        return self._fastest(self.high_knee.kappa_eff, self.alpha0, self.alpha_range[1])

    @cached_property
    def low(self) -> PathPoint:
        """The slow end: κ_min and the smallest amplitude down to alpha_min that still has a consistent speed (at
        small α on a body with tangential drag the consistent speed falls below the speeds where (5) has an
        oscillation)."""
        for alpha in np.geomspace(self.alpha_range[0], self.alpha0, 9)[:-1]:
            try:
                return self._point(self.low_knee.kappa_eff, float(alpha))
            except ConfigError:
                continue
        return self.low_knee

    def clamp(self, v: float) -> tuple[float, str]:
        """``v`` clamped to :attr:`bounds`, and which end clamped it ("high", "low" or ""); an end is found only when
        ``v`` lies beyond its knee."""
        if v > self.high_knee.speed and v > self.high.speed:
            return self.high.speed, "high"
        if v < self.low_knee.speed and v < self.low.speed:
            return self.low.speed, "low"
        return v, ""

    def k_c(self, kappa_eff: float) -> float:
        """The stiffness compensation k_c = 2.5e-4 (κ_eff − κ) of a closed-loop κ_eff, N·m/rad."""
        return STIFFNESS_PER_KAPPA * (kappa_eff - self.body.kappa)

    def _fastest(self, kappa_eff: float, a_lo: float, a_hi: float) -> PathPoint:
        """The fastest design at κ_eff over α in [a_lo, a_hi]: the amplitude knob stops where a larger amplitude
        no longer swims faster (:func:`~fliptail_control.theory.consistency.fastest_consistent_speed`)."""
        model = self.body.model().with_stiffness_compensation(self.k_c(kappa_eff), self.k_c_motor)
        best = fastest_consistent_speed(model, a_lo, a_hi, self.method)
        if best is None:
            raise ConfigError(f"the speed loop's design path has no consistent speed at κ_eff = {kappa_eff:g} for α in "
                              f"[{a_lo:g}, {a_hi:g}] rad")
        return PathPoint(kappa_eff, best[0], best[1])

    def _point(self, kappa_eff: float, alpha: float, near: float | None = None) -> PathPoint:
        model = self.body.model().with_stiffness_compensation(self.k_c(kappa_eff), self.k_c_motor)
        try:
            v = consistent_speed(model, alpha, self.method, near=near)
        except FliptailError as exc:
            raise ConfigError(f"the speed loop's design path has no consistent speed at κ_eff = {kappa_eff:g}, α = {alpha:g} rad: "
                              f"{exc}") from exc
        return PathPoint(kappa_eff, alpha, v)

    def high_speed_at(self, alpha: float, near: float | None = None) -> float:
        """The design speed of the fast segment's point at amplitude ``alpha`` (κ_eff at the high knee's): its
        consistent speed (``near``: a speed close to it). Raises ConfigError where there is none."""
        return self._point(self.high_knee.kappa_eff, float(alpha), near).speed

    @property
    def bounds(self) -> tuple[float, float]:
        """The slowest and the fastest design speed on the path (m/s)."""
        return self.low.speed, self.high.speed

    def design(self, v_cmd: float, near: Design | None = None) -> Design:
        """The design on the path whose design speed is ``v_cmd`` (clamped to :attr:`bounds`). ``near``: the design in
        force; when it is on this path's stiffness segment, the solve for k_c starts at its k_c (the loop's designs
        follow one another by one update)."""
        v = self.clamp(float(v_cmd))[0]
        if self.low_knee.speed <= v <= self.high_knee.speed:  # the stiffness knob at α_0
            lo, hi = self.low_knee.kappa_eff, self.high_knee.kappa_eff
            pad = 1e-9 * (hi - lo)  # the knees themselves are inside the bracket
            on_segment = (near is not None and near.body == self.body and abs(near.alpha - self.alpha0) <= 1e-9 * self.alpha0
                          and near.k_c_motor == self.k_c_motor)
            return design_stiffness(self.body, v, self.alpha0, self.eta, self.method, (lo - pad, hi + pad), self.k_c_motor,
                                    near_k_c=near.k_c if near is not None and on_segment else None)
        if v > self.high_knee.speed:  # κ at κ_max, α from α_0 up to the fastest design's
            kappa, a_lo, a_hi = self.high_knee.kappa_eff, self.alpha0, self.high.alpha
        else:  # κ at κ_min, α from the slow end's up to α_0
            kappa, a_lo, a_hi = self.low_knee.kappa_eff, self.low.alpha, self.alpha0
        k_c = self.k_c(kappa)
        model = self.body.model().with_stiffness_compensation(k_c, self.k_c_motor)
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
        return design_amplitude(self.body, v, self.eta, self.method, alpha=alpha, k_c=k_c, both_alphas=False,
                                k_c_motor=self.k_c_motor)


@lru_cache(maxsize=64)
def design_path(body: FliptailParameters, alpha0: float, eta: float = 2.0, method: str = "exact",
                kappa_range: tuple[float, float] = (0.5, 10.0),
                alpha_range: tuple[float, float] = (DEFAULT_ALPHA_MIN, DEFAULT_ALPHA_MAX),
                k_c_motor: tuple[float, ...] = ()) -> DesignPath:
    """A :class:`DesignPath`, computed once per set of arguments (its ends take about a second)."""
    return DesignPath(body, alpha0, eta, method, kappa_range, alpha_range, k_c_motor)
