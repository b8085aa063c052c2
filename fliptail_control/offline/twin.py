"""The world's twin: the exact body identified online, simulated, says where the world's fastest gait is.

The speed loop's search for the world's fastest gait (:mod:`~fliptail_control.theory.best_search`) measures probes
in the world, a few periods each: a median of 9 probes and 56 s on the default exact map, so at 60 s most runs whose
target is out of reach are still searching. The exact body's equations are linear in the world's parameters, and
:class:`~fliptail_control.theory.exact_identification.ExactWorldEstimator` identifies them from the streams the loop
already samples; when the estimate fits (residual under TWIN_RESIDUAL, every parameter known to TWIN_STD), the
twin simulates that world under the fixed designs of a grid over the search's two knobs, from the world's state now,
as ``fliptail reach`` does (:func:`~fliptail_control.offline.reach.reach_map`), and the search swims the fastest of
them first (:class:`~fliptail_control.theory.best_search.CompassSearch`'s ``guess``). The fastest of them are swum
again from a little later (TWIN_VERIFY, TWIN_LATER): a chaotic gait can swim periodically from one start, and the world
does not start where the twin did to the last digit. The world has the last word: the guess is held only when it swims
as the twin said.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from fliptail_control.analysis.steady_state import whole_cycle_mean, window_means
from fliptail_control.offline.batch import simulate_batch
from fliptail_control.theory.best_search import GUESS_TRUST, Allowed
from fliptail_control.theory.design import Design, design_at_stiffness
from fliptail_control.theory.exact_identification import ExactWorldEstimator
from fliptail_control.theory.identification import WorldEstimate
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.validation import ConfigError, FliptailError, FloatArray, in_range

__all__ = ["TWIN_GRID", "Twin", "TwinGuess"]

#: Seconds of samples the twin identifies from (the estimator's sliding window).
TWIN_HORIZON = 10.0
#: The exact body must fit the world to this (relative residual) and every parameter be known to TWIN_STD of its value
#: (μ_t's of μ_n) for the twin to be simulated; on exact worlds the residual is ~1e-4, on MuJoCo's percent.
TWIN_RESIDUAL, TWIN_STD = 0.01, 0.01
#: The grid of fixed designs (κ_eff points over the loop's range, α points from TWIN_ALPHA_MIN to the model path's
#: fastest amplitude; those under a bound of the search left out), each swum TWIN_DURATION s from the world's state and
#: measured over its last TWIN_PERIODS periods.
TWIN_GRID = (10, 10)
TWIN_ALPHA_MIN = 0.6
#: Then the eight designs half a grid step around the grid's answer are swum too, and the answer is the best of all.
TWIN_REFINE = True
#: A guess is confirmed when the world swims it within its own spread under the twin's speed (at least GUESS_TRUST,
#: at most this).
TWIN_TOLERANCE_MAX = 0.1
TWIN_DURATION, TWIN_PERIODS = 20.0, 8.0
#: A gait is periodic in the twin when its last TWIN_PERIODS one-period means stay within TWIN_WANDER (relative) of
#: their mean; the twin answers the fastest periodic gait when it swims within TWIN_PERIODIC_PRICE of the fastest of
#: all (a wandering gait's speed depends on the state it starts from: the world need not swim it as the twin did).
TWIN_WANDER, TWIN_PERIODIC_PRICE = 0.02, 0.03
#: ... and when it settles within TWIN_SETTLE s of the switch (its measurement in the world waits that long).
TWIN_SETTLE = 8.0
#: The TWIN_VERIFY fastest designs are swum again from the states TWIN_LATER control periods later (the torque held
#: meanwhile: the guess put in force a little later); a design is periodic only when every start is, and the starts'
#: speeds agree to TWIN_WANDER. On the exact body in slow water some gaits are chaotic: one start of the twin swims
#: periodically at 0.247 m/s where the world, started the same way to 1e-4 in κ, wanders from 0.02 to 0.24 m/s
#: (default exact map, grid cell 0: the starts one and two periods later swim 0.18 and 0.21 m/s, spread 30-115 %).
TWIN_VERIFY = 6
TWIN_LATER = (1, 2)


class Steady(NamedTuple):
    """What a twin's run swims: its speed, when it settles, whether it is periodic, how far its periods spread."""

    speed: float  # m/s: the mean over whole ripple cycles of the last TWIN_PERIODS periods
    settle: float  # s from which every one-period mean stays within TWIN_WANDER of the speed
    periodic: bool  # the last TWIN_PERIODS one-period means all within TWIN_WANDER of it
    spread: float  # (max − min) / speed of those one-period means


