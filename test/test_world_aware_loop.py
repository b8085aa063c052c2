"""The speed loop that knows its world (issue 18): it designs for the world as identified, finds the world's fastest
gait when the target is out of reach, and follows a world that changes during the run.

Expected numbers come from the worlds themselves (their parameters, and the steady speeds of fixed designs that
``fliptail reach`` measures without any loop), or from a function whose optimum is known in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fliptail_control.analysis.steady_state import steady_profile, whole_cycle_mean
from fliptail_control.offline.closed_loop import random_initial_state, simulate
from fliptail_control.offline.robustness import world_of
from fliptail_control.theory.best_search import BOUND_MIN, MEASURE, RACE, BestFinder, CompassSearch, scouts
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.identification import PARAMETERS, WorldEstimator
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_control.theory.world_design import IDENTIFY_HORIZON, in_ranges
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.worlds import changed_world, make_plant

MODEL = FliptailParameters()


@pytest.fixture(scope="module")
def nominal():
    return design_amplitude(MODEL, 0.3)


def _identifying_loop(d, target=0.3):
    return SpeedLoop.from_design(d, target, estimator=WorldEstimator(d.body, horizon=IDENTIFY_HORIZON))


def test_the_compass_search_climbs_to_a_known_optimum(nominal):
    """On speeds given by a function with its maximum at κ_eff = 4, α = 1.8 rad, the search ends within its last
    steps of the maximum (the designs are real natural oscillations; only their speeds are synthetic). In κ_eff the
    landscape is flat (0.002 m/s per unit²): a last step of 0.95 there moves the speed by less than IMPROVEMENT
    (0.5 %), so κ_eff is held to one unit and the speed to 1.5 %."""
    def speed(d):
        return 0.23 - 0.002 * (d.kappa_eff - 4.0) ** 2 - 0.05 * (d.alpha - 1.8) ** 2

    search = CompassSearch(MODEL, nominal, (0.5, 10.0), (0.1, 3.0))
    probes = 0
    while (probe := search.next_probe()) is not None:
        search.measured(speed(probe))
        probes += 1
    best = search.best.design
    assert abs(best.kappa_eff - 4.0) <= 1.0 and abs(best.alpha - 1.8) <= 0.18, (best.kappa_eff, best.alpha)
    assert search.best.speed >= 0.985 * 0.23 and probes <= 40


def test_a_start_measured_high_once_is_swum_again_before_the_search_narrows(nominal):
    """Speeds that rise with α (true speed 0.1 + 0.05 α), and the start's first measurement 15 % high (a wandering
    gait measured once): every neighbour of the start then looks slower. The search swims the start again, takes the
    mean of its two measurements, and the neighbour at a larger α, now faster, becomes the best: the search climbs."""
    a0 = nominal.alpha
    measured_start = []

    def speed(d):
        true = 0.1 + 0.05 * d.alpha
        if d is nominal:
            measured_start.append(true)
            return true * (1.15 if len(measured_start) == 1 else 1.0)
        return true

    search = CompassSearch(MODEL, nominal, (0.5, 10.0), (0.1, 3.0))
    while (probe := search.next_probe()) is not None:
        search.measured(speed(probe))
    assert len(measured_start) == 2  # the start, swum twice
    assert search.best.design.alpha > a0 + 0.5, search.best.design.alpha


def test_a_best_swum_again_competes_with_every_design_measured_not_only_its_round(nominal):
    """The start's first measurement is far too high (0.30 against a true 0.10: a gait that breaks down when swum
    again), a scout swims 0.21, and every neighbour of the start swims 0.12. When the start is swum again, the mean of
    its two measurements (0.20) is under the scout's speed, which was measured before the compass's round: the scout
    becomes the best, and the search ends at the scouts' peak, not at a neighbour of the start (the fault of the
    default exact map's grid cell 8 at 180 s: 0.187 held where `fliptail reach` finds 0.218)."""
    kr = (0.5, 10.0)
    scouted = scouts(kr, nominal.alpha)
    peak = scouted[0]  # the softest scout
    starts = []

    def speed(d):
        if d is nominal:
            starts.append(d)
            return 0.30 if len(starts) == 1 else 0.10
        if abs(d.kappa_eff - peak[0]) < 1e-9 and abs(d.alpha - peak[1]) < 1e-9:
            return 0.21
        near_peak = math.hypot((d.kappa_eff - peak[0]) / 10.0, (d.alpha - peak[1]) / 3.0) < 0.25
        return 0.20 if near_peak else 0.12

    search = CompassSearch(MODEL, nominal, kr, (0.1, 3.0), scouted)
    while (probe := search.next_probe()) is not None:
        search.measured(speed(probe))
    assert len(starts) == 2
    assert search.best.speed == pytest.approx(0.21)
    assert search.best.design.kappa_eff == pytest.approx(peak[0]) and search.best.design.alpha == pytest.approx(peak[1])


