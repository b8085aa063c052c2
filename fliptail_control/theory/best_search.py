"""The world's fastest gait, found by measurement: a compass search over the designer's two knobs (κ_eff, α).

When the target is beyond what the world swims, the speed loop's integral action along its design path
(:mod:`~fliptail_control.theory.speed_loop`) would keep raising the design speed v_cmd: on the exact body in slow
water the measured speed rises with v_cmd, peaks, and falls, and the path's end leaves the envelope. The model
cannot say where the world's peak is (its speed grows along the whole path), so the search measures it.

It is a compass (pattern) search on the measured one-period mean speed v̄(κ_eff, α) of fixed designs: each probe is
the natural oscillation of the design body at (κ_eff, α) with its consistent speed (Fig. 7's intersection,
:func:`~fliptail_control.theory.design.design_at_stiffness`), swum for the loop's settle-and-measure periods. After
its start it swims a few scouts once each (soft to stiff designs at a larger amplitude, :func:`scouts`: the world's
best is often several steps away, past slower gaits). From the best design measured so far it tries the four
neighbours κ_eff ± Δκ, α ± Δα, one at a time, in turn. A probe that beats the best by more than ``IMPROVEMENT``
becomes the best and its direction is tried again first (the pattern); the first time all four fail, the best is
swum again (its speed becomes the mean of both measurements, and any other design measured that now beats it becomes
the best);
when all four fail, both steps halve; when both are below their floors, the search ends at the best, which the loop
then holds. Probes outside κ_eff's range or α's, or with no consistent design on the model, are skipped without
swimming them.

A guide (:class:`Guide`: the world's twin, :mod:`fliptail_control.offline.twin`, which identifies the exact body and
simulates the grid's fixed designs in it) may name a first probe (:meth:`CompassSearch.first`): the guess is swum
before the start, measured from when the guide says it settles, and when it swims within GUESS_TRUST of the speed the
guide predicted, and no design the loop measured before the search (``known``) swam faster, the search ends there.
Otherwise the search goes on as without it (the start, the scouts, the compass), the guess one more design measured.
Holding its best under the target, the loop may ask the guide again from the held gait (:meth:`BestFinder.look_again`,
LOOKS), over the held design's neighbours and the designs the amplitude bounds left out (the guide looks past a bound,
the compass never does): a guess the guide saw swim steadily, predicted faster than the held speed, is swum as one more
probe (:meth:`CompassSearch.again`). The world has the last word; the guide only says what to measure next.

Why a search on measurements and not a rule that only halts: the fastest fixed design of a slow exact world is often
off the path (``fliptail reach --model nonlinear --world mu_n=0.25``: the best cell is κ_eff 4, α 1.8 rad, 0.229
m/s, where the path peaks at 0.208 m/s), so stopping at the path's peak leaves 10 % of the world's speed unused.
Apart from the scouts, a probe never moves far from a design that swam well (one step of each knob), and a probe
that swims slower is abandoned after one measurement, so the search stays near gaits the world has shown it can
swim.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from fliptail_control.analysis.steady_state import period_mean
from fliptail_control.theory.design import Design, design_at_stiffness
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.validation import FliptailError, FloatArray

__all__ = ["GUESS_TRUST", "IMPROVEMENT", "LOOKS", "Allowed", "BestFinder", "CompassSearch", "Guess", "Guide", "Probe", "scouts"]

#: A probe is better when it swims faster than the best by more than this (relative): above the scatter of a
#: 4-period mean on the exact body in slow water (whose gait is not periodic: its one-period means wander by ±2.5 %).
IMPROVEMENT = 0.005
#: The first steps of κ_eff and α, as fractions of their ranges, and the floors where the search ends: one round at the
#: first steps (the steps halve under the floors at once). With floors (0.08, 0.05) a second round at half the steps
#: followed; with the scouts (measured before the watch after settling), 3 of the first 20 out-of-reach worlds of
#: bench_world_loop's small exact map were then still searching at 150 s, ending slower than the best they had found
#: (16 of 20 within 5 % of the world's best, against 17 with one round).
FIRST_STEP = (0.2, 0.12)
LAST_STEP = (0.15, 0.1)
#: The scouts: after the start, designs across κ_eff's range (these fractions of it) at SCOUT_AMPLITUDE × the path's
#: base amplitude are swum once each, and the compass starts from the fastest design measured. On the exact body in
#: slow water the fastest fixed design is often soft and large (κ_eff 4-8, α 1.8 rad), several steps from where the
#: path's speed fell, past valleys a local search does not cross (see :func:`scouts`).
SCOUT_KAPPA = (0.4, 0.6, 0.8)
SCOUT_AMPLITUDE = 1.5
#: A probe swims SETTLE periods before it is measured; its measurement ends when two one-period means in a row agree
#: to STEADY, or after MEASURE periods (a probe whose gait breaks down is abandoned at once: the speed loop's watch,
#: :data:`~fliptail_control.theory.speed_loop.BREAKDOWN`). A held gait is measured every MEASURE periods.
SETTLE, MEASURE, STEADY = 1, 6, 0.005
#: A probe whose first two measured periods both swim more than RACE under the best is measured by their mean and
#: left at once (it cannot become the best): on the default exact map (500 worlds, 180 s) a search swam a median of 9
#: probes for 62 s, half of them to MEASURE periods; of 569 probes this rule would have cut 125 (332 periods) and
#: one of them would have become the best (0 at 8 %, 1 at 3 %, 10 when cut after one period at 5 %).
RACE = 0.05
#: While holding the fastest gait found, two MEASURE-period means in a row this far (relative) from its speed mean
#: that the world has changed: the loop tracks again.
HOLD_CHANGE = 0.08
#: A bound on the amplitudes (a gait broke down at α_b, the best is at α) lies this fraction of α_b − α below α_b.
BOUND_MARGIN = 0.5
#: ... and at least this far below it (rad): a breakdown shows a few hundredths of a radian above where it begins.
BOUND_MIN = 0.1
#: Holding its best, the search asks its guide again, at most this many times, from the held gait (the world's state
#: the guide simulates is then a steady gait, not the one that fell): a guess predicted to swim faster than the held
#: speed by more than IMPROVEMENT is swum as one more probe (:meth:`BestFinder.look_again`). Default exact map, Monte
#: Carlo 417: the first guess, made from the state where the path's gait fell, holds κ_eff 9.47, α 1.25 rad at 0.259
#: m/s; from that gait, held, κ_eff 10, α 1.36 rad swims 0.274 (``fliptail reach``: 0.274 at α 1.40, from rest).
LOOKS = 2
#: The four directions (dκ, dα), in the order they are tried from a fresh best: more amplitude, less stiffness, more
#: stiffness, less amplitude (on a slow exact world the path ends stiff and large, the peak lies softer and larger).
DIRECTIONS: tuple[tuple[int, int], ...] = ((0, 1), (-1, 0), (1, 0), (0, -1))
#: A guess (a design a model of the world says is the fastest) is held at once when it swims no more than this fraction
#: under the speed the model gave it (a guide may allow more for a gait whose periods spread); else the search goes on
#: from the faster of the guess and its start.
GUESS_TRUST = 0.03

#: Whether the search may swim (κ_eff, α): inside its ranges and under its amplitude bounds.
Allowed = Callable[[float, float], bool]


class Guess(Protocol):
    """A guide's answer: the design it says swims fastest and the speed it says it swims at."""

    @property
    def design(self) -> Design: ...

    @property
    def speed(self) -> float: ...

    @property
    def settle(self) -> float:
        """Seconds after the switch until the guess swims steadily (its measurement starts no sooner)."""
        ...

    @property
    def tolerance(self) -> float:
        """How far under its speed a measurement in the world still confirms the guess (relative, ≥ GUESS_TRUST)."""
        ...

    @property
    def steady(self) -> bool:
        """Whether the guide saw the guess swim periodically and settle soon (a later guess is swum only then)."""
        ...


