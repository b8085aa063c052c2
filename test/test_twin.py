"""The world's twin (issue 18, item 3): the exact body identified online (theory/exact_identification.py), simulated
under the grid's fixed designs (offline/twin.py), guides the speed loop's search for the world's fastest gait.

Expected numbers come from the worlds themselves (their parameters; ``fliptail reach``'s fastest fixed design, which
runs no loop and no twin), or from synthetic speeds whose optimum is given.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import noisy_streams

from fliptail_control.analysis.steady_state import whole_cycle_mean
from fliptail_control.offline.closed_loop import random_initial_state, simulate
from fliptail_control.offline.twin import TWIN_RESIDUAL, Twin
from fliptail_control.theory.best_search import GUESS_TRUST, CompassSearch, scouts
from fliptail_control.theory.design import design_amplitude, design_at_stiffness
from fliptail_control.theory.exact_identification import ExactWorldEstimator
from fliptail_control.theory.identification import PARAMETERS
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail

MODEL = FliptailParameters()
DESIGN = design_amplitude(MODEL, 0.3)
FACTORS = [{"mu_n": 0.5}, {"mu_n": 1.5}, {"mu_t": 0.0}, {"mu_t": 3.0}, {"kappa": 0.7}, {"kappa": 1.3}, {"m_o": 0.7},
           {"m_o": 1.3}, {"mu_n": 0.5, "m_o": 0.7}, {"mu_t": 3.0, "kappa": 1.3}]


def world(factors: dict[str, float]) -> FliptailParameters:
    return FliptailParameters(**{k: getattr(MODEL, k) * factors.get(k, 1.0) for k in PARAMETERS})


def swim(plant, duration: float = 30.0):
    """The nominal design's law (12) on the plant at 200 Hz from the seed-0 state."""
    return simulate(plant, DESIGN.law(), random_initial_state(MODEL.n, 0), duration, 0.005, 0.005)


def identify(tr, since: float = 20.0, noise: bool = False):
    th, dth, v = noisy_streams(tr) if noise else (tr.theta, tr.dtheta, tr.v)
    sel = tr.t >= since - 1e-9
    est = ExactWorldEstimator(MODEL, horizon=tr.t[-1] - since + 1.0)
    est.observe_block(tr.t[sel], th[sel], dth[sel], v[sel], tr.tau[sel])
    return est.estimate()


@pytest.mark.parametrize("factors", FACTORS, ids=lambda f: ",".join(f"{k}x{v:g}" for k, v in f.items()))
def test_the_exact_body_is_identified_to_its_own_parameters_in_10_s(factors):
    """On the exact body Lagrange's equations are the world's: 10 s of entrained swimming give each parameter to
    0.1 % (μ_t, which may be 0, to 0.1 % of μ_n), the fit to the trapezoid rule's error. The bilinear estimator
    fits the same data to 10-24 % with effective parameters (test_identification.py)."""
    truth = world(factors)
    e = identify(swim(NonlinearFliptail(truth)))
    assert e is not None and e.residual < 1e-3, e
    for k in PARAMETERS:
        want, got = getattr(truth, k), e.values[k]
        assert abs(got - want) <= 1e-3 * (truth.mu_n if k == "mu_t" else want), (k, got, want)


def test_with_noisy_sensors_the_estimate_is_within_10_percent_and_the_twin_stays_silent():
    """σ = 0.5° on the angles and 2 % on the rates: every parameter within 10 % (the issue's noise target), but the
    noise leaves a residual of about 10 %, over TWIN_RESIDUAL, so the twin does not simulate a world it knows this
    loosely; the loop's search then measures as without it."""
    truth = world({"mu_n": 0.5})
    tr = swim(NonlinearFliptail(truth), 40.0)
    e = identify(tr, 20.0, noise=True)
    assert e is not None and e.residual > TWIN_RESIDUAL
    for k in PARAMETERS:
        assert e.values[k] == pytest.approx(getattr(truth, k), rel=0.10), k