def test_a_design_known_before_the_search_competes_with_the_guess_and_the_start(nominal):
    """A design the loop measured at 0.25 m/s while it tracked (``known``): a guide's guess that swims as its guide
    predicted (0.22) but slower than that is not held; the start (0.20) is measured next, and the known design is the
    best the compass goes on from. Its neighbours are all slower, so the search ends there. Without ``known`` the
    guess is held at once."""
    from fliptail_control.theory.best_search import Probe
    from fliptail_control.theory.design import design_at_stiffness

    known = design_at_stiffness(MODEL, 9.0, 1.4)
    guess = design_at_stiffness(MODEL, 6.0, 1.2)

    def speed(d):
        return {id(guess): 0.22, id(nominal): 0.20, id(known): 0.25}.get(id(d), 0.15)

    ends = []
    for told in ([], [Probe(known, 0.25)]):
        search = CompassSearch(MODEL, nominal, (0.5, 10.0), (0.1, 3.0), known=told)
        search.first(guess, 0.22)
        swum = []
        while (probe := search.next_probe()) is not None:
            swum.append(probe)
            search.measured(speed(probe))
        ends.append((search.best, swum))
    (held, swum_alone), (best, swum) = ends
    assert swum_alone == [guess] and held.design is guess
    assert swum[:2] == [guess, nominal] and len(swum) > 2
    assert best.design is known and best.speed == pytest.approx(0.25)