class Guide(Protocol):
    """What may guide a search (the identified world's twin, :mod:`fliptail_control.offline.twin`): it takes the
    loop's samples, and when a search starts it may answer a :class:`Guess` of the world's fastest design of ``body``
    among those ``allowed`` (κ_eff in ``kappa_range``, α in ``alpha_range``), or None."""

    def sample_block(self, t: FloatArray, x: FloatArray, tau: FloatArray) -> None: ...

    def break_window(self) -> None: ...

    def guess(self, body: FliptailParameters, start: Design, kappa_range: tuple[float, float],
              alpha_range: tuple[float, float], allowed: Allowed, near: bool = False,
              beyond: Allowed | None = None) -> Guess | None:
        """``near``: only designs close to ``start`` (a later look from the gait held, :meth:`BestFinder.look_again`),
        and those ``beyond`` lets through that ``allowed`` does not (the designs the search's amplitude bounds left
        out, :meth:`CompassSearch.in_ranges`)."""
        ...

    def said(self) -> str:
        """Its last guess, or why it had none, for the loop's state."""
        ...

    def prepare(self, body: FliptailParameters, start: Design, kappa_range: tuple[float, float],
                alpha_range: tuple[float, float]) -> object:
        """Make now what a guess over these ranges needs that does not depend on the world (the loop's start)."""
        ...