def test_on_a_bilinear_world_the_exact_body_does_not_fit_and_the_twin_has_no_guess():
    tr = swim(BilinearPlant(MODEL.model()))
    twin = Twin(MODEL, 0.005)
    twin.sample_block(tr.t, np.column_stack((tr.theta, tr.dtheta, tr.v)), tr.tau)
    assert twin.guess(MODEL, DESIGN, (0.5, 10.0), (1.0, 2.5), lambda k, a: True) is None
    assert "the exact body fits this world to" in twin.why and "more than 1 %" in twin.why
    assert twin.said().startswith("no guess:")


def _synthetic(nominal, speed, guess, predicted):
    search = CompassSearch(MODEL, nominal, (0.5, 10.0), (0.1, 3.0), scouts((0.5, 10.0), nominal.alpha))
    search.first(guess, predicted)
    swum = []
    while (probe := search.next_probe()) is not None:
        swum.append(probe)
        search.measured(speed(probe))
    return search, swum


def test_a_guess_that_swims_as_predicted_ends_the_search_at_once():
    guess = design_at_stiffness(MODEL, 4.5, 1.9)

    def speed(d):  # the guess is the optimum of these speeds
        return 0.23 - 0.002 * (d.kappa_eff - 4.5) ** 2 - 0.05 * (d.alpha - 1.9) ** 2

    search, swum = _synthetic(DESIGN, speed, guess, 0.23 * (1 + 0.5 * GUESS_TRUST))
    assert swum == [guess] and search.done and search.best.design is guess and search.best.speed == 0.23


def test_a_guess_that_swims_slower_than_predicted_is_one_more_design_measured():
    """The guess swims 10 % under its prediction: the start is measured next, then the scouts (the world did not swim as
    the guide said), and the compass goes on from the fastest (here the guess, near the optimum at κ_eff 4, α 1.8 rad)
    to the optimum."""
    guess = design_at_stiffness(MODEL, 4.5, 1.9)

    def speed(d):
        return 0.23 - 0.002 * (d.kappa_eff - 4.0) ** 2 - 0.05 * (d.alpha - 1.8) ** 2

    search, swum = _synthetic(DESIGN, speed, guess, speed(guess) / 0.9)
    assert swum[0] is guess and swum[1] is DESIGN
    scouted = np.array([(d.kappa_eff, d.alpha) for d in swum[2:5]])
    assert np.allclose(scouted, scouts((0.5, 10.0), DESIGN.alpha))
    assert search.best.speed >= 0.985 * 0.23 and abs(search.best.design.kappa_eff - 4.0) <= 1.0


def test_a_later_look_swims_the_grid_designs_the_bounds_left_out_only_when_asked(monkeypatch):
    """:meth:`Twin.guess` with ``near``: the eight neighbours of the held design that ``allowed`` lets through; with
    ``beyond``, also the grid's designs ``beyond`` lets through and ``allowed`` does not (CompassSearch.in_ranges
    against its amplitude bounds), and none twice."""
    tr = swim(NonlinearFliptail(world({"mu_n": 0.5})), 12.0)
    twin = Twin(MODEL, 0.005)
    twin.sample_block(tr.t, np.column_stack((tr.theta, tr.dtheta, tr.v)), tr.tau)
    search = CompassSearch(MODEL, DESIGN, (0.5, 10.0), (0.1, 2.0))
    search.best = type(search.best)(DESIGN, 0.2)
    search.bound_amplitude(1.6, 8.0)  # nothing at κ_eff ≥ 8 above about 1.46 rad
    ranges = ((0.5, 10.0), (0.1, 2.0))
    assert not search.allowed(10.0, 2.0) and search.in_ranges(10.0, 2.0) and not search.in_ranges(10.0, 2.1)
    swum: list[list[tuple[float, float]]] = []
    real = Twin._swim

    def recorded(self, plant, x0, designs):
        swum.append([(d.kappa_eff, d.alpha) for d in designs])
        return real(self, plant, x0, designs)

    monkeypatch.setattr(Twin, "_swim", recorded)
    twin.guess(MODEL, DESIGN, *ranges, search.allowed, near=True)
    near = swum[0]
    assert 1 <= len(near) <= 8 and all(search.allowed(k, a) for k, a in near)
    swum.clear()
    twin.guess(MODEL, DESIGN, *ranges, search.allowed, near=True, beyond=search.in_ranges)
    first = swum[0]
    grid = [(d.kappa_eff, d.alpha) for d in twin.prepare(MODEL, DESIGN, *ranges)]
    left_out = [(k, a) for k, a in grid if not search.allowed(k, a)]
    assert left_out and all(k >= 8.0 - 1e-9 for k, _ in left_out)
    assert first == near + left_out


