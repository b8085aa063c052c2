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

The design path (:class:`~fliptail_control.theory.design_path.DesignPath`) turns v_cmd into a design with the
designer's two knobs. When the world's speed peaks along the path short of the target (the measured speed falls
as v_cmd rises, as on the exact body in slow water), the loop searches the two knobs for the world's fastest gait
and holds it (:mod:`~fliptail_control.theory.best_search`); while it searches, a watch abandons at once a probe whose
gait breaks down. A held gait that breaks down sends the loop back to the path it began on, from the design its
search started at; the amplitude bounds a search learnt (where gaits broke down) go to the next search, until the
world changes. On the amplitude knob α rises by at most MAX_ALPHA_STEP per update, a fall of 1 % is the peak
(AMPLITUDE_PEAK_DROP), and a larger fall is a gait breaking down (BREAKDOWN_FALL): it is measured at once, the search
starts from the fastest design measured at the path's base amplitude α_0, and never tries the amplitude that fell.
Where the speed still rises at the path's fast end (the bilinear worlds), that end is the world's best along the path and
the loop holds it, as the clamp says.

The same object runs in the designer node and in the offline closed loop
(:func:`fliptail_control.offline.closed_loop.simulate`), fed the same samples, so a lockstep run
with the loop on still matches the offline loop.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TypedDict

import numpy as np

