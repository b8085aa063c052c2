"""The outer speed loop (theory/speed_loop.py) and its targets on the offline closed loop (issue 12).

The expected numbers are the issue's requirements: within 0.5 % of the target over the last 10 periods
(0.1 % for the zero-order hold), settled (every gait-period mean within 1 %) no later than 20 periods
after the loop starts or the target steps, overshoot of the gait-period mean ≤ 2 %.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fliptail_control.analysis.steady_state import overshoot_pct, settle_time, whole_cycle_mean, window_mean
from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_amplitude, design_at_stiffness
from fliptail_control.theory.design_path import DesignPath, design_path
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import make_state, random_initial_state
from fliptail_sim.validation import ConfigError

BASE = FliptailParameters()


@pytest.fixture(scope="module")
def nominal():
    d = design_amplitude(BASE, 0.3)
    return d, design_path(BASE, d.alpha, d.eta, d.method, (0.5, 10.0), (0.1, 3.0))


def test_whole_cycles_measure_a_gait_whose_period_is_not_the_designs():
    T = 1.22  # the design's period; the world's gait runs 9 % faster
    omega_world = 1.09 * 2 * math.pi / T
    t = np.arange(0.0, 40.0, 0.005)
    v = 0.274 + 0.03 * np.cos(2 * omega_world * t + 0.7)  # the head speed ripples at twice the gait frequency
    assert whole_cycle_mean(t, v, T, 10) == pytest.approx(0.274, abs=1e-6)
    off = [abs(window_mean(t, v, t_end, T) - 0.274) for t_end in np.arange(20.0, 21.5, 0.1)]
    assert max(off) > 1e-3  # a design-period window would misread it by several tenths of a percent


def test_design_path_is_stiffness_first_then_amplitude(nominal):
    d, path = nominal
    lo, hi = path.bounds
    assert lo < path.low_knee.speed < 0.3 < path.high_knee.speed < hi
    speeds = np.linspace(path.low_knee.speed, hi, 9)
    designs = [path.design(v) for v in speeds]
    for v, dv in zip(speeds, designs, strict=True):
        assert dv.predicted_speed == pytest.approx(v, rel=1e-8)  # every point is consistent (Theorem 3.1)
        assert 0.5 - 1e-6 <= dv.kappa_eff <= 10.0 + 1e-6
    kappas = [x.kappa_eff for x in designs]
    alphas = [x.alpha for x in designs]
    on_stiffness = speeds <= path.high_knee.speed
    assert np.allclose(np.array(alphas)[on_stiffness], d.alpha)  # the stiffness knob at α_0
    assert np.all(np.diff(np.array(kappas)[on_stiffness]) > 0)
    assert np.allclose(np.array(kappas)[~on_stiffness], 10.0)  # then κ saturates and α grows
    assert np.all(np.diff(np.array(alphas)[~on_stiffness]) > 0) and alphas[-1] == pytest.approx(path.high.alpha, rel=1e-6)
    # the fast end is the fastest design at κ_max: a larger or smaller amplitude there is slower
    for a in (path.high.alpha - 0.05, min(path.high.alpha + 0.05, 3.0)):
        assert path._point(10.0, a).speed < path.high.speed
    assert path.design(10.0).predicted_speed == pytest.approx(hi, rel=1e-8)  # clamped to the path


def test_bad_loop_settings_are_refused(nominal):
    d, path = nominal
    for kwargs, why in (({"gain": 0.0}, "gain"), ({"gain": 3.0}, "gain"), ({"update_periods": 0}, "update interval")):
        with pytest.raises(ConfigError, match=why):
            SpeedLoop(path, d, 0.3, **kwargs)
    with pytest.raises(ConfigError, match="alpha range"):
        DesignPath(BASE, 5.0, kappa_range=(0.5, 10.0), alpha_range=(0.1, 3.0))


def _synthetic_run(loop: SpeedLoop, world_gain: float, seconds: float, lag: float = 0.6, t0: float = 0.0):
    """Feed the loop a world whose speed relaxes (time constant ``lag``) to world_gain × v_cmd, with the ripple."""
    s = world_gain * loop.v_cmd
    dt = 0.005
    out = []
    for k in range(round(seconds / dt)):
        t = t0 + k * dt
        s += (world_gain * loop.v_cmd - s) * dt / lag
        v = s * (1 + 0.1 * math.cos(2 * 2 * math.pi / loop.period * t))
        loop.observe(t, v)
        out.append((t, v))
    return np.array(out)


def test_integral_action_reaches_the_target_in_a_slower_world(nominal):
    d, path = nominal
    loop = SpeedLoop(path, d, 0.3)
    run = _synthetic_run(loop, 0.85, 60.0)
    assert whole_cycle_mean(run[:, 0], run[:, 1], loop.period, 5) == pytest.approx(0.3, rel=2e-3)
    assert loop.v_cmd == pytest.approx(0.3 / 0.85, rel=5e-3) and loop.saturated == ""
    assert loop.state()["on_target"]


def test_an_unreachable_target_holds_the_best_design_and_unwinds_at_once(nominal):
    d, path = nominal
    hi = path.bounds[1]
    loop = SpeedLoop(path, d, 0.3)
    _synthetic_run(loop, 0.5, 60.0)  # the fastest design reaches only 0.5 × hi < 0.3 m/s
    st = loop.state()
    assert loop.v_cmd == hi and st["saturated"] == "high" and not st["on_target"]
    assert st["reachable_speed"] == pytest.approx(0.5 * hi, rel=5e-3) and "out of reach" in st["message"]
    # anti-windup: a reachable target moves the design at once, from the bound (nothing to unwind)
    moved = loop.set_target(0.15)
    assert moved is not None and loop.v_cmd == pytest.approx(hi - 0.15, rel=1e-12) and loop.saturated == ""
    run = _synthetic_run(loop, 0.5, 60.0, t0=60.0)
    assert whole_cycle_mean(run[:, 0], run[:, 1], loop.period, 5) == pytest.approx(0.15, rel=3e-3)


def _loop_for(body: FliptailParameters, design, target: float) -> SpeedLoop:
    return SpeedLoop(design_path(body, design.alpha, design.eta, design.method, (0.5, 10.0), (0.1, 3.0)), design, target)


WORLDS = [("mu_n", 0.5), ("mu_n", 0.7), ("mu_n", 1.3), ("mu_n", 1.5), ("mu_t", 0.0), ("mu_t", 3.0),
          ("kappa", 0.7), ("kappa", 1.3), ("m_o", 0.7), ("m_o", 1.3)]


@pytest.mark.parametrize("name,factor", WORLDS)
def test_mismatched_worlds_reach_the_target(nominal, name, factor):
    d, _ = nominal
    world = replace(BASE, **{name: getattr(BASE, name) * factor})
    loop = _loop_for(BASE, d, 0.3)
    tr = simulate(BilinearPlant(world.model()), d.law(), random_initial_state(5, 0), 80.0, 0.005, 0.005, speed_loop=loop)
    avg = whole_cycle_mean(tr.t, tr.v, loop.period, 10)
    if loop.saturated:  # refused as unreachable, with the reachable speed
        assert loop.state()["reachable_speed"] == pytest.approx(avg, rel=0.01)
    else:
        assert avg == pytest.approx(0.3, rel=5e-3), (name, factor, avg)


@pytest.mark.parametrize("alpha", [0.27, 0.53, 1.07, 1.6])
def test_nonlinear_body_table_ii_with_the_loop(alpha):
    body = FliptailParameters(mu_t=0.0)
    d = design_at_stiffness(body, 5.0, alpha)
    target = d.oscillation.v_o  # the bilinear design speed
    osc = d.oscillation
    loop = _loop_for(body, d, target)
    x0 = make_state(osc.profile(0.0), np.real(1j * osc.omega * osc.z), target)  # on the designed orbit: the loop starts at t = 0
    tr = simulate(NonlinearFliptail(body), d.law(), x0, 80.0, 0.005, 0.005, speed_loop=loop)
    assert whole_cycle_mean(tr.t, tr.v, osc.period, 10) == pytest.approx(target, rel=5e-3)
    assert settle_time(tr.t, tr.v, target, osc.period) <= 20 * osc.period


@pytest.mark.parametrize("rate", [200.0, 100.0])
def test_the_zero_order_hold_is_corrected(nominal, rate):
    d, _ = nominal
    loop = _loop_for(BASE, d, 0.3)
    tr = simulate(BilinearPlant(BASE.model()), d.law(), random_initial_state(5, 0), 80.0, 1 / rate, 1 / rate, speed_loop=loop)
    assert whole_cycle_mean(tr.t, tr.v, loop.period, 10) == pytest.approx(0.3, rel=1e-3)


def test_target_steps_settle_without_overshoot(nominal):
    d, _ = nominal
    loop = _loop_for(BASE, d, 0.3)
    steps = [(50.0, 0.20), (100.0, 0.34)]
    tr = simulate(BilinearPlant(BASE.model()), d.law(), random_initial_state(5, 0), 150.0, 0.005, 0.005, speed_loop=loop,
                  targets=steps)
    bounds = [(0.0, 50.0, 0.30, None), (50.0, 100.0, 0.20, 0.30), (100.0, 150.0, 0.34, 0.20)]
    for t0, t1, target, previous in bounds:
        sel = (tr.t >= t0) & (tr.t <= t1)
        T = design_amplitude(BASE, target).oscillation.period  # about the period of the designs near the target
        assert whole_cycle_mean(tr.t[sel], tr.v[sel], T, 10) == pytest.approx(target, rel=5e-3)
        if previous is not None:
            assert settle_time(tr.t[sel], tr.v[sel], target, T) <= 20 * T, target
            assert overshoot_pct(tr.t[sel], tr.v[sel], target, previous, T) <= 2.0


def test_fig8_with_the_loop_offline():
    """Fig. 8's set points (Fig. 7's speeds at κ_eff 3, 5, 1 and α = 1.25) as targets of the loop: each segment within 0.5 %."""
    from fliptail_control.theory.consistency import consistent_speed

    targets = [consistent_speed(BASE.model().with_stiffness_compensation(2.5e-4 * (k - 5.0)), 1.25) for k in (3.0, 5.0, 1.0)]
    d = design_at_stiffness(BASE, 3.0, 1.25)
    loop = _loop_for(BASE, d, targets[0])
    tr = simulate(BilinearPlant(BASE.model()), d.law(), random_initial_state(5, 0), 300.0, 0.01, 0.01, speed_loop=loop,
                  targets=[(100.0, targets[1]), (200.0, targets[2])])
    for k, target in enumerate(targets):
        sel = (tr.t >= 100.0 * k) & (tr.t <= 100.0 * (k + 1))
        T = design_at_stiffness(BASE, (3.0, 5.0, 1.0)[k], 1.25).oscillation.period
        assert whole_cycle_mean(tr.t[sel], tr.v[sel], T, 10) == pytest.approx(target, rel=5e-3), (k, target)


@pytest.mark.parametrize(("factors", "seed"), [({"mu_n": 1.5, "kappa": 0.775}, 73), ({"mu_n": 1.25, "kappa": 0.7}, 54)],
                         ids=["grid73", "grid54"])
def test_a_world_steeper_than_the_model_is_not_driven_round_a_limit_cycle(nominal, factors, seed):
    """Two exact worlds of the default exact map's grid (cells 73 and 54, their seeds) whose speed rises with v_cmd
    several times as steeply as the model's, so the loop's full gain overshoots by about 10 % each way. Each of those
    errors is over LARGE_ERROR, which used to restore the full gain every update: in cell 73 (errors + - + -) v_cmd
    swung between 0.31 and 0.33 m/s and the speed between 0.26 and 0.35 for all of 90 s (-2.2 % at 60 s in the map);
    in cell 54 (+ - - + - -) the speed swung between 0.25 and 0.33 for 180 s (+2.9 % at the end of the 180 s map).
    Three large errors in a row that are not all of one sign are the loop's own swing, and halve the gain."""
    from fliptail_control.offline.robustness import world_of
    from fliptail_control.offline.twin import Twin

    d, _ = nominal
    body = world_of(BASE, {"mu_n": 1.0, "mu_t": 1.0, "kappa": 1.0, "m_o": 1.0} | factors)
    loop = SpeedLoop.from_design(d, 0.3, guide=Twin(BASE, 0.005))
    tr = simulate(NonlinearFliptail(body), d.law(), random_initial_state(BASE.n, seed), 50.0, 0.005, 0.005,
                  speed_loop=loop)
    late = [e for e in tr.loop if e.t > 35.0]
    assert len(late) >= 5 and all(abs(e.measured / 0.3 - 1.0) < 0.01 for e in late), [(e.t, e.measured) for e in late]
    assert whole_cycle_mean(tr.t, tr.v, loop.design.oscillation.period, 10) == pytest.approx(0.3, rel=0.01)
    assert loop.state()["on_target"] and loop.mode == "track"