def test_in_the_slow_exact_world_the_twin_guided_loop_holds_the_worlds_best_after_one_probe(slow_exact_reach):
    """The issue's slow exact world (μ_n 0.25): the loop finds the speed's peak along its path, the twin identifies
    the world from the last 10 s and simulates the grid, and its guess swims as predicted: held from about 10 s on,
    after one probe, within 5 % of ``fliptail reach``'s fastest fixed design (the measured search alone holds by
    about 150 s, test_world_aware_loop.py)."""
    best = slow_exact_reach.best
    assert best is not None
    twin = Twin(MODEL, 0.005)
    loop = SpeedLoop.from_design(DESIGN, 0.3, guide=twin)
    tr = simulate(NonlinearFliptail(slow_exact_reach.world), DESIGN.law(), random_initial_state(MODEL.n, 0), 60.0,
                  0.005, 0.005, speed_loop=loop)  # a DivergenceError here fails the test
    st = loop.state()
    assert st["mode"] == "hold" and "out of reach: this world swims at most" in st["message"], st["message"]
    assert loop.finder is not None and len(loop.finder.search.probes) == 1
    assert twin.last is not None and st["guide"].startswith("the twin's fastest design")
    for k in PARAMETERS:  # the twin's world is the world
        assert twin.last.world.values[k] == pytest.approx(getattr(slow_exact_reach.world, k), rel=1e-3, abs=1e-4)
    final = whole_cycle_mean(tr.t, tr.v, loop.period, 10)
    assert final >= 0.95 * best.speed, (final, best.speed)
    assert final >= (1 - twin.last.tolerance) * twin.last.speed
    held_from = next(e.t for e in tr.loop if e.kappa_eff == loop.design.kappa_eff and e.alpha == loop.design.alpha)
    assert held_from < 20.0, held_from


def test_a_confirmed_guess_at_the_target_is_held_there(nominal_design=DESIGN):
    """A world whose fastest gait swims at the target (the twin predicts 0.298 m/s for a 0.3 m/s target, and the
    world swims it at 0.3003): the search ends at the guess, and the loop holds it on target instead of tracking again
    on a path whose speed falls as v_cmd rises (one thin exact world went round that cycle twice in 60 s). Swum more
    than 1 % above the target (0.3035 m/s), it is not at the target: integral action takes over. Swum under the
    target (0.2975 m/s, within 1 % of it), it is held, and the loop reports the target out of reach at that speed:
    no gait the world has shown swims at the target (the default exact map at --seed 1 ended Monte Carlo world 118
    there, 1.13 % short over its last 10 periods, while the loop said "on target")."""
    from fliptail_control.theory.best_search import BestFinder

    guess = design_at_stiffness(MODEL, 7.4, 2.4)

    class Said:
        design, speed, settle, tolerance, steady = guess, 0.298, 0.0, GUESS_TRUST, True

    def finder(ceiling: float, swum: float = 0.3003) -> tuple[BestFinder, str]:
        f = BestFinder(MODEL, nominal_design, (0.5, 10.0), (0.1, 3.0), 0.0)
        f.first(Said(), 0.0, ceiling)
        T = guess.oscillation.period
        tt = np.linspace(0.0, 30 * T, 3001)
        vv = np.full_like(tt, swum)
        action = "wait"
        while action == "wait":
            action, _ = f.tick(f.due, tt, vv, 0.3 * 0.99)
        return f, action

    held, action = finder(0.3 * 1.01)
    assert action == "move" and held.mode == "hold" and held.search.best.design is guess
    tracked, action = finder(-np.inf)  # without the ceiling, a probe at the target hands back to integral action
    assert action == "retrack" and tracked.why == "reached"
    above, action = finder(0.3 * 1.01, 0.3035)
    assert action == "retrack" and above.why == "reached"

    loop = SpeedLoop.from_design(nominal_design, 0.3)
    for swum, on_target in ((0.3003, True), (0.2975, False)):
        f, action = finder(0.3 * 1.01, swum)
        assert action == "move" and f.mode == "hold" and f.at_peak
        loop.finder, loop.mode, loop.saturated, loop.measured = f, "hold", "high", f.measured
        st = loop.state()
        assert st["on_target"] is on_target, st["message"]
        if on_target:
            assert st["message"].startswith("on target at this world's fastest gait") and st["reachable_speed"] is None
        else:
            assert st["message"].startswith("out of reach: this world swims at most 0.2975 m/s"), st["message"]
            assert st["reachable_speed"] == pytest.approx(0.2975)