def scouts(kappa_range: tuple[float, float], alpha0: float) -> list[tuple[float, float]]:
    """The scouts' (κ_eff, α): SCOUT_KAPPA of κ_eff's range at SCOUT_AMPLITUDE × the base amplitude ``alpha0``.

    Why: against ``fliptail reach`` in each out-of-reach world of ``benchmarks/bench_world_loop.py``'s small exact map
    (125 worlds, 150 s), the compass search alone ended within 5 % of the world's best in 30 of 50 (worst 0.786 ×,
    median 0.970 ×; out of sample, ``--seed 1``, 36 of 54). Where it missed, the best lay at α 1.8 rad and softer than
    the start, and every probe around the start swam slower. With the scouts (the amplitude bounds held at the
    stiffness where a gait fell, and the speed loop's watch from the end of a probe's settling) 45 of 51 (worst
    0.715 ×, median 1.010 ×; out of sample 46 of 53, worst 0.888 ×), none leaving the envelope.
    """
    lo, hi = kappa_range
    return [(lo + f * (hi - lo), SCOUT_AMPLITUDE * alpha0) for f in SCOUT_KAPPA]


@dataclass(frozen=True)
class Probe:
    """A design the search has swum (or is swimming), and its measured speed (None while pending)."""

    design: Design
    speed: float | None = None