def _steady(t: FloatArray, v: FloatArray, period: float) -> Steady | None:
    """The :class:`Steady` of a twin's run (None: too short for whole cycles)."""
    speed = whole_cycle_mean(t, v, period, TWIN_PERIODS)
    if not math.isfinite(speed):
        return None
    count = int((t[-1] - t[0]) / period)
    means = window_means(t, v, period, count, from_end=False)
    off = np.abs(means - speed) > TWIN_WANDER * abs(speed)
    late = np.nonzero(off)[0]
    tail = means[-int(TWIN_PERIODS):]
    return Steady(speed, float((late[-1] + 1) * period) if late.size else 0.0, not bool(off[-int(TWIN_PERIODS):].any()),
                  float((tail.max() - tail.min()) / abs(speed)))


@dataclass(frozen=True)
class TwinGuess:
    """The twin's answer: the fastest fixed design it simulated, its speed there, and the world it identified."""

    design: Design
    speed: float
    world: WorldEstimate
    simulated: int  # designs simulated
    settle: float  # s after the switch until the twin's one-period means stay within TWIN_WANDER of its speed
    tolerance: float  # the shortfall under its speed a measurement in the world still confirms it (relative)
    steady: bool  # periodic from every start, settled within TWIN_SETTLE


@lru_cache(maxsize=4096)
def _design(body: FliptailParameters, kappa: float, alpha: float, eta: float, method: str,
            k_c_motor: tuple[float, ...]) -> Design | None:
    """The natural oscillation at (κ_eff, α) (:func:`design_at_stiffness`), kept: every loop of a map on the same
    model asks for the same grid."""
    try:
        return design_at_stiffness(body, kappa, alpha, eta, method, k_c_motor)
    except FliptailError:
        return None


def _designs(body: FliptailParameters, start: Design, knobs: list[tuple[float, float]]) -> list[Design]:
    """The designs of ``body`` at the (κ_eff, α) ``knobs`` with ``start``'s η, method and k_c,i (none where there is no
    consistent design)."""
    made = (_design(body, k, a, start.eta, start.method, tuple(start.k_c_motor)) for k, a in knobs)
    return [d for d in made if d is not None]