def test_a_gait_is_periodic_in_the_twin_only_when_every_start_swims_it_alike():
    """:func:`twin._together`: the starts' mean speed; periodic only when each start is and their speeds agree to
    TWIN_WANDER; the spread is the larger of a start's own and the starts' disagreement."""
    from fliptail_control.offline.twin import TWIN_WANDER, Steady, _together

    calm = [Steady(0.20, 3.0, True, 0.01), Steady(0.201, 5.0, True, 0.004), Steady(0.199, 4.0, True, 0.006)]
    st = _together(calm)
    assert st is not None and st.periodic and st.speed == pytest.approx(0.2) and st.settle == 5.0
    assert st.spread == pytest.approx(0.01)
    apart = 1.5 * TWIN_WANDER  # each start periodic, but they disagree (grid cell 0's chaotic gait below)
    chaotic = [Steady(0.2, 3.0, True, 0.01), Steady(0.2 * (1 - apart), 3.0, True, 0.01), Steady(0.2, 3.0, True, 0.01)]
    st = _together(chaotic)
    assert st is not None and not st.periodic
    assert st.spread == pytest.approx(0.2 * apart / st.speed)
    assert _together([calm[0], None]) is None  # a start that does not swim (it diverged)


EXACT_MAP = {  # worlds of the default exact map (`fliptail robustness --model nonlinear`), their factors on the model
    "grid cell 0": {"mu_n": 0.5, "kappa": 0.7},
    "Monte Carlo 417": {"mu_n": 1.4520073955698587, "mu_t": 2.9538449299489566, "kappa": 1.0615845798608157,
                        "m_o": 1.2447028567041571},
    "Monte Carlo 37": {"mu_n": 0.9153840373712246, "mu_t": 2.489411955834308, "kappa": 0.7059727364843751,
                       "m_o": 0.9190276946549624},
}


@pytest.mark.parametrize("name", EXACT_MAP)
def test_the_twin_guided_loop_ends_within_5_percent_of_the_worlds_best_in_60_s(name):
    """Two out-of-reach worlds of the default exact map that the twin used to send astray, against ``fliptail
    reach``'s fastest fixed design in each (no loop, no twin; κ_eff 1-10, α 0.6-3 rad):

    - grid cell 0: the twin's fastest design (κ_eff 4.19, α 2.01 rad) swam periodically at 0.247 m/s from its one start,
      and the world, started the same way, wandered and fell to 0.14. The gait is chaotic: started one or two control
      periods later, the twin swims it at 0.18-0.21 with its periods spread 30-115 %. Each of the fastest designs is
      now swum from three starts (TWIN_VERIFY, TWIN_LATER). The run was still searching at 60 s, at 0.936 × the best.
    - Monte Carlo 417: the guess made where the path's gait fell holds κ_eff 9.47, α 1.25 rad at 0.259 m/s (0.944 ×).
      From that gait, held, κ_eff 10, α 1.36 swims 0.274. Holding, the loop asks the twin again (LOOKS).
    - Monte Carlo 37: at κ_eff 10 the world swims periodically up to α 1.5 rad (0.278 m/s), wanders between 1.6 and
      2.4 rad (one-period means from -0.06 to 0.24), and swims periodically again from 2.5 rad (0.287-0.304). The path
      fell into that band, and the search's amplitude bound left out everything above it at κ_eff 10: the loop held
      κ_eff 10, α 1.36 at 0.273 (0.896 ×). A later look now swims, in the twin, the grid's designs the bounds left out
      too; κ_eff 10, α 2.55 swims steadily there, and the world confirms it.
    """
    from fliptail_control.offline.reach import ReachSettings, reach_map
    from fliptail_control.offline.robustness import world_of
    from fliptail_control.theory.design import DEFAULT_ALPHA_MAX

    w = world_of(MODEL, EXACT_MAP[name])
    # every amplitude up to the designer's alpha_max, 0.2 rad apart (``fliptail reach``'s own grid stops at 1.8 rad)
    best = reach_map(MODEL, w, ReachSettings(model="nonlinear", alpha_range=(0.6, DEFAULT_ALPHA_MAX), grid=(10, 13))).best
    assert best is not None
    twin = Twin(MODEL, 0.005)
    loop = SpeedLoop.from_design(DESIGN, 0.3, guide=twin)
    tr = simulate(NonlinearFliptail(w), DESIGN.law(), random_initial_state(MODEL.n, 0), 60.0, 0.005, 0.005,
                  speed_loop=loop)  # a DivergenceError here fails the test
    st = loop.state()
    assert st["mode"] == "hold" and "out of reach: this world swims at most" in st["message"], st["message"]
    final = whole_cycle_mean(tr.t, tr.v, loop.period, 10)
    assert final >= 0.95 * best.speed, (final, best.speed, st["message"])