class CompassSearch:
    """The compass search of the module docstring, one probe at a time.

    ``next_probe()`` gives the design to swim next (None: the search has ended, :attr:`best` is the answer);
    ``measured(v)`` reports the pending probe's speed. ``scouts`` ((κ_eff, α) pairs, :func:`scouts`) are swum once
    each after the start, before the compass; a scout off the ranges or the bounds, or with no design, is skipped.
    ``bounds``: amplitude bounds (κ_b, α_hi) known before the search (a search before it in the same world).
    ``known``: designs measured before the search (by the loop while it tracked) with their speeds; they compete with
    the guess and the start (:meth:`measured`), and with a best swum again, as the probes measured do.
    """

    def __init__(self, body: FliptailParameters, start: Design, kappa_range: tuple[float, float],
                 alpha_range: tuple[float, float], scouts: Sequence[tuple[float, float]] = (),
                 bounds: Sequence[tuple[float, float]] = (), known: Sequence[Probe] = ()) -> None:
        self.body = body
        self.kappa_range = (float(kappa_range[0]), float(kappa_range[1]))
        self.alpha_range = (float(alpha_range[0]), float(alpha_range[1]))
        dk, da = (self.kappa_range[1] - self.kappa_range[0]), (self.alpha_range[1] - self.alpha_range[0])
        self.step = [FIRST_STEP[0] * dk, FIRST_STEP[1] * da]
        self.floor = (LAST_STEP[0] * dk, LAST_STEP[1] * da)
        self.best = Probe(start, None)  # the start is measured first, as a probe
        self.probes: list[Probe] = []
        self.known = [q for q in known if q.speed is not None]  # measured before the search: they compete as probes
        self.pending: Design | None = start
        self._direction = 0  # index into DIRECTIONS of the next neighbour to try
        self._failed = 0  # neighbours tried (or skipped) since the best last changed or the steps last halved
        self._round: list[Probe] = []  # the neighbours measured in that time
        self._remeasured = False  # whether a best was swum again (once per search, see :meth:`next_probe`)
        self._scouts = [(float(k), float(a)) for k, a in scouts]  # the scouts not yet swum
        self._scouting = False  # whether the pending probe is a scout
        self.guess: tuple[Design, float] | None = None  # a guide's guess and the speed it predicted (:meth:`first`)
        self._tolerance = GUESS_TRUST  # how far under that speed the guess is still confirmed
        self._guessing = False  # whether the pending probe is the guess
        self._guessed: Probe | None = None  # the guess, measured slower than predicted: it competes with the start
        #: (κ_b, α_hi): no probe at κ_eff ≥ κ_b above α_hi (a gait fell or broke down there; :meth:`bound_amplitude`)
        self.bounds: list[tuple[float, float]] = [(float(k), float(a)) for k, a in bounds]
        self.done = False
        self._looking: tuple[float, float] | None = None  # a later guess pending (:meth:`again`): (predicted, tolerance)

    def first(self, design: Design, predicted: float, tolerance: float = GUESS_TRUST) -> None:
        """Swim ``design`` (a guide's guess, predicted to swim at ``predicted``) before the start: when it swims at
        least (1 − ``tolerance``) × that, the search ends there; else the start is measured next, then the scouts,
        and the compass goes on from the fastest (the world did not swim as the guide said: its other answers are not
        trusted either)."""
        self.guess = (design, float(predicted))
        self._tolerance = max(GUESS_TRUST, float(tolerance))
        self.pending, self._guessing = design, True

    def again(self, design: Design, predicted: float, tolerance: float = GUESS_TRUST) -> None:
        """The search has ended; swim ``design`` (a guide's later guess, predicted at ``predicted``) as one more probe:
        it becomes the best when it swims at least (1 − ``tolerance``) × that and beats the best (:meth:`_beaten`); the
        search then ends again, at the best."""
        if not self.done or self.pending is not None:
            raise RuntimeError("a later guess is swum only once the search has ended")
        self.done, self.pending = False, design
        self._looking = (float(predicted), max(GUESS_TRUST, float(tolerance)))

    def in_ranges(self, kappa: float, alpha: float) -> bool:
        """Whether (κ_eff, α) is inside the knobs' ranges, whatever the amplitude bounds."""
        (k_lo, k_hi), (a_lo, a_hi) = self.kappa_range, self.alpha_range
        return k_lo - 1e-12 <= kappa <= k_hi + 1e-12 and a_lo - 1e-12 <= alpha <= a_hi + 1e-12

    def allowed(self, kappa: float, alpha: float) -> bool:
        """Whether (κ_eff, α) is inside the ranges and under every amplitude bound at its stiffness."""
        if not self.in_ranges(kappa, alpha):
            return False
        return not any(kappa >= k_b - 1e-12 and alpha > a_hi_b + 1e-12 for k_b, a_hi_b in self.bounds)

    def _neighbour(self, direction: tuple[int, int]) -> Design | None:
        """The probe one step from the best in ``direction``, or None when it is not allowed or has no design."""
        b = self.best.design
        return self._design(b.kappa_eff + direction[0] * self.step[0], b.alpha + direction[1] * self.step[1])

    def _design(self, kappa: float, alpha: float) -> Design | None:
        """The natural oscillation at (κ_eff, α) with the best's η, method and k_c,i, or None (not allowed, or none)."""
        if not self.allowed(kappa, alpha):
            return None
        b = self.best.design
        try:
            return design_at_stiffness(self.body, kappa, alpha, b.eta, b.method, b.k_c_motor, b.oscillation.v_o)
        except FliptailError:
            return None

    def next_probe(self) -> Design | None:
        """The next design to swim, or None when the search has ended (both steps under their floors)."""
        if self.pending is not None:
            return self.pending
        if self.done:
            return None
        while self._scouts and self.best.speed is not None:  # the start is measured: the scouts, once each
            probe = self._design(*self._scouts.pop(0))
            if probe is not None:
                self.pending, self._scouting = probe, True
                return probe
        while not self.done:
            if self._failed >= len(DIRECTIONS) and not self._remeasured and self._round and self.best.speed is not None:
                # every neighbour swam slower: before the steps halve, the best is swum again. On the exact body in
                # slow water one measurement of a gait wanders by a few per cent, and a best measured high once
                # would otherwise end the search next to it (the slow exact world with the command limit: 0.2217
                # m/s measured at the start, 0.21 held, every neighbour "slower")
                self._remeasured = True
                self.pending = self.best.design
                return self.pending
            if self._failed >= len(DIRECTIONS):
                self.step = [s / 2.0 for s in self.step]
                self._failed = 0
                self._round = []
                if self.step[0] < self.floor[0] and self.step[1] < self.floor[1]:
                    self.done = True
                    break
            probe = self._neighbour(DIRECTIONS[self._direction])
            if probe is not None:
                self.pending = probe
                return probe
            self._fail()
        self.pending = None
        return None

    def bound_amplitude(self, alpha: float, kappa: float = -math.inf) -> None:
        """No probe at ``alpha`` or above from now on at κ_eff ≥ ``kappa`` (a gait broke down or fell at (κ_eff, α)):
        the bound lies BOUND_MARGIN of the way down to the best's amplitude, at least BOUND_MIN under ``alpha``. An
        ``alpha`` not above the best's bounds nothing (the best's own amplitude stays allowed).

        Why only at that stiffness and stiffer: on the exact body in slow water the amplitude where the speed falls
        rises as the body softens (``fliptail reach --model nonlinear --world mu_n=0.25 --alpha-range 0.6 3 --grid 10 9``:
        κ_eff 10 falls from 0.18 to 0.12 m/s past α 1.2 rad, κ_eff 5 swims 0.21-0.23 m/s from α 1.2 to 3 rad), and the
        world's fastest gait is often soft and large."""
        if alpha <= self.best.design.alpha:
            return
        lo, hi = self.alpha_range
        self.bounds.append((float(kappa),
                            max(lo, min(hi, alpha - max(BOUND_MARGIN * (alpha - self.best.design.alpha), BOUND_MIN)))))

    def bound_at(self, design: Design) -> None:
        """``design`` (the best, held) broke down: no probe at its amplitude or above at its stiffness and stiffer from
        now on (BOUND_MIN under it); :meth:`bound_amplitude` keeps the best's own amplitude allowed."""
        self.bounds.append((design.kappa_eff, max(self.alpha_range[0], design.alpha - BOUND_MIN)))

    def _fail(self) -> None:
        self._failed += 1
        self._direction = (self._direction + 1) % len(DIRECTIONS)

    @staticmethod
    def _beaten(probe: Probe, rivals: Sequence[Probe]) -> bool:
        """Whether a rival swam faster than ``probe`` by more than IMPROVEMENT."""
        assert probe.speed is not None
        return any(q.speed is not None and q.speed > probe.speed * (1.0 + IMPROVEMENT) for q in rivals)

    @staticmethod
    def _faster(probe: Probe, rivals: Sequence[Probe]) -> Probe:
        """The fastest of ``rivals`` when it swam faster than ``probe`` by more than IMPROVEMENT, else ``probe``."""
        measured = [q for q in rivals if q.speed is not None]
        if not measured:
            return probe
        rival = max(measured, key=lambda q: q.speed or -math.inf)
        return rival if CompassSearch._beaten(probe, [rival]) else probe

    def measured(self, speed: float) -> bool:
        """The pending probe swam at ``speed``: it becomes the best if it beats it. Returns whether it did."""
        if self.pending is None:
            raise RuntimeError("no probe is pending")
        again = self.pending is self.best.design and self.best.speed is not None  # the best, swum again
        probe = Probe(self.pending, float(speed))
        self.probes.append(probe)
        self.pending = None
        if self._looking is not None:  # a later guess: the best when confirmed and faster; the search ends either way
            predicted, tolerance = self._looking
            self._looking, self.done = None, True
            if speed >= (1.0 - tolerance) * predicted and self._beaten(self.best, [probe]):
                self.best = probe
                self.guess = (probe.design, predicted)  # the guide's answer, confirmed: the guess the search ended at
                return True
            return False
        if self._guessing:  # the guess: held when it swims as predicted and no design known swam faster, else the
            assert self.guess is not None  # start next
            self._guessing = False
            if speed >= (1.0 - self._tolerance) * self.guess[1] and not self._beaten(probe, self.known):
                self.best, self.done = probe, True
                return True
            self._guessed = probe
            self.pending = self.best.design
            return False
        if self.best.speed is None:  # the start: the best, unless the guess or a design known swam faster
            rivals = [*self.known, *([self._guessed] if self._guessed is not None else [])]
            self._guessed = None
            self.best = self._faster(probe, rivals)
            return self.best is probe
        if self._scouting:  # a scout: the best if it beats it; the compass has not begun
            self._scouting = False
            if self.best.speed is not None and self._beaten(self.best, [probe]):
                self.best = probe
                return True
            return False
        if again:  # its speed is the mean of both measurements, and a neighbour may now beat it
            assert self.best.speed is not None
            mean = 0.5 * (self.best.speed + float(speed))
            self.best = Probe(self.best.design, mean)
            # every design measured competes, not only this round's: a scout or an earlier round's probe may swim
            # faster than a best measured high once (default exact map at 180 s, grid cell 8: the start measured
            # 0.2195 m/s, then 0.1018 when swum again; the fastest other probe was a scout, 0.2147, not in the round,
            # and the search held a neighbour at 0.187 where `fliptail reach` finds 0.218)
            rivals = [q for q in (*self.known, *self.probes) if q.design is not self.best.design]
            self.best = self._faster(self.best, rivals)
            if self.best.design is not probe.design:
                self._failed, self._round = 0, []
                return True
            return False
        if self._beaten(self.best, [probe]):
            self.best = probe
            self._failed, self._round = 0, []  # the same direction is tried again first
            return True
        self._round.append(probe)
        self._fail()
        return False