class Twin:
    """Samples in (as the speed loop's estimator takes them), a :class:`TwinGuess` out when asked (module docstring).

    ``control_period``: the loop's, at which the twin samples and holds law (12) as the world does."""

    def __init__(self, model: FliptailParameters, control_period: float) -> None:
        self.model = model
        self.control_period = in_range("twin control period", control_period, 1e-4, 0.1, "s", ConfigError)
        self._blocks: deque[tuple[FloatArray, FloatArray, FloatArray]] = deque()
        self.last: TwinGuess | None = None
        self.why = "no guess asked for yet"
        self.seconds = math.nan  # wall time the last guess took

    def sample_block(self, t: FloatArray, x: FloatArray, tau: FloatArray) -> None:
        """K samples at once (t (K,), x (K, 2n + 1) or (K, 2n + 2): θ, θ', v and perhaps x_o; tau (K, n)); older than
        TWIN_HORIZON s are forgotten."""
        if not len(t):
            return
        self._blocks.append((np.array(t, dtype=float), np.array(x, dtype=float), np.array(tau, dtype=float)))
        end = float(t[-1])
        while len(self._blocks) > 1 and self._blocks[1][0][0] <= end - TWIN_HORIZON:
            self._blocks.popleft()

    def break_window(self) -> None:
        """The samples stop being consecutive: those before are forgotten."""
        self._blocks.clear()

    def said(self) -> str:
        """The last guess (the design, its speed in the twin, the world identified) or why there was none."""
        g = self.last
        if g is None or self.why:
            return f"no guess: {self.why}"
        v = g.world.values
        return (f"the twin's fastest design: κ_eff {g.design.kappa_eff:.3g}, α {g.design.alpha:.3g} rad, "
                f"{g.speed:.4g} m/s of {g.simulated} simulated, in the world identified as m_o {v['m_o']:.4g} kg, "
                f"μ_n {v['mu_n']:.4g}, μ_t {v['mu_t']:.3g}, κ {v['kappa']:.4g} (fit {100 * g.world.residual:.2g} %; {self.seconds:.2g} s)")

    def world(self) -> WorldEstimate | None:
        """The exact body identified from the samples kept, when it fits and is known well enough (else None, and
        :attr:`why` says why)."""
        if not self._blocks:
            self.why = "no samples"
            return None
        n = self.model.n
        t, x, tau = (np.concatenate([b[i] for b in self._blocks]) for i in range(3))
        est = ExactWorldEstimator(self.model, horizon=TWIN_HORIZON)
        est.observe_block(t, x[:, :n], x[:, n:2 * n], x[:, 2 * n], tau)
        e = est.estimate()
        if e is None:
            self.why = "the samples do not support an estimate yet"
            return None
        if e.residual > TWIN_RESIDUAL:
            self.why = f"the exact body fits this world to {100 * e.residual:.3g} %, more than {100 * TWIN_RESIDUAL:g} %"
            return None
        if (why := e.uncertain(TWIN_STD)) is not None:
            self.why = why
            return None
        return e

    def prepare(self, body: FliptailParameters, start: Design, kappa_range: tuple[float, float],
                alpha_range: tuple[float, float]) -> list[Design]:
        """The grid's designs of ``body`` (with ``start``'s η, method and k_c,i; those with no consistent design left
        out), made once: the speed loop asks for them when it starts, so a guess during a run only simulates (a
        lockstep redesign waits at the controller's barrier for it)."""
        grid = [(float(k), float(a)) for k in np.linspace(*kappa_range, TWIN_GRID[0])
                for a in np.linspace(*_alpha_grid(alpha_range), TWIN_GRID[1])]
        return _designs(body, start, grid)

    def guess(self, body: FliptailParameters, start: Design, kappa_range: tuple[float, float],
              alpha_range: tuple[float, float], allowed: Allowed, near: bool = False,
              beyond: Allowed | None = None) -> TwinGuess | None:
        """The fastest of the grid's designs of ``body`` (the loop's, with ``start``'s η, method and k_c,i) that
        ``allowed`` lets the search swim, in the world as identified, from its state now, then of the eight half a
        grid step around it (TWIN_REFINE); None when the world is not identified well enough or no design swims
        (:attr:`why`). ``near``: only the eight half a grid step around ``start`` (a later look from the gait held,
        ``start``: the grid's fastest was swum when the search began; default exact map, Monte Carlo 417: held κ_eff
        9.47, α 1.25 rad at 0.259 m/s, its neighbour κ_eff 9.97, α 1.36 swims 0.274 in the world), 20 simulations
        with the later starts instead of the grid's 120 to 140. ``beyond`` (with ``near``): the grid's designs it lets
        through that ``allowed`` does not are swum too, the designs the search's amplitude bounds left out (default
        exact map, Monte Carlo 37: at κ_eff 10 the world wanders from α 1.6 to 2.4 rad and swims periodically again
        above, 0.287 m/s at 2.5; the bound set where the path fell into the band left all of it out, and the loop held
        α 1.36 at 0.273; from that gait the twin swims κ_eff 10, α 2.55 steadily at 0.295, and so does the world)."""
        started = time.perf_counter()
        estimate = self.world()
        if estimate is None:
            return None
        try:
            world = estimate.body(self.model)
        except FliptailError as exc:
            self.why = f"the estimate is not a body: {exc}"
            return None
        if near:
            designs = _designs(body, start, _around(start, kappa_range, alpha_range, allowed))
            if beyond is not None:
                designs += [d for d in self.prepare(body, start, kappa_range, alpha_range)
                            if beyond(d.kappa_eff, d.alpha) and not allowed(d.kappa_eff, d.alpha)]
        else:
            designs = [d for d in self.prepare(body, start, kappa_range, alpha_range) if allowed(d.kappa_eff, d.alpha)]
        if not designs:
            self.why = "no design of the grid is allowed"
            return None
        plant = NonlinearFliptail(world)
        # the loop puts the guess in force one control period after its last sample: the state there, in the twin (x_o,
        # which the designer's samples leave out and nothing depends on, at 0)
        n = self.model.n
        last = np.concatenate((self._blocks[-1][1][-1][:2 * n + 1], [0.0]))
        x0 = plant.advance(last, self._blocks[-1][2][-1], self.control_period, self.control_period)
        runs = self._swim(plant, x0, designs)
        if (best := _pick(runs)) is not None and TWIN_REFINE and not near:
            runs += self._swim(plant, x0, _designs(body, start, _around(best[0], kappa_range, alpha_range, allowed)))
        simulated = len(runs)
        if best is not None:
            runs = self._verified(plant, x0, self._blocks[-1][2][-1], runs)
            simulated += len(runs) * len(TWIN_LATER)
            best = _pick(runs)
        if best is None:
            self.why = "no design of the grid swims in the identified world"
            return None
        design, st = best
        # a gait whose periods spread (not periodic: the exact body in slow water) is confirmed within its own spread
        tolerance = min(max(GUESS_TRUST, st.spread), TWIN_TOLERANCE_MAX)
        self.last = TwinGuess(design, st.speed, estimate, simulated, st.settle, tolerance,
                              st.periodic and st.settle <= TWIN_SETTLE)
        self.seconds = time.perf_counter() - started
        self.why = ""
        return self.last

    def _verified(self, plant: NonlinearFliptail, x0: FloatArray, tau: FloatArray,
                  runs: list[tuple[Design, Steady | None]]) -> list[tuple[Design, Steady | None]]:
        """The TWIN_VERIFY fastest of ``runs``, each swum again from the states TWIN_LATER control periods after ``x0``
        (``tau`` held) and judged over every start (:func:`_together`); the others are left out."""
        swum = sorted(((d, r) for d, r in runs if r is not None), key=lambda dr: -dr[1].speed)[:TWIN_VERIFY]
        designs = [d for d, _ in swum]
        starts: list[list[Steady | None]] = [[r] for _, r in swum]
        x, dt, at = x0, self.control_period, 0
        for later in TWIN_LATER:
            while at < later:
                x, at = plant.advance(x, tau, dt, dt), at + 1
            for member, (_, again) in zip(starts, self._swim(plant, x, designs), strict=True):
                member.append(again)
        return [(d, _together(member)) for d, member in zip(designs, starts, strict=True)]

    def _swim(self, plant: NonlinearFliptail, x0: FloatArray,
              designs: list[Design]) -> list[tuple[Design, Steady | None]]:
        """Each design's law (12) in the twin from ``x0`` for TWIN_DURATION s: (design, :func:`_steady` or None)."""
        if not designs:
            return []
        res = simulate_batch([plant] * len(designs), [d.law() for d in designs], [x0] * len(designs), TWIN_DURATION,
                             self.control_period, self.control_period)
        return [(d, _steady(tr.t, tr.v, d.oscillation.period) if left is None else None)
                for d, tr, left in zip(designs, res.trajectories, res.diverged_at, strict=True)]