def test_holding_its_best_the_search_swims_a_later_guess_and_keeps_the_faster():
    """BestFinder.look_again and CompassSearch.again on synthetic speeds: a later guess predicted faster than the held
    speed by more than IMPROVEMENT is swum; confirmed (within its tolerance of the prediction) and faster, it is held;
    swum slower than predicted, the best so far is held again; predicted no faster, nothing is swum. At most LOOKS."""
    from fliptail_control.theory.best_search import IMPROVEMENT, LOOKS, BestFinder

    held = design_at_stiffness(MODEL, 9.5, 1.25)
    later = design_at_stiffness(MODEL, 10.0, 1.36)

    class Later:
        design, settle, tolerance = later, 0.0, GUESS_TRUST

        def __init__(self, speed: float, steady: bool = True) -> None:
            self.speed, self.steady = speed, steady

    def holding() -> BestFinder:
        f = BestFinder(MODEL, held, (0.5, 10.0), (0.1, 3.0), 0.0)
        f.search.done, f.search.pending = True, None
        f.search.best = type(f.search.best)(held, 0.259)
        f.mode, f.held_speed, f.measured = "hold", 0.259, 0.259
        return f

    def measure(f: BestFinder, v: float) -> str:
        T = f.current.oscillation.period
        tt = np.linspace(0.0, 60 * T, 6001)
        action = "wait"
        while action == "wait":
            action, _ = f.tick(f.due, tt, np.full_like(tt, v), 0.297)
        return action

    f = holding()
    assert f.may_look and f.look_again(Later(0.274), 0.0) == ("move", later) and f.mode == "search"
    assert measure(f, 0.2741) == "move" and f.mode == "hold" and f.search.best.design is later
    assert f.held_speed == pytest.approx(0.2741)
    f = holding()
    f.look_again(Later(0.274), 0.0)
    assert measure(f, 0.274 * (1 - 2 * GUESS_TRUST)) == "move" and f.search.best.design is held and f.current is held
    f = holding()
    assert f.look_again(Later(0.259 * (1 + 0.5 * IMPROVEMENT)), 0.0) == ("wait", None) and f.mode == "hold"
    f = holding()  # a later guess the guide did not see swim steadily: the confirmed held gait stays
    assert f.look_again(Later(0.274, steady=False), 0.0) == ("wait", None) and f.mode == "hold"
    f.looks = LOOKS
    assert not f.may_look

    # a later guess the world confirms at the target (0.2741 ≥ the 0.297 that counts as reached here): predicted under
    # the ceiling (the target + 1 %), it is the world's fastest gait and held there; with no ceiling the loop tracks
    # again from it (and on the exact body integral action pushes it past the speed's peak: Monte Carlo 34, --seed 1)
    for ceiling, action, mode in ((0.275, "move", "hold"), (-np.inf, "retrack", "search")):
        f = holding()
        f.look_again(Later(0.274), 0.0, ceiling)
        T = f.current.oscillation.period
        tt = np.linspace(0.0, 60 * T, 6001)
        got = "wait"
        while got == "wait":
            got, _ = f.tick(f.due, tt, np.full_like(tt, 0.2741), 0.27)
        assert (got, f.mode) == (action, mode), (ceiling, got, f.mode)
        assert f.at_peak is (mode == "hold")