#: Two Monte Carlo worlds of the default exact map (indices 331 and 25, their seeds 412 and 106: mu_n, mu_t, kappa, m_o
#: factors as the map draws them, to 4 digits) where the world's speed stays flat on the amplitude knob at κ_max.
PLATEAU_WORLDS = [({"mu_n": 0.6249, "mu_t": 1.1199, "kappa": 0.8429, "m_o": 0.7026}, 412),
                  ({"mu_n": 0.98, "mu_t": 0.6971, "kappa": 1.1811, "m_o": 1.2541}, 106)]


@pytest.mark.parametrize(("factors", "seed"), PLATEAU_WORLDS, ids=["mc331", "mc25"])
def test_a_plateau_on_the_amplitude_knob_starts_the_search_instead_of_a_slow_climb(nominal, factors, seed):
    """In these exact worlds integral action on the amplitude knob (κ_eff at κ_max) climbed v_cmd from 0.35 to 0.41
    m/s while the measured speed stayed within 0.284-0.298 m/s: every step capped by MAX_ALPHA_STEP, the target
    reached only after 40-75 s, when a fall started a search that found it at a softer, larger gait (κ_eff 5.8-7.0,
    α 2.55 rad); at 60 s the map had them 3.8 and 1.1 % short. Now four updates whose speed rose by less than
    PLATEAU_SLOPE of v_cmd's rise start that search: a design at α ≥ 2.5 rad is in force before 20 s, and every
    one-period measurement from 40 s on is within 1 % of the target."""
    from fliptail_control.offline.robustness import world_of
    from fliptail_control.offline.twin import Twin

    d, _ = nominal
    body = world_of(BASE, factors)
    loop = SpeedLoop.from_design(d, 0.3, guide=Twin(BASE, 0.005))
    tr = simulate(NonlinearFliptail(body), d.law(), random_initial_state(BASE.n, seed), 50.0, 0.005, 0.005,
                  speed_loop=loop)
    large = [e.t for e in tr.loop if e.alpha >= 2.5]
    assert large and large[0] < 20.0, [(e.t, e.kappa_eff, e.alpha, e.measured) for e in tr.loop[:12]]
    late = [e for e in tr.loop if e.t > 40.0]
    assert len(late) >= 3 and all(abs(e.measured / 0.3 - 1.0) < 0.01 for e in late), [(e.t, e.measured) for e in late]
    assert loop.state()["on_target"] and loop.mode == "track"
