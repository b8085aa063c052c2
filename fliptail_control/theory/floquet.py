"""Floquet multipliers of the entrained gait: how fast, and whether, the closed loop of law (12) returns to its
limit cycle (Theorem 4.1 states that it is orbitally attracting; the multipliers measure it).

The head position x_o is cyclic (nothing in (1)-(2) or in the law depends on it), so the cycle lives in the
reduced state y = (θ, θ', v) of dimension 2n + 1. Over one period T of the cycle through y*, the monodromy
matrix M = ∂Φ_T(y*)/∂y has one trivial multiplier 1 (a shift along the orbit returns shifted); the others say
how a perturbation decays per period. Continuous law: Φ_T is the flow of ẏ = f(y, τ(y)). Sampled law (the
graph's zero-order hold at period h): the map of N = round(T/h) control periods, F(y) = Φ_h(y, τ(y)) applied N
times; the sampled cycle's period is not a multiple of h, so its trivial multiplier is 1 only to within the
return error of N periods (reported as ``return_error``).

M is formed by central differences of the flow (2(2n+1) integrations with RK4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fliptail_control.theory.design import Design
from fliptail_control.theory.law import EntrainmentLaw, closed_loop, sampled_step
from fliptail_sim.plant import Plant, make_state, rk4_advance
from fliptail_sim.validation import ConfigError, FloatArray, in_range, positive


@dataclass(frozen=True)
class FloquetResult:
    """The Floquet multipliers of the closed loop's limit cycle, continuous or sampled."""
    multipliers: np.ndarray  # complex, by |μ| descending
    period: float  # s, of the limit cycle found (not the design's)
    point: FloatArray  # y* on the cycle (θ_n crossing zero upwards), reduced state
    monodromy: FloatArray
    control_period: float | None  # None: the continuous law
    return_error: float  # ‖map(y*) − y*‖ / ‖y*‖ over the N periods (sampled) or T (continuous)

    @property
    def trivial(self) -> complex:
        """The multiplier nearest 1 (the shift along the orbit)."""
        return complex(self.multipliers[np.argmin(np.abs(self.multipliers - 1.0))])

    @property
    def nontrivial(self) -> np.ndarray:
        """The multipliers without the trivial one (the phase along the cycle)."""
        k = int(np.argmin(np.abs(self.multipliers - 1.0)))
        return np.delete(self.multipliers, k)

    @property
    def largest(self) -> float:
        """The largest |μ| but the trivial one: below 1, the gait is locally attracting; μ^k per k periods."""
        return float(np.max(np.abs(self.nontrivial)))

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary: the largest non-trivial multiplier and its decay per period."""
        return {"period_s": self.period, "control_period_s": self.control_period,
                "multipliers": [[float(m.real), float(m.imag)] for m in self.multipliers],
                "abs": [float(abs(m)) for m in self.multipliers], "trivial": [self.trivial.real, self.trivial.imag],
                "largest_nontrivial_abs": self.largest, "return_error": self.return_error,
                "periods_to_1_percent": (math.log(0.01) / math.log(self.largest)) if 0 < self.largest < 1 else None}


class _ClosedLoop:
    """Law (12) on a plant, on the reduced state."""

    def __init__(self, plant: Plant, law: EntrainmentLaw, step: float) -> None:
        self.plant, self.law, self.step = plant, law, step
        self.n = plant.n
        self._zero = np.zeros(plant.n)

    def full(self, y: FloatArray) -> FloatArray:
        return np.append(y, 0.0)

    def torque(self, s: FloatArray) -> FloatArray:
        return self.law.torque_at(s)

    def flow(self, y: FloatArray, duration: float) -> FloatArray:
        """The continuous closed loop over ``duration``."""
        return rk4_advance(closed_loop(self.plant, self.law), self.full(y), self._zero, duration, self.step)[:-1]

    def sampled(self, y: FloatArray, h: float, periods: int) -> FloatArray:
        """``periods`` control periods of the sampled law (zero-order hold), as the graph runs it."""
        s = self.full(y)
        for _ in range(periods):
            s = sampled_step(self.plant, self.law, s, h, self.step)[1]
        return s[:-1]


def _upward_crossings(t: FloatArray, q: FloatArray) -> FloatArray:
    k = np.nonzero((q[:-1] < 0) & (q[1:] >= 0))[0]
    return t[k] - q[k] * (t[k + 1] - t[k]) / (q[k + 1] - q[k])


def floquet(design: Design, plant: Plant, control_period: float | None = None, step: float = 1e-3,
            settle_periods: int = 40, delta: float = 1e-6) -> FloquetResult:
    """The Floquet multipliers of ``design``'s law (12) on ``plant`` (its body may differ from the design's).

    The cycle is reached from the designed orbit after ``settle_periods`` design periods; its point y* is where
    θ_n crosses zero upwards, its period the time between two such crossings.
    """
    step = in_range("step", step, 1e-6, 0.05, "s", ConfigError)
    delta = positive("delta", delta)
    if control_period is not None:
        control_period = in_range("control period", control_period, 1e-5, 0.1, "s", ConfigError)
    osc = design.oscillation
    loop = _ClosedLoop(plant, design.law(), min(step, control_period) if control_period else step)
    n = plant.n
    y = make_state(osc.profile(0.0), np.real(1j * osc.omega * osc.z), osc.v_o)[:-1]
    h = control_period if control_period is not None else min(step, osc.period / 200)
    # settle, then sample the last three periods finely
    per_period = max(1, round(osc.period / h))
    y = _run(loop, y, h, control_period, settle_periods * per_period)
    samples = 3 * per_period + 4
    ys = np.empty((samples + 1, y.size))
    ys[0] = y
    for k in range(samples):
        ys[k + 1] = _run(loop, ys[k], h, control_period, 1)
    t = np.arange(samples + 1) * h
    crossings = _upward_crossings(t, ys[:, n - 1])
    if crossings.size < 2:
        raise ConfigError("the closed loop shows no periodic gait (θ_n does not cross zero twice in three periods)")
    period = float(crossings[-1] - crossings[-2])
    if control_period is None:
        # y* exactly on the section: flow from the sample before the last crossing to it
        k = int(np.searchsorted(t, crossings[-2])) - 1
        point = loop.flow(ys[k], float(crossings[-2] - t[k]))
        mapping = lambda z: loop.flow(z, period)
    else:
        k = int(np.searchsorted(t, crossings[-2]))  # a sample of the sampled cycle near the section
        point = ys[k]
        steps = max(1, round(period / control_period))
        mapping = lambda z: loop.sampled(z, control_period, steps)
    image = mapping(point)
    M = np.empty((y.size, y.size))
    for j in range(y.size):
        e = np.zeros(y.size)
        e[j] = delta * max(1.0, abs(point[j]))
        M[:, j] = (mapping(point + e) - mapping(point - e)) / (2 * e[j])
    mu = np.linalg.eigvals(M)
    mu = mu[np.argsort(-np.abs(mu))]
    err = float(np.linalg.norm(image - point) / np.linalg.norm(point))
    return FloquetResult(mu, period, point, M, control_period, err)


def _run(loop: _ClosedLoop, y: FloatArray, h: float, control_period: float | None, count: int) -> FloatArray:
    if control_period is None:
        return loop.flow(y, h * count)
    return loop.sampled(y, control_period, count)