def _periods_to_measure(finder, level):
    """Tick ``finder`` at its due times with a head speed constant over each period of the probe in force (``level(k)``
    in its k-th measured period, the settling period at level(0)) until the probe's measurement is complete; returns
    how many periods it took."""
    probes, k = len(finder.search.probes), 0
    while len(finder.search.probes) == probes:
        t, T, w = finder.due, finder.current.oscillation.period, finder.window_from
        tt = np.linspace(w - T, t, 400 * (k + 2) + 1)
        vv = np.array([level(max(0, min(k, int((x - w) // T)))) for x in tt])
        finder.tick(t, tt, vv, 1.0)
        k += 1
    return k


def test_a_probe_far_behind_the_best_is_left_after_two_periods(nominal):
    """A probe that wanders (its one-period means differ by 2-5 %, more than STEADY) is measured to MEASURE periods
    when it swims near the best, and after two when both are more than RACE under it: it cannot become the best."""
    kr = (0.5, 10.0)
    finder = BestFinder(MODEL, nominal, kr, (0.1, 3.0), 0.0, scouts(kr, nominal.alpha))
    best = 0.25
    assert _periods_to_measure(finder, lambda k: best) == 2  # the start, steady
    far = (1.0 - RACE) * best
    assert _periods_to_measure(finder, lambda k: far * (0.95 if k % 2 else 0.99)) == 2
    assert finder.search.probes[-1].speed < far
    near = (1.0 - 0.5 * RACE) * best
    assert _periods_to_measure(finder, lambda k: near * (1.0 if k % 2 else 1.02)) == MEASURE
    assert finder.search.best.speed == best and finder.mode == "search"


def test_a_bound_amplitude_is_never_probed(nominal):
    """After a gait broke down at α_b, no probe reaches α_b, whatever the speeds say: on a landscape that rises with α
    without end, every probe stays under the bound, and the search still climbs in κ_eff."""
    search = CompassSearch(MODEL, nominal, (0.5, 10.0), (0.1, 3.0))
    bound = 1.5
    search.bound_amplitude(bound)
    alphas = []
    while (probe := search.next_probe()) is not None:
        alphas.append(probe.alpha)
        search.measured(0.1 + 0.1 * probe.alpha + 0.001 * probe.kappa_eff)
    assert alphas and max(alphas) < bound, alphas
    assert search.best.design.kappa_eff > nominal.kappa_eff


def test_an_amplitude_bound_holds_at_its_stiffness_and_stiffer_only(nominal):
    """A gait fell at (κ_b, α_b) = (the start's κ_eff, 1.5 rad): on a landscape that rises with α and as the body
    softens, no probe at κ_eff ≥ κ_b reaches α_b, and the search climbs past α_b on softer bodies."""
    search = CompassSearch(MODEL, nominal, (0.5, 10.0), (0.1, 3.0))
    k_b, bound = nominal.kappa_eff, 1.5
    search.bound_amplitude(bound, k_b)
    probes = []
    while (probe := search.next_probe()) is not None:
        probes.append((probe.kappa_eff, probe.alpha))
        search.measured(0.1 + 0.1 * probe.alpha - 0.005 * probe.kappa_eff)
    assert all(a < bound for k, a in probes if k >= k_b - 1e-9), probes
    assert search.best.design.alpha > bound and search.best.design.kappa_eff < k_b, probes


def test_the_scouts_find_a_peak_a_compass_around_the_start_does_not(nominal):
    """Speeds with a local peak at the start (every step from it is slower) and a higher one at κ_eff 4.3, α 1.76 rad
    (soft and large, where the exact body's slow worlds swim fastest): the compass alone ends at the start; with the
    scouts it ends at the higher peak."""
    k0, a0 = nominal.kappa_eff, nominal.alpha

    def speed(d):
        near = 0.20 - 0.02 * ((d.kappa_eff - k0) / 1.9) ** 2 - 0.02 * ((d.alpha - a0) / 0.35) ** 2
        far = 0.24 - 0.05 * ((d.kappa_eff - 4.3) ** 2 + ((d.alpha - 1.76) / 0.2) ** 2)
        return max(near, far)

    ends = []
    for scouted in ((), scouts((0.5, 10.0), a0)):
        search = CompassSearch(MODEL, nominal, (0.5, 10.0), (0.1, 3.0), scouted)
        while (probe := search.next_probe()) is not None:
            search.measured(speed(probe))
        ends.append(search.best)
    assert ends[0].design.kappa_eff == pytest.approx(k0) and ends[0].design.alpha == pytest.approx(a0)
    assert ends[1].speed == pytest.approx(0.24, abs=0.002)
    assert abs(ends[1].design.kappa_eff - 4.3) < 1.0 and abs(ends[1].design.alpha - 1.76) < 0.2, ends[1].design


def test_the_integral_action_raises_the_amplitude_by_at_most_one_step_per_update(nominal):
    """A world far slower than the target (the head swims half the design speed less 0.05 m/s: 0.1 m/s at the nominal
    design, 0.157 at the path's end; half the model's slope, so no plateau, PLATEAU_SLOPE): the integral action climbs
    the path's amplitude knob, by no more than MAX_ALPHA_STEP per update, up to the path's fast end."""
    from fliptail_control.theory.speed_loop import MAX_ALPHA_STEP

    loop = SpeedLoop.from_design(nominal, 0.3, alpha_max=3.0)
    alphas = [nominal.alpha]
    for k in range(int(120.0 / 0.005)):
        design = loop.observe(k * 0.005, 0.5 * loop.design.oscillation.v_o - 0.05)
        if design is not None:
            alphas.append(design.alpha)
    steps = np.diff(alphas)
    assert steps.max() <= MAX_ALPHA_STEP + 1e-9, steps
    assert alphas[-1] >= nominal.alpha + 5 * MAX_ALPHA_STEP, alphas  # the knob was climbed, in many steps
    assert loop.saturated == "high" or alphas[-1] == pytest.approx(loop.path.high.alpha), alphas


def test_a_fall_on_the_amplitude_knob_retreats_to_the_fastest_design_at_the_base_amplitude(nominal):
    """A world short of the target whose gait breaks down above an amplitude. At the path's base amplitude α_0 (the
    stiffness knob) the head swims 0.2 − 0.0005 (κ_eff − 8)² m/s, so the fastest design measured there is not the base
    design at κ_max; above α_0 it swims 0.2 + 0.05 (α − α_0) until the loop commands α above α_0 + 0.25 rad, then
    its speed falls by 10 % a period. At the next update the loop searches from the fastest design it measured at α_0
    (not from the fastest measured, where the breakdown began, nor from κ_max), and never tries the amplitude that
    fell."""
    loop = SpeedLoop.from_design(nominal, 0.3, alpha_max=3.0)
    a0, dt = loop.path.alpha0, 0.005

    def at_base(d):
        return d.alpha <= a0 * (1 + 1e-9)

    def speed(d, t, broke_at):
        if at_base(d):
            return 0.2 - 0.0005 * (d.kappa_eff - 8.0) ** 2
        if broke_at is None:
            return 0.2 + 0.05 * (d.alpha - a0)
        return 0.2 * max(0.1, 1.0 - 0.1 * (t - broke_at) / loop.period)

    base_designs = [nominal]
    broke_at, fallen, fallen_kappa, after = None, None, math.nan, None
    for k in range(int(60.0 / dt)):
        t = k * dt
        design = loop.observe(t, speed(loop.design, t, broke_at))
        if design is None:
            continue
        if broke_at is not None:
            after = design
            break
        if at_base(design):
            base_designs.append(design)
        elif design.alpha > a0 + 0.25:
            broke_at, fallen, fallen_kappa = t, design.alpha, design.kappa_eff
    assert fallen is not None and after is not None and loop.mode == "search"
    fastest = max(base_designs, key=lambda d: speed(d, 0.0, None))
    assert len(base_designs) >= 2 and fastest.kappa_eff < loop.path.high_knee.kappa_eff - 0.5  # the case at hand
    assert after is fastest
    # the amplitude whose speed fell is not tried again at its stiffness, nor stiffer
    assert loop.finder is not None
    search = loop.finder.search
    assert [k for k, _ in search.bounds] == [fallen_kappa] and search.bounds[0][1] < fallen
    assert not search.allowed(fallen_kappa, fallen) and not search.allowed(min(10.0, fallen_kappa + 1.0), fallen)


def test_a_held_gait_that_breaks_down_returns_to_the_home_path_and_the_next_search_remembers(nominal):
    """The world of the test above (the speed falls 10 % a period once α passes α_0 + 0.25 rad; any probe up there
    breaks down), with a search landscape below it, 0.2 − 0.0005 (κ_eff − 8)² + 0.04 (α − α_0), and a held gait that
    breaks down 10 s into its hold. The loop leaves the broken gait for the design its search started from, on the
    path it began on (not a path through the broken gait's amplitude), and its next search starts with every bound
    the first learnt, and one at the broken gait's stiffness under its amplitude."""
    loop = SpeedLoop.from_design(nominal, 0.3, alpha_max=3.0)
    home, a0, dt = loop.path, loop.path.alpha0, 0.005
    cliff = a0 + 0.25

    def level(d):
        return 0.2 - 0.0005 * (d.kappa_eff - 8.0) ** 2 + 0.04 * min(d.alpha - a0, 0.25)

    since, held_at, broken, first, after, second = 0.0, None, None, None, None, None
    for k in range(int(400.0 / dt)):
        t = k * dt
        d = loop.design
        falling = d.alpha > cliff or (broken is None and held_at is not None and t > held_at + 10.0)
        v = level(d) * max(0.1, 1.0 - 0.1 * (t - since) / loop.period) if falling else level(d)
        new = loop.observe(t, v)
        if new is not None:
            since = t
        if loop.mode == "search" and first is None:
            first = loop.finder
        if loop.mode == "hold" and held_at is None:
            held_at = t
        if held_at is not None and broken is None and loop.mode == "track":
            broken, after = t, new
            held = first.search.best.design
            learned = list(first.search.bounds)
        if broken is not None and loop.mode == "search":
            second = loop.finder
            break
    assert first is not None and held_at is not None and broken is not None and after is not None, (held_at, broken)
    assert loop.path is home and after.alpha == pytest.approx(a0)  # the home path's stiffness knob, not α of the gait
    assert after is not held and after.kappa_eff == pytest.approx(first.search.probes[0].design.kappa_eff)
    assert second is not None
    assert learned[-1] == (held.kappa_eff, pytest.approx(held.alpha - BOUND_MIN))
    assert second.search.bounds[: len(learned)] == learned
    assert not second.search.allowed(held.kappa_eff, held.alpha)


def test_a_gait_that_breaks_at_the_paths_end_is_not_reported_as_the_worlds_best(nominal):
    """A slow world whose speed rises with the loop's v_cmd to the path's end (0.1 + 0.5 (v_cmd − 0.3) m/s, half the
    model's slope: no plateau; never falling while the loop climbs), where, held, the gait breaks 10 s after the loop got there and swims
    backwards (MuJoCo's planar head: 0.1267, 0.1241, then −0.018 m/s, until the loop reported "at most −0.1039 m/s").
    The loop holds the end; its report names the fastest speed it measured and the speed now, not the broken gait's
    speed as what the world swims at most."""
    loop = SpeedLoop.from_design(nominal, 0.3, alpha_max=3.0)
    end, dt = loop.path.high, 0.005
    reached = None
    for k in range(int(90.0 / dt)):
        t = k * dt
        d = loop.design
        if d.alpha >= end.alpha * (1 - 1e-9) and reached is None:
            reached = t
        broken = reached is not None and t > reached + 10.0
        loop.observe(t, -0.1 if broken else 0.1 + 0.5 * (d.oscillation.v_o - 0.3))
    assert reached is not None and loop.mode == "track" and loop.saturated == "high"
    best = 0.1 + 0.5 * (end.speed - 0.3)
    state = loop.state()
    assert state["measured_speed"] == pytest.approx(-0.1)
    assert state["reachable_speed"] == pytest.approx(best, rel=1e-3)
    assert f"swam at most {best:.4g} m/s" in state["message"] and "it swims -0.1 m/s now" in state["message"]


@pytest.mark.parametrize("factors, seed", [
    ({"mu_n": 0.915, "mu_t": 2.489, "kappa": 0.706, "m_o": 0.919}, 62),
    ({"mu_n": 1.313, "mu_t": 2.738, "kappa": 1.064, "m_o": 1.138}, 26),
    ({"mu_n": 0.75, "mu_t": 1.0, "kappa": 1.0, "m_o": 1.0}, 7),
    ({"mu_n": 1.358, "mu_t": 1.371, "kappa": 0.776, "m_o": 1.211}, 348),  # left it at 12.5 s before (α 1.37 -> 1.78 in one update)
    ({"mu_n": 1.415, "mu_t": 2.255, "kappa": 0.864, "m_o": 1.263}, 238),  # left it at 13.2 s before
    # leaves it (29.3 s) when a rise of v_cmd under ON_TARGET on the amplitude knob cannot be a step past the peak
    ({"mu_n": 1.398, "mu_t": 2.882, "kappa": 1.062, "m_o": 1.009}, 208),
    # leaves it (16.8 s) when the breakdown is judged on the last whole ripple cycle, not the period up to now
    ({"mu_n": 1.397, "mu_t": 1.75, "kappa": 0.724, "m_o": 1.127}, 156),
])
def test_exact_draggy_worlds_where_the_gait_broke_down_stay_in_the_envelope(nominal, factors, seed):
    """Worlds of the exact-body robustness map where the loop used to leave the envelope (its speed fell as the
    amplitude rose, and the gait coiled within a few periods): 60 s with the loop on stay inside it, and the loop
    ends out of reach or on target."""
    loop = SpeedLoop.from_design(nominal, 0.3, alpha_max=3.0)
    simulate(make_plant(world_of(MODEL, factors), "nonlinear"), nominal.law(), random_initial_state(5, seed), 60.0,
             0.005, 0.005, speed_loop=loop)  # a DivergenceError here fails the test
    st = loop.state()
    assert st["on_target"] or st["saturated"] == "high", st


def test_a_thin_exact_world_whose_held_gait_breaks_down_stays_in_the_envelope(nominal):
    """The thin world of the exact map's grid (μ_n 0.5 ×, the rest nominal, seed 4): the held gait (κ_eff 4.3, α 2.35
    rad) breaks down at 85 s. Tracking again on a path through that amplitude, the next search went softer at α 2.35
    and left the envelope at 110.4 s (κ_eff 0.5); back on the home path with the first search's bounds it stays in
    for 120 s (0 of the map's 500 worlds leave it at 180 s)."""
    loop = SpeedLoop.from_design(nominal, 0.3, alpha_max=3.0)
    simulate(make_plant(world_of(MODEL, {"mu_n": 0.5, "mu_t": 1.0, "kappa": 1.0, "m_o": 1.0}), "nonlinear"),
             nominal.law(), random_initial_state(5, 4), 120.0, 0.005, 0.005, speed_loop=loop)  # DivergenceError fails it
    assert loop.state()["saturated"] == "high"
    assert loop.learned and any(k == pytest.approx(4.3, abs=0.01) for k, _ in loop.finder.search.bounds)


@pytest.mark.parametrize("factors, seed", [
    ({"mu_n": 0.618, "mu_t": 0.668, "kappa": 1.245, "m_o": 1.169}, 492),
    ({"mu_n": 0.535, "mu_t": 2.229, "kappa": 1.174, "m_o": 1.279}, 423),
])
def test_thin_exact_worlds_stay_in_the_envelope_when_the_command_is_limited_whole(nominal, factors, seed):
    """Thin-water worlds of the exact-body map (μ_n 0.5-0.65 ×) where law (12) asks for more than the motors give
    while the loop moves: clipped joint by joint (the simulator's saturation alone) the torque turns and the gait
    coils out of the envelope; scaled down whole to the same limit (the controller's command_limit) the loop stays
    inside for 60 s and ends on target or out of reach."""
    from fliptail_sim.validation import DivergenceError

    plant = make_plant(world_of(MODEL, factors), "nonlinear")
    x0 = random_initial_state(5, seed)
    clipped = SpeedLoop.from_design(nominal, 0.3, alpha_max=3.0)
    with pytest.raises(DivergenceError):
        simulate(plant, nominal.law(), x0, 60.0, 0.005, 0.005, speed_loop=clipped, command_limit=math.inf)
    loop = SpeedLoop.from_design(nominal, 0.3, alpha_max=3.0)
    tr = simulate(plant, nominal.law(), x0, 60.0, 0.005, 0.005, speed_loop=loop)  # a DivergenceError fails the test
    peak = np.abs(tr.tau).max(axis=1)
    assert peak.max() == pytest.approx(0.5, rel=1e-12)  # the limit was reached, never passed
    st = loop.state()
    assert st["on_target"] or st["saturated"] == "high", st


@pytest.mark.parametrize("factors", [{"mu_n": 1.5, "mu_t": 3.0, "kappa": 0.7, "m_o": 1.3},
                                     {"mu_n": 1.3, "kappa": 0.7}, {"mu_t": 0.0, "m_o": 0.7}])
def test_in_a_bilinear_world_the_loop_designs_for_the_world_and_the_shape_is_the_designs(nominal, factors):
    world = world_of(MODEL, factors)
    loop = _identifying_loop(nominal)
    tr = simulate(make_plant(world), nominal.law(), random_initial_state(5, 0), 60.0, 0.005, 0.005, speed_loop=loop)
    st = loop.state()
    assert st["designed_for"] == "identified" and st["on_target"], st["message"]
    assert loop.identified is not None
    for name in PARAMETERS:  # the design is for the world itself (its parameters, not the model's)
        true = getattr(world, name)
        assert loop.design.body.__getattribute__(name) == pytest.approx(true, rel=0.01, abs=0.003 * world.mu_n)
    osc = loop.design.oscillation
    prof = steady_profile(tr.t, tr.theta, osc.omega, 10, osc.amplitudes, osc.phases)
    assert np.abs(prof.amplitude_error_pct).max() <= 5.0 and np.abs(prof.phase_error_deg).max() <= 5.0
    assert whole_cycle_mean(tr.t, tr.v, 2 * math.pi / prof.omega, 10) == pytest.approx(0.3, rel=5e-3)
    # little integral action: the design speed is within 1 % of the target (the zero-order hold's share)
    assert loop.v_cmd == pytest.approx(0.3, rel=0.01)


def test_the_identification_ranges_are_the_gain_checks():
    assert in_ranges(MODEL, MODEL) is None
    assert in_ranges(changed_world(MODEL, {"mu_n": 0.3, "kappa": 7.0}), MODEL) is None
    why = in_ranges(changed_world(MODEL, {"kappa": 40.0}), MODEL)
    assert why is not None and "kappa = 40" in why and "1.25…20" in why
    assert "geometry" in (in_ranges(FliptailParameters(n=4), MODEL) or "")


@pytest.fixture(scope="module")
def slow_exact_world(slow_exact_reach):
    """The issue's slow exact world and its ground truth: the fastest fixed design of ``fliptail reach``."""
    best = slow_exact_reach.best
    assert best is not None
    return slow_exact_reach.world, best.speed


def test_in_the_slow_exact_world_the_loop_finds_the_worlds_best_and_says_so(nominal, slow_exact_world):
    """The loop that used to leave the envelope at t = 22 s (integral action past the speed's peak) ends inside it,
    out of reach, holding a gait within 5 % of the world's fastest fixed design. 180 s: the search swims its start
    again before it narrows (a start measured high once ended it at 91 % of the best), and holds by about 150 s."""
    world, best = slow_exact_world
    loop = SpeedLoop.from_design(nominal, 0.3)
    tr = simulate(make_plant(world, "nonlinear"), nominal.law(), random_initial_state(5, 0), 180.0, 0.005, 0.005,
                  speed_loop=loop)  # a DivergenceError here fails the test
    assert np.abs(tr.tau).max() == pytest.approx(0.5, rel=1e-12)  # law (12) asked for more: the command was limited
    st = loop.state()
    assert st["mode"] == "hold" and st["saturated"] == "high" and not st["on_target"]
    assert "out of reach: this world swims at most" in st["message"]
    final = whole_cycle_mean(tr.t, tr.v, loop.period, 10)
    assert final >= 0.95 * best, (final, best)
    assert st["reachable_speed"] == pytest.approx(final, rel=0.05)


def test_a_world_that_changes_is_followed(nominal):
    """μ_n × 0.6 at t = 60 s (the issue's scenario): the one-period average is back within 1 % of the target within
    15 periods, and the estimate is within 3 % of the new μ_n within 20 s."""
    new = changed_world(MODEL, {"mu_n": 0.6 * MODEL.mu_n})
    loop = _identifying_loop(nominal)
    estimates = []
    original = loop.estimator.estimate

    def watched():
        e = original()
        if e is not None:
            estimates.append((loop.last_t, e.values["mu_n"]))
        return e

    loop.estimator.estimate = watched
    tr = simulate(make_plant(MODEL), nominal.law(), random_initial_state(5, 0), 110.0, 0.005, 0.005, speed_loop=loop,
                  worlds=[(60.0, make_plant(new))])
    T = loop.period
    back = next((e.t for e in tr.loop if e.t > 60.0 and abs(e.measured / 0.3 - 1) < 0.01), math.inf)
    assert back - 60.0 <= 15 * T, back
    after = [t for t, mu in estimates if t > 60.0 and abs(mu / new.mu_n - 1) <= 0.03]
    assert after and after[0] - 60.0 <= 20.0
    # and stays there: every measurement of the last 20 s (whole ripple cycles of the gait) within 1 %
    late = [e.measured for e in tr.loop if e.t >= 90.0]
    assert late and all(abs(m / 0.3 - 1) < 0.01 for m in late), late


def test_a_search_says_it_searches_before_its_first_probe_is_measured():
    """Between a search's start and its first measurement the loop's state says it is searching and what it swims,
    not that it holds the path's fastest design (which it said before, at the end of a 120 s run of the exact map's
    Monte Carlo world 23, in a new search's first seconds)."""
    loop = SpeedLoop.from_design(design_amplitude(MODEL, 0.3), 0.3)
    loop.best_seen = (loop.design, 0.25)
    loop.measured, loop.saturated = 0.25, "high"
    loop._start_search(10.0, loop._prepare_search(10.0, raised=False))
    st = loop.state()
    d = loop.design
    assert st["mode"] == "search" and not st["on_target"], st
    assert st["message"] == ("the target 0.3 m/s is out of reach along the design path: searching for this world's fastest "
                             f"gait (swimming its first probe, κ_eff {d.kappa_eff:.3g}, α {d.alpha:.3g} rad)"), st["message"]


def test_where_the_identified_path_falls_short_the_priority_chooses_speed_or_shape(nominal):
    """A low-drag bilinear world (μ_n × 0.6): no natural oscillation of the identified body reaches 0.3 m/s (its design
    path ends at 0.25 m/s), while the model's law still does, with a gait that is not the world's natural oscillation.
    Priority "speed" (the default) keeps the model's design and holds the target; "shape" designs for the world all
    the same: its fastest natural oscillation (the path's end on the world's own body, predicted by the consistency
    condition of the true world), which the body swims with the design's shape, reported out of reach at that
    speed."""
    from fliptail_control.theory.design_path import design_path

    world = world_of(MODEL, {"mu_n": 0.6})
    x0 = random_initial_state(5, 0)
    fast = SpeedLoop.from_design(nominal, 0.3, estimator=WorldEstimator(nominal.body, horizon=IDENTIFY_HORIZON))
    tr = simulate(make_plant(world), nominal.law(), x0, 60.0, 0.005, 0.005, speed_loop=fast)
    st = fast.state()
    assert st["designed_for"] == "model" and st["on_target"] and fast.unreachable is not None, st["message"]
    assert whole_cycle_mean(tr.t, tr.v, fast.period, 10) == pytest.approx(0.3, rel=5e-3)

    loop = SpeedLoop.from_design(nominal, 0.3, estimator=WorldEstimator(nominal.body, horizon=IDENTIFY_HORIZON),
                                 priority="shape")
    tr = simulate(make_plant(world), nominal.law(), x0, 60.0, 0.005, 0.005, speed_loop=loop)
    st = loop.state()
    assert st["designed_for"] == "identified" and st["saturated"] == "high" and not st["on_target"], st["message"]
    assert st["message"].startswith("out of reach: this world swims at most"), st["message"]
    own = design_path(world, nominal.alpha, nominal.eta, nominal.method, loop.path.kappa_range, loop.path.alpha_range,
                      nominal.k_c_motor).high  # the world's own fastest natural oscillation on the path
    assert loop.design.oscillation.v_o == pytest.approx(own.speed, rel=0.01)
    osc = loop.design.oscillation
    prof = steady_profile(tr.t, tr.theta, osc.omega, 10, osc.amplitudes, osc.phases)
    assert np.abs(prof.amplitude_error_pct).max() <= 5.0 and np.abs(prof.phase_error_deg).max() <= 5.0
    swum = whole_cycle_mean(tr.t, tr.v, 2 * math.pi / prof.omega, 10)
    assert swum == pytest.approx(own.speed, rel=0.01) and swum < 0.29  # the zero-order hold's share of 1 %
    assert st["reachable_speed"] == pytest.approx(swum, rel=0.01)


def test_an_identification_priority_is_speed_or_shape_and_needs_the_identification(nominal):
    from fliptail_control.app.simulate import simulate_design
    from fliptail_control.offline.robustness import MapSettings
    from fliptail_sim.validation import ConfigError

    with pytest.raises(ConfigError, match="identification priority must be one of 'speed', 'shape', got 'gait'"):
        SpeedLoop.from_design(nominal, 0.3, priority="gait")
    with pytest.raises(ConfigError, match="--identify-priority is the identification's: give --identify too"):
        MapSettings(identify_priority="shape")
    with pytest.raises(ConfigError, match="--identify-priority"):
        MapSettings(identify=True, identify_priority="fast")
    with pytest.raises(ConfigError, match="--identify-priority is the identification's: give --identify too"):
        simulate_design(nominal, None, "bilinear", 1.0, 200.0, 0.005, 0, True, identify_priority="shape")


def test_up_hands_the_priority_to_the_designer_and_its_offline_reference():
    """``fliptail up --identify --identify-priority shape``: the designer's read-only identify_priority, and the same
    setting in what the offline reference is run with (lockstep = offline); refused without --identify."""
    from fliptail_control.app.up_plan import UpOptions, make_plan
    from fliptail_sim.validation import ConfigError

    plan = make_plan(UpOptions(speed_loop=True, identify=True, identify_priority="shape"), {"ROS_DOMAIN_ID": "0"})
    assert plan.designer_over["identify_priority"] == "shape" and plan.settings["identify_priority"] == "shape"
    plain = make_plan(UpOptions(speed_loop=True, identify=True), {"ROS_DOMAIN_ID": "0"})
    assert "identify_priority" not in plain.designer_over
    with pytest.raises(ConfigError, match="give --identify too"):
        make_plan(UpOptions(speed_loop=True, identify_priority="shape"), {"ROS_DOMAIN_ID": "0"})
    with pytest.raises(ConfigError, match="--identify-priority"):
        make_plan(UpOptions(speed_loop=True, identify=True, identify_priority="both"), {"ROS_DOMAIN_ID": "0"})