from fliptail_control.analysis.steady_state import period_mean, ripple_crossings
from fliptail_control.theory.best_search import BestFinder, Guess, Guide, Probe, scouts
from fliptail_control.theory.design import DEFAULT_ALPHA_MAX, DEFAULT_KAPPA_RANGE, Design
from fliptail_control.theory.design_path import DEFAULT_ALPHA_MIN, DesignPath, design_path
from fliptail_control.theory.identification import WorldEstimate, WorldEstimator
from fliptail_control.theory.world_design import PRIORITIES, REDESIGN_CHANGE, body_change, designable_body
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.validation import ConfigError, FliptailError, FloatArray, choice, in_range, integer, positive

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
#: On the amplitude knob the peak is a smaller fall than PEAK_DROP: in steps of MAX_ALPHA_STEP the speed falls by
#: 1-3 % a step past the exact body's peak, and the next step may break the gait down.
AMPLITUDE_PEAK_DROP = 0.01
#: The largest rise of the amplitude α in one update of the integral action (rad): on the exact body a gait breaks
#: down above an amplitude, over a few periods (the README's exact-body map); a step past it by several tenths of a
#: radian leaves the envelope within a second, before any measurement can see the speed fall.
MAX_ALPHA_STEP = 0.1
#: Gain adaptation: after an overshoot (the error changed sign) the gain in effect halves, down to gain/16;
#: while the error keeps its sign it grows back by a quarter per update, up to the gain set.
GAIN_DOWN, GAIN_UP, GAIN_FLOOR = 0.5, 1.25, 1.0 / 16.0
#: An error larger than this (relative to the target) restores the gain set at once: the world (or the target) has
#: changed, and a gain halved by the overshoots of the last convergence would take a dozen updates to grow back.
#: Unless the two errors before it were as large and the three are not all of one sign: that is the loop swinging
#: past the target and back by itself (a world whose speed rises with v_cmd several times as steeply as the model's:
#: + - + - or + - - + - -), and it halves the gain as any overshoot. (One large error of the other sign after a large
#: one is not yet a swing: the first measurement of a start-up transient is large too.)
LARGE_ERROR = 0.05
#: Relative error under which the loop reports itself on target.
ON_TARGET = 0.01
#: The world's speed has peaked along the path when a rise of v_cmd brings a fall of the measured speed by more
#: than this (relative), v_cmd having risen by more than ON_TARGET (on the amplitude knob: at all) and the speed being
#: short of the target by more than this too; then the loop searches (:mod:`~fliptail_control.theory.best_search`).
PEAK_DROP = 0.03
#: The watch: while searching or holding, every WATCH periods between updates the loop looks at the mean speed of the
#: last WATCH periods; under BREAKDOWN times the best speed measured (the held one, when holding) the gait is breaking
#: down (on the exact body a stiff, large gait can coil and leave the envelope within three periods of its redesign),
#: and the search abandons the probe at once (a held gait is tracked again). A probe is watched from the end of its
#: settling period on: a window that reaches into it sees the switch's transient, or the body still recovering from
#: the probe before, and abandoned five probes in a row within 6 s in one slow exact world (the retrack that followed
#: climbed to the path's end and left the envelope; bench_world_loop's small map: 1 of 125 runs left it, 0 now).
WATCH, BREAKDOWN = 0.5, 0.7
#: While tracking on the amplitude knob, a fall of the speed over the last period by more than this (relative to the
#: update before) is a breakdown under way, not a transient: it is measured at once, not postponed (on the exact body
#: it grows over several periods, and a retreat within about 4 s brings the gait back).
BREAKDOWN_FALL = 0.04
#: A plateau: on the amplitude knob, over the last PLATEAU_UPDATES updates of integral action, all short of the target
#: by more than ON_TARGET, v_cmd rose by more than ON_TARGET and the measured speed by less than PLATEAU_SLOPE of that
#: rise. Then the path is not the way to the target either (on the exact body at κ_max the world's speed can stay
#: flat over a radian of α while the model's rises: four worlds of the default exact map climbed 0.29-0.298 m/s for
#: 30-40 s, each step capped at MAX_ALPHA_STEP, and reached 0.3 m/s only after a fall started a search that found it at
#: a softer, larger gait): the loop searches as past a peak, when its guide (the world's twin) has a guess of the
#: world's best to swim first. Integral action at that slope would close at most 0.7 × 0.3 of the error per update;
#: a search without a guess measures probe after probe (a median 56 s on the exact map), longer than the climb, and
#: in the bilinear map's slow worlds (the twin silent there) it left 21 runs searching at 60 s that had climbed to the
#: path's end.
PLATEAU_UPDATES, PLATEAU_SLOPE = 4, 0.3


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
    knob: str  # "stiffness" or "amplitude": which knob moves at the current v_cmd; "both" while searching or holding
    kappa_eff: float
    alpha: float
    mode: str  # "track" (integral action), "search" (for the world's fastest gait), "hold" (holding it)
    designed_for: str  # "model" (the body the loop was told about) or "identified" (the world as identified)
    guide: str  # what the search's guide (the twin) last said: its guess, or why it had none ("" without a guide)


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
                 update_periods: int = DEFAULT_UPDATE_PERIODS, estimator: WorldEstimator | None = None,
                 guide: Guide | None = None, priority: str = "speed") -> None:
        self.path = path
        self.home = path  # the path the loop began on (or made for the world as identified): a breakdown returns here
        self.model = path.body  # the body the loop was told about
        self.estimator = estimator  # when set, the loop designs for the world as identified (theory/world_design.py)
        # what the loop keeps where the identified body's path does not reach the target
        self.priority = choice("identification priority", priority, PRIORITIES, ConfigError)
        self.guide = guide  # when set, a search swims its guess of the world's fastest design first (the twin)
        self.identified: WorldEstimate | None = None  # the estimate the design in force is for
        self._unusable: FliptailParameters | None = None  # an identified body with no design path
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
        self.error_before = math.nan  # the error of the update before the last (a swing is three of them)
        self._t: deque[float] = deque()
        self._v: deque[float] = deque()
        self.mode = "track"  # "track" (integral action on the path), "search" (the world's best), "hold" (found it)
        self.finder: BestFinder | None = None
        self.best_seen: tuple[Design, float] | None = None  # the fastest design measured while tracking
        self.best_at_base: tuple[Design, float] | None = None  # the fastest measured at the path's base amplitude α_0
        self.last_measure: tuple[float, float] = (math.nan, math.nan)  # (v_cmd, measured) of the update before
        #: (v_cmd, measured) of the last PLATEAU_UPDATES + 1 updates of integral action on one path (the plateau rule)
        self.climb: deque[tuple[float, float]] = deque(maxlen=PLATEAU_UPDATES + 1)
        self._due = math.nan  # the next update proper (next_update may be a watch before it)
        #: what the searches learnt of this world: amplitude bounds (κ_b, α_hi) where gaits broke down or fell, handed
        #: to the next search; forgotten when the world changes (a held speed moved, a new identified world)
        self.learned: list[tuple[float, float]] = []
        self.home_start: Design | None = None  # where a search on the home path started
        if guide is not None:  # the guide's world-free work now, not in a redesign
            guide.prepare(self.home.body, design, *self._guide_ranges())

    @classmethod
    def from_design(cls, design: Design, target: float, kappa_range: tuple[float, float] = DEFAULT_KAPPA_RANGE,
                    alpha_max: float = DEFAULT_ALPHA_MAX, gain: float = DEFAULT_GAIN,
                    update_periods: int = DEFAULT_UPDATE_PERIODS,
                    estimator: WorldEstimator | None = None, guide: Guide | None = None,
                    priority: str = "speed") -> SpeedLoop:
        """The loop from the design in force, on the design path through it: κ_eff in ``kappa_range`` at the design's
        α, then α from DEFAULT_ALPHA_MIN up to ``alpha_max`` (widened to hold the design's own α). The one way every
        caller (designer node, offline runs, studies, benchmarks) builds it. With an ``estimator``
        (:class:`~fliptail_control.theory.identification.WorldEstimator`, fed by :meth:`sample`) it designs for the
        world as identified once the estimate allows it (:func:`~fliptail_control.theory.world_design.designable_body`);
        with a ``guide`` (:class:`~fliptail_control.offline.twin.Twin`, fed by :meth:`sample` too) a search for the
        world's fastest gait swims the guide's guess first. ``priority`` (:data:`PRIORITIES`): what the loop keeps
        where no natural oscillation of the identified body reaches the target (see :meth:`_for_world`)."""
        d = design
        path = design_path(d.body, d.alpha, d.eta, d.method, (float(kappa_range[0]), float(kappa_range[1])),
                           (min(DEFAULT_ALPHA_MIN, d.alpha), max(float(alpha_max), d.alpha)), d.k_c_motor)
        path.high, path.low  # noqa: B018  (the ends are found now, not during a run: a redesign stays in ms)
        return cls(path, d, target, gain, update_periods, estimator, guide, priority)

    @property
    def unreachable(self) -> FliptailParameters | None:
        """The last identified body the loop did not design for because its design path does not reach the target
        (priority "speed"), or None."""
        return self._unusable

    @property
    def period(self) -> float:
        """The gait period of the design in force, s."""
        return self.design.oscillation.period

    def _at(self, t: float, due: float) -> None:
        """The next update is due at ``due``; while searching, the watch looks in every WATCH periods until then (a
        probe is a design the world has not shown it can swim; a tracked design moves by one update's step)."""
        self._due = due
        self.next_update = min(due, t + WATCH * self.period) if self.finder is not None else due

    def _schedule(self, t: float, redesigned: bool) -> None:
        self._at(t, t + self.update_periods * self.period)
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
        self._trim(t)
        if math.isnan(self.next_update):
            self._schedule(t, False)
            return None
        if t < self.next_update - 1e-12:
            return None
        if t < self._due - 1e-12:
            return self._watch(t)
        return self._update(t)

    def accumulate(self, ts: FloatArray, vs: FloatArray) -> int:
        """The leading samples of ``ts``, ``vs`` (in time order) that fall before the next update, taken at once as
        :meth:`observe` takes them one by one (they only accumulate: a repeat is skipped, the history trimmed to the
        same horizon, which only grows between updates). Returns how many were taken; the rest go through
        :meth:`observe`. The offline loops' way: a sample at a time costs a Python call per control instant."""
        if math.isnan(self.next_update) or len(ts) == 0:
            return 0
        m = int(np.searchsorted(ts, self.next_update - 1e-12, side="left"))  # ts[:m] < the update: observe's test
        start = int(np.searchsorted(ts[:m], self._t[-1], side="right")) if self._t else 0  # repeats
        if m > start:
            self._t.extend(ts[start:m].tolist())
            self._v.extend(vs[start:m].tolist())
            self.last_t = float(ts[m - 1])
            self._trim(self.last_t)
        return m

    def _trim(self, t: float) -> None:
        """Drop the samples the loop no longer reads at time t: before three periods back and before measure_from."""
        horizon = min(t - 3.0 * self.period, self.measure_from if not math.isnan(self.measure_from) else t)
        while len(self._t) > 2 and self._t[1] < horizon:
            self._t.popleft()
            self._v.popleft()

    def _watch(self, t: float) -> Design | None:
        """While searching or holding: retreat at once when the gait breaks down (see BREAKDOWN)."""
        assert self.finder is not None
        T = self.period
        tt, vv = np.fromiter(self._t, float), np.fromiter(self._v, float)
        ref = self.finder.reference
        settling = self.finder.mode == "search" and t - WATCH * T < self.finder.window_from - 1e-9
        if ref is None or math.isnan(ref) or tt[0] > t - WATCH * T + 1e-9 or settling:
            self._at(t, self._due)
            return None
        speed = period_mean(tt, vv, t - WATCH * T, t)
        if speed >= BREAKDOWN * ref:
            self._at(t, self._due)
            return None
        return self._act(t, *self.finder.abort(t, speed))

    def sample(self, t: float, x: FloatArray, tau: FloatArray) -> None:
        """The state x = (θ, θ', v, ...) at a control instant and the torque applied from it on, for the estimator
        (a loop without one ignores it). The offline loops give it every instant; the designer, every paired state."""
        if self.estimator is not None:
            n = self.path.body.n
            self.estimator.observe(t, x[:n], x[n:2 * n], float(x[2 * n]), tau)
        if self.guide is not None:
            self.guide.sample_block(np.array([t], dtype=float), np.asarray(x, dtype=float)[None],
                                    np.asarray(tau, dtype=float)[None])

    def sample_block(self, t: FloatArray, x: FloatArray, tau: FloatArray) -> None:
        """K samples of :meth:`sample` at once (t (K,), x (K, 2n + 2), tau (K, n)): the offline loops' way."""
        if self.estimator is not None and len(t):
            n = self.path.body.n
            self.estimator.observe_block(t, x[:, :n], x[:, n:2 * n], x[:, 2 * n], tau)
        if self.guide is not None and len(t):
            self.guide.sample_block(t, x, tau)

    def break_window(self) -> None:
        """The samples stop being consecutive (a state was lost): the estimator and the guide start a new window."""
        if self.estimator is not None:
            self.estimator.break_window()
        if self.guide is not None:
            self.guide.break_window()

    def _for_world(self, t: float) -> Design | None:
        """Design for the world as identified, when the estimate allows it and the identified body's path reaches the
        target: the path through the design's α on that body, at v_cmd = the target (the model now is the world),
        the integral's history dropped.

        Where the identified body's path does not reach the target (a low-drag world: its natural oscillations swim
        slower than the target, while the model's law, whose gait is not the world's natural oscillation, still
        reaches it), :attr:`priority` decides: "speed" keeps the model's design and its integral action; "shape"
        designs for the world all the same, at the path's end (its fastest natural oscillation, or its slowest),
        which the loop then holds and reports out of reach: the gait is the world's own natural oscillation, the
        speed what that oscillation swims."""
        if self.estimator is None:
            return None
        estimate = self.estimator.estimate()
        body = designable_body(estimate, self.model, self.path.body)
        if body is None or (self._unusable is not None and body_change(self._unusable, body) <= REDESIGN_CHANGE):
            return None
        p, d = self.path, self.design
        try:
            path = design_path(body, p.alpha0, d.eta, d.method, p.kappa_range, p.alpha_range, p.k_c_motor)
            v, beyond = path.clamp(self.target)
            if beyond and self.priority == "speed":
                raise FliptailError(f"the target {self.target:g} m/s is beyond the identified body's design path")
            design = path.design(v)
        except FliptailError:
            # no design path on that body, or none that reaches the target (in a low-drag world the model's law,
            # whose gait is not the world's natural oscillation, can swim faster than any natural oscillation of the
            # world): the loop goes on with the body it has
            self._unusable = body
            return None
        self.path, self.identified, self.design = path, estimate, design
        self.home, self.learned, self.home_start = path, [], None
        self.v_cmd = float(design.oscillation.v_o)
        self.saturated = beyond  # "" where the path reaches the target; else its end, held ("shape")
        self.last_error, self.gain_now, self.last_measure, self.best_seen = math.nan, self.gain, (math.nan, math.nan), None
        self.climb.clear()
        self.best_at_base = None
        self.updates += 1
        self._schedule(t, True)
        return design

    def _update(self, t: float) -> Design | None:
        tt = np.fromiter(self._t, float)
        vv = np.fromiter(self._v, float)
        if self.finder is not None:
            action = self.finder.tick(t, tt, vv, self.target * (1.0 - ON_TARGET))
            if action[0] == "wait" and self.guide is not None and self.finder.may_look:
                action = self._look_again(t)
            return self._act(t, *action)
        if (redesigned := self._for_world(t)) is not None:
            return redesigned
        T = self.period
        tc = ripple_crossings(tt, vv, T)
        if tc.size >= 5:  # two gait periods (four ripple cycles) against each other: is the gait periodic yet?
            last, before = period_mean(tt, vv, tc[-3], tc[-1]), period_mean(tt, vv, tc[-5], tc[-3])
            # a breakdown is judged on the period up to now (a whole period's mean holds no ripple): the last whole
            # ripple cycle can end most of a period ago, and a fall seen a period late is a retreat too late
            now = period_mean(tt, vv, t - T, t) if tt[0] <= t - T + 1e-9 else last
            falling = self._breaking_down(now, self.last_measure[1])  # not a transient: measure it now
            if abs(last - before) > STEADY_TOLERANCE * abs(last) and self.postponed < MAX_POSTPONE and not falling:
                self.postponed += 1  # not yet: measure one more period
                self._at(t, t + T)
                return None
        self.postponed = 0
        since = tc[tc >= min(self.measure_from, t - T) - 1e-12]
        if since.size < 2:
            since = tc[-2:]  # the window holds less than a whole cycle: the last whole one
        self.measured = (period_mean(tt, vv, float(since[0]), float(since[-1])) if since.size >= 2
                         else period_mean(tt, vv, t - T, t))
        self.updates += 1
        raised = self._raised_amplitude()
        if self.best_seen is None or self.measured > self.best_seen[1]:
            self.best_seen = (self.design, self.measured)
        if not raised and (self.best_at_base is None or self.measured > self.best_at_base[1]):
            self.best_at_base = (self.design, self.measured)
        prev, self.last_measure = self.last_measure, (self.v_cmd, self.measured)
        short = self.measured < self.target * (1.0 - ON_TARGET)
        rise = self.v_cmd / prev[0] - 1.0
        fell = self.measured < prev[1] * (1.0 - (AMPLITUDE_PEAK_DROP if raised else PEAK_DROP))
        # on the amplitude knob any rise of v_cmd counts (a gain halved by overshoots moves α by a few hundredths of a
        # radian, and a rise under ON_TARGET that brought a fall is still a step past the peak)
        past_peak = (rise > 0.0 if raised else rise > ON_TARGET) and fell and self.measured < self.target * (1.0 - PEAK_DROP)
        if short and past_peak:  # the world's speed falls where the model's rises: search for the world's best
            return self._start_search(t, self._prepare_search(t, raised))
        self.climb.append((self.v_cmd, self.measured))
        if raised and self._on_plateau():  # the world's speed stays flat where the model's rises: search as well, when
            self.climb.clear()  # the guide knows where (else climb on and look again PLATEAU_UPDATES later)
            if (search := self._prepare_search(t, raised, fell=False))[2] is not None:
                return self._start_search(t, search)
        error = self.target - self.measured
        last, before, large = self.last_error, self.error_before, LARGE_ERROR * self.target
        flipped = not math.isnan(last) and error * last < 0.0
        # three large errors in a row, not all of one sign: the loop swinging past the target and back by itself
        swinging = all(abs(e) > large for e in (error, last, before)) and (flipped or last * before < 0.0)
        if swinging or (flipped and abs(error) <= large):
            self.gain_now = max(self.gain_now * GAIN_DOWN, self.gain * GAIN_FLOOR)
        elif abs(error) > large:
            self.gain_now = self.gain  # a changed world (or target), not an overshoot: the gain set
        elif not math.isnan(self.last_error):
            self.gain_now = min(self.gain_now * GAIN_UP, self.gain)
        self.error_before, self.last_error = last, error
        step = self.gain_now * error
        limit = MAX_STEP * self.v_cmd
        return self._move(*self._amplitude_limited(self.v_cmd + min(max(step, -limit), limit)), t=t)

    def _amplitude_limited(self, v_new: float) -> tuple[float, tuple[float, Design] | None]:
        """``v_new``, or less where its design's amplitude would exceed the design in force's by more than
        MAX_ALPHA_STEP: the design speed of the fast segment at that larger amplitude; with (the clamped speed, its
        design) when the design was made on the way, for :meth:`_move` to put in force. The design speed grows with α
        along the fast segment (α_0 to the fastest design's), so the design at ``v_new`` is within the step exactly
        when ``v_new`` is at most the speed at the larger amplitude: the design is made first (it is needed anyway),
        and that speed is solved for only when the step is exceeded (a solve as costly as a design, which every update
        on the amplitude knob made before)."""
        v = self.path.clamp(v_new)[0]
        alpha = self.design.alpha + MAX_ALPHA_STEP
        if v <= self.v_cmd or v <= self.path.high_knee.speed or alpha >= self.path.high.alpha:
            return v_new, None
        design = self.path.design(v, self.design)
        if design.alpha <= alpha:
            return v_new, (v, design)
        try:
            cap = self.path.high_speed_at(alpha, near=v)
        except ConfigError:
            return v_new, (v, design)
        return (v_new, (v, design)) if v <= cap else (max(self.v_cmd, cap), None)

    def _move(self, v_new: float, made: tuple[float, Design] | None = None, *, t: float) -> Design | None:
        """Put the path's design at ``v_new`` (clamped) in force, when it differs from v_cmd; ``made``: (a speed, its
        design) already made, used when the speed is the clamped ``v_new``."""
        v_new, self.saturated = self.path.clamp(v_new)
        moved = None
        if v_new != self.v_cmd:
            self.design = made[1] if made is not None and made[0] == v_new else self.path.design(v_new, self.design)
            self.v_cmd = v_new
            moved = self.design
        self._schedule(t, moved is not None)
        return moved

    def _breaking_down(self, speed: float, before: float) -> bool:
        """Whether ``speed`` is a gait breaking down: more than BREAKDOWN_FALL under ``before`` (the last measurement),
        with the design in force above the path's base amplitude. That is where on the exact body a gait breaks down
        (the joints' swing grows over a few periods, then the body coils); on the stiffness knob a fall of the speed
        is the slow settling of a redesign."""
        return self._raised_amplitude() and speed < before * (1.0 - BREAKDOWN_FALL)

    def _fallen_from(self) -> tuple[Design, float] | None:
        """The fastest design measured while tracking and its speed, when the speed measured last is more than
        PEAK_DROP under it (at the path's end, a gait that broke down there: its speed is not what the world swims at
        best); else None."""
        best = self.best_seen
        return best if best is not None and self.measured < best[1] * (1.0 - PEAK_DROP) else None

    def _on_plateau(self) -> bool:
        """Whether the last PLATEAU_UPDATES updates climbed a plateau (:data:`PLATEAU_SLOPE`): all short of the target
        by more than ON_TARGET, v_cmd up by more than ON_TARGET, the measured speed up by less than PLATEAU_SLOPE of
        v_cmd's rise."""
        if len(self.climb) <= PLATEAU_UPDATES:
            return False
        (v0, s0), (v1, s1) = self.climb[0], self.climb[-1]
        short = all(m < self.target * (1.0 - ON_TARGET) for _, m in self.climb)
        return short and v1 > v0 * (1.0 + ON_TARGET) and s1 - s0 < PLATEAU_SLOPE * (v1 - v0)

    def _raised_amplitude(self) -> bool:
        """Whether the design in force is on the amplitude knob: its α above the path's base α0."""
        return self.design.alpha > self.path.alpha0 * (1.0 + 1e-9)

    def _prepare_search(self, t: float, raised: bool, fell: bool = True) -> tuple[Design, BestFinder, Guess | None]:
        """The search for the world's best that the loop would start now, and the guide's guess for it (None without
        a guide, or when it has none), the loop's own state unchanged (the guide keeps what it said, which the loop's
        state reports as ``guide``): (its start, its finder, the guess).

        The target is beyond the world's speed along the path: the search starts from the fastest design measured
        (:class:`~fliptail_control.theory.best_search.BestFinder`), or, on the amplitude knob, from the fastest design
        measured at the path's base amplitude α_0 (on the stiffness knob; the base design at κ_max when none was).
        There the speed that fell may be a gait breaking down, and the fastest design measured is often where it
        began, the one measured before it too (it grows over several periods: a retreat of one step is still inside
        it). The search swims its scouts (:func:`~fliptail_control.theory.best_search.scouts`: soft to stiff designs
        at 1.5 α_0) after the start, before its compass. ``fell``: the speed fell at the design in force (not so on a
        plateau, :meth:`_on_plateau`), which bounds the amplitudes the search tries."""
        assert self.best_seen is not None
        start = self.best_seen[0]
        if raised:
            start = self.best_at_base[0] if self.best_at_base is not None else self.path.design(self.path.high_knee.speed)
        # amplitudes beyond the model's fastest design (at κ_max) swim slower on the model too, and settle slowest
        alphas = (self.path.alpha_range[0], max(self.path.alpha0, self.path.high.alpha))
        # on a plateau nothing fell, and the fastest design measured swims as measured: it competes with the guess and
        # the start (a guess slower than it is not the world's best). Not so where the speed fell: on the amplitude knob
        # the fastest design measured can be a gait breaking down (default exact map at 180 s, Monte Carlo 417: the path
        # swam 0.274 m/s at κ_eff 10, α 1.47 rad and fell past it; as a rival of the twin's guess, 0.260 at α 1.25, it
        # became the best, broke down when held, and the next search held 0.213)
        known = [Probe(*self.best_seen)] if not fell and self.best_seen[0] is not start else []
        finder = BestFinder(self.path.body, start, self.path.kappa_range, alphas, t,
                            scouts(self.path.kappa_range, self.path.alpha0), self.learned, known)
        if fell:  # the design whose speed fell: not tried again, nor anything as stiff at its amplitude or above
            finder.search.bound_amplitude(self.design.alpha, self.design.kappa_eff)
        guess = (self.guide.guess(self.home.body, start, *self._guide_ranges(), finder.search.allowed)
                 if self.guide is not None else None)
        return start, finder, guess

    @property
    def _peak_ceiling(self) -> float:
        """The speed under which a guide's guess, predicted and confirmed, is held as the world's fastest gait even
        when it swims at the target (:attr:`~fliptail_control.theory.best_search.BestFinder.at_peak`): the target's
        on-target band's top, the first guess's and a later guess's alike."""
        return self.target * (1.0 + ON_TARGET)

    def _start_search(self, t: float, search: tuple[Design, BestFinder, Guess | None]) -> Design | None:
        """Start the search :meth:`_prepare_search` made: its first design in force (the guide's guess, when it has
        one)."""
        start, self.finder, guess = search
        self.mode, self.saturated = "search", "high"
        if self.path is self.home:
            self.home_start = start
        self.climb.clear()
        if guess is not None:  # a world whose fastest gait swims at the target holds it there
            self.finder.first(guess, t, self._peak_ceiling)
        return self._put(self.finder.current, t)

    def _look_again(self, t: float) -> tuple[str, Design | None]:
        """Holding the fastest gait found, under the target: the guide's guess from the held gait, among its neighbours
        and the designs the search's amplitude bounds left out (a band where the gait breaks down can have periodic
        gaits above it; the guess is swum only when the guide saw it swim steadily, and held only when the world
        confirms it: :meth:`~fliptail_control.theory.best_search.BestFinder.look_again`,
        :data:`~fliptail_control.theory.best_search.LOOKS`)."""
        assert self.finder is not None and self.guide is not None
        if self.finder.held_speed >= self.target * (1.0 - ON_TARGET):
            return "wait", None
        search = self.finder.search
        return self.finder.look_again(self.guide.guess(self.home.body, search.best.design, *self._guide_ranges(),
                                                       search.allowed, near=True, beyond=search.in_ranges), t,
                                      self._peak_ceiling)

    def _guide_ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The knobs' ranges a guide looks over: the home path's κ_eff range, α up to the amplitude of its fastest design
        (the search's limit; the same for every search, and for every loop started with the same settings)."""
        h = self.home
        return h.kappa_range, (h.alpha_range[0], max(h.alpha0, h.high.alpha))

    def _put(self, design: Design, t: float) -> Design | None:
        """Put a design of the search in force (its design speed becomes v_cmd) until the finder's next measurement."""
        assert self.finder is not None
        moved = None if design is self.design else design
        self.design, self.v_cmd = design, float(design.oscillation.v_o)
        self.updates += 1
        self.measure_from = min(self.finder.window_from, t)
        self._at(t, self.finder.due)
        return moved

    def _act(self, t: float, action: str, design: Design | None) -> Design | None:
        """Carry out what the finder answered."""
        assert self.finder is not None
        self.mode = self.finder.mode
        if not math.isnan(self.finder.measured):
            self.measured = self.finder.measured
        if action == "retrack":
            return self._retrack(t, self.finder.why)
        if action == "move":
            assert design is not None
            return self._put(design, t)
        self.measure_from = min(self.finder.window_from, t)
        self._at(t, self.finder.due)
        return None

    def _retrack(self, t: float, why: str = "target") -> Design | None:
        """Back to integral action (``why``: the finder's reason, or "target" for a new target). The search's amplitude
        bounds are kept for the next search, unless the world changed. A probe at the target, a new target, a changed
        world: on the design path through the design in force (its α the new base). A held gait that broke down: on the
        home path (:attr:`home`) from where its search started (the design in force is the one that broke down, and a
        path through it made the next search start there: in one thin exact world, μ_n 0.5 ×, the next search went
        softer at that α, 2.35 rad, and left the envelope at κ_eff 0.5)."""
        if self.finder is not None:
            self.learned = [] if why == "changed" else list(self.finder.search.bounds)
        self.mode, self.finder, self.saturated = "track", None, ""
        self.last_error, self.gain_now = math.nan, self.gain
        self.climb.clear()
        if why == "breakdown":
            self.path = self.home
            v = self.path.clamp(float(self.home_start.oscillation.v_o) if self.home_start is not None
                                else self.path.high_knee.speed)[0]
            self.best_seen = self.best_at_base = None
            self.last_measure = (math.nan, math.nan)  # the speed that fell was the broken gait's
            self.design, self.v_cmd = self.path.design(v, self.home_start), v
            self.updates += 1
            self._schedule(t, True)
            return self.design
        d, p = self.design, self.path
        alphas = (min(p.alpha_range[0], d.alpha), max(p.alpha_range[1], d.alpha))
        self.path = design_path(p.body, d.alpha, d.eta, d.method, p.kappa_range, alphas, p.k_c_motor)
        self.v_cmd = self.path.clamp(float(d.oscillation.v_o))[0]
        self.best_seen = self.best_at_base = (d, self.measured) if not math.isnan(self.measured) else None  # d's α: α_0
        self.last_measure = (self.v_cmd, self.measured)
        self._schedule(t, False)
        return None

    def set_target(self, target: float) -> Design | None:
        """A new target: v_cmd moves by the same amount at once (the integral's correction is kept)."""
        target = positive("target speed", target, "m/s", ConfigError)
        if self.mode != "track":
            self._retrack(self.last_t if not math.isnan(self.last_t) else 0.0)
        shift = target - self.target
        self.target = target
        self.last_error = math.nan  # a new set point: a sign change of the error is no overshoot
        self.last_measure = (math.nan, math.nan)  # nor is the speed's fall toward a lower one a breakdown
        self.climb.clear()  # nor a rise of v_cmd toward it part of a climb
        self.gain_now = self.gain
        t = self.last_t if not math.isnan(self.last_t) else 0.0
        return self._move(self.v_cmd + shift, t=t)

    def state(self, enabled: bool = True) -> SpeedLoopState:
        """What the loop says of itself (the designer's latched message carries it)."""
        err = 100 * (self.measured / self.target - 1) if not math.isnan(self.measured) else math.nan
        on = (not math.isnan(err)) and abs(err) < 100 * ON_TARGET
        if self.mode == "hold" and self.finder is not None and self.finder.held_speed < self.target:
            # a held gait is the world's fastest found (also at the guide's peak, BestFinder.at_peak): when it swims
            # under the target, no fixed gait reaches it, and the loop says so however close it is
            on = False
        search = self.finder.search if self.finder is not None else None
        fallen = self._fallen_from()
        best = search.best if search is not None and search.best.speed is not None else None
        if self.mode == "search" and best is not None and search is not None:
            msg = (f"the target {self.target:.4g} m/s is out of reach along the design path: searching for this world's "
                   f"fastest gait (best so far {best.speed:.4g} m/s at κ_eff {best.design.kappa_eff:.3g}, "
                   f"α {best.design.alpha:.3g} rad; {len(search.probes)} probes)")
        elif self.mode == "search":  # its first probe (the twin's guess, or the start) not measured yet
            msg = (f"the target {self.target:.4g} m/s is out of reach along the design path: searching for this world's "
                   f"fastest gait (swimming its first probe, κ_eff {self.design.kappa_eff:.3g}, α {self.design.alpha:.3g} "
                   f"rad)")
        elif self.mode == "hold" and best is not None and on:
            msg = (f"on target at this world's fastest gait (κ_eff {best.design.kappa_eff:.3g}, α {best.design.alpha:.3g} "
                   f"rad, the twin's guess): measured {self.measured:.4g} m/s ({err:+.2f} %)")
        elif self.mode == "hold" and best is not None and search is not None:
            held = self.finder.held_speed if self.finder is not None else best.speed
            msg = (f"out of reach: this world swims at most {held:.4g} m/s; holding the fastest gait found "
                   f"(κ_eff {best.design.kappa_eff:.3g}, α {best.design.alpha:.3g} rad, after {len(search.probes)} "
                   f"probes)")
        elif self.saturated == "high" and not on and fallen is not None:
            b = fallen[0]
            msg = (f"out of reach: this world swam at most {fallen[1]:.4g} m/s along the design path (κ_eff "
                   f"{b.kappa_eff:.3g}, α {b.alpha:.3g} rad); at its fastest design (κ_eff {self.path.high.kappa_eff:.3g}, "
                   f"α {self.path.high.alpha:.3g} rad), which it holds, it swims {self.measured:.4g} m/s now")
        elif self.saturated == "high" and not on:
            msg = (f"out of reach: this world swims at most {self.measured:.4g} m/s along the design path; holding its "
                   f"fastest design (κ_eff {self.path.high.kappa_eff:.3g}, α {self.path.high.alpha:.3g} rad)")
        elif self.saturated == "low" and not on:
            msg = (f"the target {self.target:.4g} m/s is out of reach: the slowest design (κ_eff {self.path.low.kappa_eff:g}, "
                   f"α {self.path.low.alpha:g} rad) swims at {self.measured:.4g} m/s")
        elif math.isnan(err):
            msg = "measuring the first period"
        else:
            msg = f"{'on target' if on else 'converging'}: measured {self.measured:.4g} m/s ({err:+.2f} %)"
        d = self.design
        knob = "stiffness" if self.path.low_knee.speed <= self.v_cmd <= self.path.high_knee.speed else "amplitude"
        if self.mode != "track":
            knob = "both"
        reachable = None
        if self.saturated and not on:
            reachable = self.finder.held_speed if self.mode == "hold" and self.finder is not None else (
                best.speed if best is not None else self.measured)
            if self.mode == "track" and fallen is not None:
                reachable = fallen[1]  # the design held at the path's end swims slower than one measured before
        return {
            "enabled": enabled, "target_speed": self.target, "v_cmd": self.v_cmd, "measured_speed": self.measured,
            "error_pct": err, "updates": self.updates, "on_target": on, "saturated": self.saturated,
            "reachable_speed": reachable, "message": msg, "mode": self.mode,
            "designed_for": "model" if self.identified is None else "identified",
            "guide": self.guide.said() if self.guide is not None else "",
            "next_update": self.next_update, "gain": self.gain_now, "knob": knob, "kappa_eff": d.kappa_eff, "alpha": d.alpha,
        }