class BestFinder:
    """The speed loop's out-of-reach mode: the compass search, then holding its best (see the module docstring).

    The loop calls :meth:`tick` when :attr:`due` (a measurement of the design in force is complete) and
    :meth:`abort` when its watch sees the gait break down; each answers ``("wait", None)``, ``("move", design)``
    (put it in force: a probe, or the best found) or ``("retrack", None)`` (back to integral action: a probe reached
    the target, the world the held gait swims in has changed, or the held gait broke down; :attr:`why` says which).
    """

    def __init__(self, body: FliptailParameters, start: Design, kappa_range: tuple[float, float],
                 alpha_range: tuple[float, float], t: float, scouts: Sequence[tuple[float, float]] = (),
                 bounds: Sequence[tuple[float, float]] = (), known: Sequence[Probe] = ()) -> None:
        self.search = CompassSearch(body, start, kappa_range, alpha_range, scouts, bounds, known)
        self.mode = "search"
        self.current = start
        self.window_from = t + SETTLE * start.oscillation.period  # where the current measurement starts
        self.held_speed = math.nan
        self.ceiling = -math.inf  # a confirmed guess predicted under this is held at the target (:meth:`first`)
        self.measured = math.nan  # the last whole measurement (MEASURE periods)
        self._off = False  # the last hold window was off the held speed
        self._periods = 0  # whole periods measured of the design in force
        self._last = math.nan  # the last one-period mean
        self.looks = 0  # later guesses asked for (:meth:`look_again`, with the guide's answer or none)
        #: why the finder answered "retrack": "reached" (a probe or the held gait swam at the target), "changed" (the
        #: held gait's speed moved by HOLD_CHANGE twice: the world changed), "breakdown" (the held gait broke down)
        self.why = ""

    def first(self, guess: Guess, t: float, ceiling: float = -math.inf) -> None:
        """Swim a guide's ``guess`` first (:meth:`CompassSearch.first`), from ``t``; a confirmed guess predicted under
        ``ceiling`` is held even when it swims at the target (:meth:`_at_peak`)."""
        self.ceiling = float(ceiling)
        self.search.first(guess.design, guess.speed, guess.tolerance)
        self.current = guess.design
        self.window_from, self._periods = t + max(SETTLE * guess.design.oscillation.period, guess.settle), 0

    @property
    def due(self) -> float:
        """When the next whole period of the measurement ends (sim s): a probe is measured period by period."""
        return self.window_from + (self._periods + 1) * self.current.oscillation.period

    @property
    def reference(self) -> float | None:
        """The speed a breakdown is judged against: the best measured (searching), the held speed (holding)."""
        return self.held_speed if self.mode == "hold" else self.search.best.speed

    def tick(self, t: float, tt: FloatArray, vv: FloatArray, reached: float) -> tuple[str, Design | None]:
        """A period of the measurement has ended (``reached``: the speed that counts as on target). A probe's
        measurement is complete when its last two one-period means agree to STEADY, or both are more than RACE under
        the best's speed (their mean, either way), or after MEASURE periods (the mean of all but the first two: a gait
        that does not settle, as on the exact body in slow water, is measured by its average)."""
        T = self.current.oscillation.period
        self._periods += 1
        if self.mode == "hold":
            if self._periods < MEASURE:
                return "wait", None
            self.measured = v = period_mean(tt, vv, self.window_from, t)
            off = abs(v - self.held_speed) > HOLD_CHANGE * self.held_speed
            reached_it = v >= reached and not self._at_peak(v)
            if reached_it or (off and self._off):
                self.why = "reached" if reached_it else "changed"
                return "retrack", None
            self._off = off
            if not off:  # the held speed follows the gait's slow wander
                self.held_speed += 0.5 * (v - self.held_speed)
            self.window_from, self._periods = t, 0
            return "wait", None
        last = period_mean(tt, vv, t - T, t)
        best = self.search.best
        behind = (best.speed is not None and self.current is not best.design
                  and max(last, self._last) < (1.0 - RACE) * best.speed)
        if self._periods >= 2 and (behind or abs(last - self._last) <= STEADY * abs(last)):
            v = 0.5 * (last + self._last)
        elif self._periods >= MEASURE:
            v = period_mean(tt, vv, self.window_from + 2 * T, t)
        else:
            self._last = last
            return "wait", None
        self.measured = v
        self.search.measured(v)
        if v >= reached and not self._at_peak(v):
            self.why = "reached"
            return "retrack", None
        return self._next(t)

    @property
    def may_look(self) -> bool:
        """Whether the loop may ask its guide again now: holding, a whole measurement of the held gait just ended on
        its held speed (the gait steady), fewer than LOOKS later guesses asked for (the loop asks only under its
        target, :meth:`~fliptail_control.theory.speed_loop.SpeedLoop._look_again`)."""
        return (self.mode == "hold" and self._periods == 0 and not self._off and self.looks < LOOKS
                and math.isfinite(self.measured))

    def look_again(self, guess: Guess | None, t: float, ceiling: float = -math.inf) -> tuple[str, Design | None]:
        """Swim a guide's later ``guess`` (made from the held gait) when it is predicted faster than the held speed by
        more than IMPROVEMENT, and the guide saw it swim steadily (``steady``: a wandering gait's speed depends on the
        state it starts from, and the held gait is one the world has confirmed; default exact map at --seed 1, Monte
        Carlo 199: held at 0.1827 m/s, 0.999 × ``fliptail reach``'s best, a later guess predicted 0.1882 at a gait that
        settled only after 19 s in the twin swam 0.147 at 60 s): ``("move", its design)``, the search a probe long
        again (:meth:`CompassSearch.again`); else (or with no ``guess``: the guide had none) ``("wait", None)``,
        holding on. Every call counts as one of the LOOKS. ``ceiling``: as :meth:`first`'s, for the later guess (a
        later guess the world confirms becomes the search's guess: :attr:`at_peak`)."""
        self.looks += 1
        if (guess is None or not guess.steady or guess.design is self.search.best.design
                or guess.speed <= self.held_speed * (1.0 + IMPROVEMENT)):
            return "wait", None
        self.search.again(guess.design, guess.speed, guess.tolerance)
        self.ceiling = max(self.ceiling, float(ceiling))
        self.mode, self.current = "search", guess.design
        self.window_from, self._periods = t + max(SETTLE * guess.design.oscillation.period, guess.settle), 0
        self._last = math.nan
        return "move", guess.design

    def _at_peak(self, speed: float) -> bool:
        """Whether the search ended at a guess the world confirmed whose predicted speed is under :attr:`ceiling`, and
        whose measured ``speed`` is not above it either: the world's fastest gait swims at the target, no faster, so
        tracking could only swim slower (on the design path through it the speed falls as v_cmd rises, and integral
        action walks down it to the next search: one thin exact world went round that cycle twice in 60 s). It is
        held. A gait that swims more than the ceiling is not at the target: tracking brings it down the path through
        it, on the side where the speed rises with v_cmd."""
        return self.at_peak and speed <= self.ceiling

    @property
    def at_peak(self) -> bool:
        """Whether the search ended at the guide's guess (the first, or a later one: :meth:`look_again`), confirmed,
        predicted under :attr:`ceiling` (see :meth:`_at_peak`): the design held is the world's fastest gait by the
        guide and by measurement. A later guess needs it as much as the first: default exact map at --seed 1, Monte
        Carlo 34, held at 0.288 m/s, a later look swam κ_eff 10, α 1.68 rad at 0.2987 (on target within 1 %); tracked
        from there, integral action pushed the amplitude past the speed's peak, the gait fell, and the loop went round
        search, hold and look again, 2.7 % under the target at 60 s."""
        g = self.search.guess
        return (g is not None and self.search.done and self.search.best.design is g[0]
                and g[1] < self.ceiling)

    def abort(self, t: float, speed: float) -> tuple[str, Design | None]:
        """The gait in force breaks down (its speed fell to ``speed``): a probe is abandoned, a held gait retracked.
        A probe that broke down at a larger amplitude than the best's bounds the amplitudes the search tries from
        then on at its stiffness and stiffer (:meth:`CompassSearch.bound_amplitude`): on the exact body a gait breaks
        down above an amplitude, and a second probe there finds the body already coiling."""
        self.measured = speed
        if self.mode == "hold":
            self.search.bound_at(self.current)
            self.why = "breakdown"
            return "retrack", None
        pending = self.search.pending
        if pending is not None:
            self.search.measured(speed)
            self.search.bound_amplitude(pending.alpha, pending.kappa_eff)
        return self._next(t)

    def _next(self, t: float) -> tuple[str, Design | None]:
        probe = self.search.next_probe()
        if probe is None:
            best = self.search.best
            assert best.speed is not None
            self.mode, self.held_speed = "hold", best.speed
            probe = best.design
        self.current = probe
        self.window_from, self._periods = t + SETTLE * probe.oscillation.period, 0
        return "move", probe