def _together(starts: Sequence[Steady | None]) -> Steady | None:
    """One design's :class:`Steady` from several starts: the mean speed, periodic when every start is and their speeds
    agree to TWIN_WANDER, the latest settling, the largest spread (of a start's periods, or between the starts); None
    when a start does not swim."""
    if any(s is None for s in starts):
        return None
    swum = [s for s in starts if s is not None]
    speeds = [s.speed for s in swum]
    speed = float(np.mean(speeds))
    apart = (max(speeds) - min(speeds)) / abs(speed)
    return Steady(speed, max(s.settle for s in swum), all(s.periodic for s in swum) and apart <= TWIN_WANDER,
                  max(apart, *(s.spread for s in swum)))


def _pick(runs: list[tuple[Design, Steady | None]]) -> tuple[Design, Steady] | None:
    """The twin's answer among its runs: the fastest periodic gait that settles within TWIN_SETTLE, when it swims
    within TWIN_PERIODIC_PRICE of the fastest of all; else the fastest (None: none swims)."""
    swim = [(d, r) for d, r in runs if r is not None]
    if not swim:
        return None
    fastest = max(r.speed for _, r in swim)
    reliable = [(d, r) for d, r in swim
                if r.periodic and r.settle <= TWIN_SETTLE and r.speed >= (1.0 - TWIN_PERIODIC_PRICE) * fastest]
    return max(reliable or swim, key=lambda dr: dr[1].speed)


def _around(design: Design, kappa_range: tuple[float, float], alpha_range: tuple[float, float],
            allowed: Allowed) -> list[tuple[float, float]]:
    """The (κ_eff, α) of the eight half a grid step (TWIN_GRID over the ranges) around ``design``, κ_eff inside its
    range, those ``allowed``."""
    a_lo, a_hi = _alpha_grid(alpha_range)
    dk = (kappa_range[1] - kappa_range[0]) / (TWIN_GRID[0] - 1) / 2.0
    da = (a_hi - a_lo) / (TWIN_GRID[1] - 1) / 2.0
    near = [(design.kappa_eff + i * dk, design.alpha + j * da) for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j]
    return [(k, a) for k, a in near if kappa_range[0] <= k <= kappa_range[1] and allowed(k, a)]


def _alpha_grid(alpha_range: tuple[float, float]) -> tuple[float, float]:
    """The grid's α ends: from TWIN_ALPHA_MIN (or the range's low end) to 0.01 rad under the range's high end (the
    path's fastest amplitude, solved to ~1e-5 rad: one grid per settings, made once)."""
    lo = max(alpha_range[0], TWIN_ALPHA_MIN)
    return lo, max(lo, math.floor(alpha_range[1] * 100.0 + 1e-9) / 100.0)
