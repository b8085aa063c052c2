"""Law (12) on the bilinear plant: entrainment (Theorem 4.1) and the effect of η (Fig. 6)."""

import numpy as np
import pytest

from fliptail_control.analysis.steady_state import mean_speed_from_position, steady_profile
from fliptail_control.offline.closed_loop import random_initial_state, simulate
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.law import EntrainmentLaw
from fliptail_sim import BilinearPlant, FliptailParameters


@pytest.fixture(scope="module")
def design(body):
    return design_amplitude(body, 0.3, eta=2.0)


def _check_limit_cycle(tr, design, amp_tol, phase_tol_deg, speed_tol):
    osc = design.oscillation
    prof = steady_profile(tr.t, tr.theta, osc.omega, 10, osc.amplitudes, osc.phases)
    w = prof.window
    assert prof.omega == pytest.approx(osc.omega, rel=0.01)
    assert np.all(np.abs(prof.amplitude_error_pct) < 100 * amp_tol), prof.amplitude_error_pct
    assert np.all(np.abs(prof.phase_error_deg) < phase_tol_deg), prof.phase_error_deg
    v = mean_speed_from_position(tr.t, tr.x, w)
    assert v == pytest.approx(design.predicted_speed, abs=speed_tol)
    assert design.predicted_speed == pytest.approx(0.3, abs=1e-9)  # the design is consistent


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_continuous_loop_entrains_from_random_states(design, seed):
    plant = BilinearPlant(design.model)
    x0 = random_initial_state(plant.n, np.random.default_rng(seed))
    tr = simulate(plant, design.law(), x0, 45.0, control_period=None, plant_step=2e-3, record_period=0.01)
    _check_limit_cycle(tr, design, 0.01, 1.0, 1e-3)


def test_sampled_loop_at_1khz_entrains(design):
    plant = BilinearPlant(design.model)
    x0 = random_initial_state(plant.n, np.random.default_rng(5))
    tr = simulate(plant, design.law(), x0, 45.0, control_period=1e-3, plant_step=1e-3)
    _check_limit_cycle(tr, design, 0.01, 1.0, 1e-3)


def _frequency_error(tr, law, window):
    Rd = law.gains.R_dagger
    return np.abs(np.linalg.norm(tr.dtheta[window] @ Rd.T, axis=1) - law.gains.omega)


def test_larger_eta_converges_faster(body):
    """Fig. 6: from the same state, η = 2 settles θ on the orbit faster than η = 0.2."""
    settle = {}
    for eta in (0.2, 2.0):
        d = design_amplitude(body, 0.3, eta=eta)
        plant = BilinearPlant(d.model)
        x0 = random_initial_state(plant.n, np.random.default_rng(3))
        tr = simulate(plant, d.law(), x0, 40.0, control_period=None, plant_step=2e-3, record_period=0.02)
        osc = d.oscillation
        # amplitude of θ_1 over sliding single periods, relative to the design
        per = round(osc.period / 0.02)
        env = np.array([np.ptp(tr.theta[k : k + per, 0]) / 2 for k in range(0, tr.t.size - per, per)])
        err = np.abs(env / osc.amplitudes[0] - 1)
        bad = np.nonzero(err > 0.05)[0]
        settle[eta] = (bad[-1] + 1) * osc.period if bad.size else 0.0
    assert settle[2.0] < 0.5 * settle[0.2], settle


def test_law_is_feedback_linearising(design):
    """u = εJθ' + (K(v) − K(v_o))θ − k_c BBᵀθ: check against the matrices directly."""
    law = design.law()
    rng = np.random.default_rng(0)
    m = design.model
    for _ in range(5):
        th, dth, v = rng.normal(size=5), rng.normal(size=5), rng.uniform(0, 0.5)
        eps = law.epsilon(np.linalg.norm(design.oscillation.R_dagger @ dth))
        u = eps * m.J @ dth + m.K(v) @ th - m.K(design.oscillation.v_o) @ th
        np.testing.assert_allclose(law.input(th, dth, v), u, atol=1e-12)
        np.testing.assert_allclose(m.B @ law.torque(th, dth, v), u, atol=1e-12)


def test_stiffness_compensation_term(body):
    from fliptail_control.theory.design import design_at_stiffness

    d = design_at_stiffness(body, 3.0, 1.25)
    assert d.k_c == pytest.approx(2.5e-4 * (3.0 - 5.0))
    law = EntrainmentLaw(d.gains())
    th = np.linspace(0.1, -0.2, 5)
    dth = np.zeros(5)
    v = d.oscillation.v_o
    expected = law.epsilon(0.0) * 0 - d.k_c * d.model.B @ d.model.B.T @ th
    np.testing.assert_allclose(law.input(th, dth, v), expected, atol=1e-15)


@pytest.mark.parametrize("body_kind", ["bilinear", "nonlinear"])
def test_compiled_loop_is_the_python_loop_bit_for_bit(body, body_kind):
    """simulate() runs law (12) on the compiled kernel between events (a scheduled law, a target change, a speed-loop
    update, a progress tick); its Python loop calls law.torque and plant.advance once per period. Both must give the
    same numbers to the last bit, with every event kind in one run and chunk edges off the progress grid."""
    from fliptail_control.theory.design import design_amplitude
    from fliptail_control.theory.design_path import design_path
    from fliptail_control.theory.speed_loop import SpeedLoop
    from fliptail_sim import FliptailParameters
    from fliptail_sim.nonlinear import NonlinearFliptail

    d = design_amplitude(body, 0.3)
    d2 = design_amplitude(body, 0.25)
    world = FliptailParameters(mu_n=0.6)
    plant = BilinearPlant(world.model()) if body_kind == "bilinear" else NonlinearFliptail(world)

    def loop() -> SpeedLoop:
        path = design_path(d.body, d.alpha, d.eta, d.method, (0.5, 10.0), (0.1, 3.0))
        return SpeedLoop(path, d, 0.3)

    runs = []
    for reference in (False, True):
        ticks: list[float] = []
        tr = simulate(plant, d.law(), random_initial_state(5, 3), 30.0, 4e-3, 2e-3, schedule=[(7.0013, d2.law())],
                      speed_loop=loop(), targets=[(12.5, 0.27), (21.0, 0.29)], progress=ticks.append, reference=reference)
        runs.append((tr, ticks))
    (fast, ticks_fast), (ref, ticks_ref) = runs
    np.testing.assert_array_equal(fast.t, ref.t)
    np.testing.assert_array_equal(fast.state, ref.state)
    np.testing.assert_array_equal(fast.tau, ref.tau)
    assert fast.loop == ref.loop and len(ref.loop) > 3
    assert ticks_fast == ticks_ref


def test_compiled_loop_stops_where_the_python_loop_stops(design):
    """A law that drives the body out of the envelope: the same DivergenceError (time and what left) both ways."""
    from fliptail_control.theory.law import EntrainmentGains
    from fliptail_sim.validation import DivergenceError

    g = design.gains()
    wild = EntrainmentLaw(EntrainmentGains(g.J, g.Lam, g.B, g.v_o, g.k_c, 40.0 * g.rho_o, g.omega, g.eta, g.R_dagger))
    messages = []
    for reference in (False, True):
        with pytest.raises(DivergenceError) as err:
            simulate(BilinearPlant(design.model), wild, random_initial_state(5, 0), 20.0, 5e-3, 5e-3, reference=reference)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and "left the envelope" in messages[0]


def test_law_refuses_a_state_of_the_wrong_size(design):
    law = design.law()
    with pytest.raises(ValueError, match="5 joints needs θ and θ' of 5 entries"):
        law.torque(np.zeros(4), np.zeros(5), 0.1)


def test_the_continuous_loop_keeps_the_callers_envelope():
    """Issue 17, item 5: the continuous loop used to build a default Envelope() and ignore the caller's."""
    from fliptail_sim.stepping import Envelope
    from fliptail_sim.validation import DivergenceError

    body = FliptailParameters()
    d = design_amplitude(body, 0.3)
    plant = BilinearPlant(body.model())
    x0 = random_initial_state(body.n, 0)
    narrow = Envelope(theta_max=0.05)  # the default gait swings the tail joint through about 0.96 rad
    with pytest.raises(DivergenceError, match=r"left the envelope ±0\.05 rad"):
        simulate(plant, d.law(), x0, 10.0, control_period=None, plant_step=2e-3, record_period=0.01, envelope=narrow)
    simulate(plant, d.law(), x0, 10.0, control_period=None, plant_step=2e-3, record_period=0.01)  # the default holds


def _offline_loops_give(states, design, x0, duration, period, **limits):
    """The Python loop, the compiled loop and the batch (SIMD lanes, and a nonlinear member one by one against its own
    Python loop) under the same ``limits`` (torque_limit, command_limit): the lanes and both loops give ``states`` to
    the last bit. Returns (the two bilinear loops' trajectories, the nonlinear member's Python loop)."""
    from fliptail_control.offline.batch import simulate_batch
    from fliptail_control.offline.lanes import LANES
    from fliptail_sim.nonlinear import NonlinearFliptail

    law, plant = design.law(), BilinearPlant(design.model)
    loops = (simulate(plant, law, x0, duration, period, period, reference=True, **limits),
             simulate(plant, law, x0, duration, period, period, **limits))
    for tr in loops:
        np.testing.assert_array_equal(tr.state, np.array(states))
    plants = [BilinearPlant(design.model) for _ in range(LANES)] + [NonlinearFliptail(design.body)]
    res = simulate_batch(plants, [law] * len(plants), [x0] * len(plants), duration, period, period, **limits)
    for tr in res.trajectories[:LANES]:
        np.testing.assert_array_equal(tr.state, np.array(states))
    alone = simulate(plants[-1], law, x0, duration, period, period, reference=True, **limits)
    np.testing.assert_array_equal(res.trajectories[-1].state, alone.state)
    return loops, alone


def test_limited_scales_a_command_down_whole_and_leaves_one_within_alone():
    from fliptail_control.theory.law import limited

    tau = np.array([0.1, -0.3, 0.2])
    assert limited(tau, 0.3) is tau and limited(tau, 1.0) is tau
    out = limited(tau, 0.15)
    np.testing.assert_allclose(out, [0.05, -0.15, 0.1], rtol=1e-15)  # by hand: × 0.15 / 0.3
    assert np.abs(out).max() == 0.15 and tau[1] == -0.3  # the input is not changed
    assert limited(np.zeros(3), 0.1).tolist() == [0.0, 0.0, 0.0]


def test_the_offline_loops_limit_the_command_as_the_controller_does(design):
    """The controller scales a torque of the law whose largest entry exceeds its ``command_limit`` down whole
    (direction kept); the offline loops must do the same, or lockstep ≠ offline. With a limit the default gait
    exceeds (0.02 N·m, the simulator's 0.5 never reached): the Stepper fed the law's torque scaled by numpy, the
    Python loop, the compiled loop and the batch (SIMD lanes and one by one) give the same states to the last bit,
    and the simulator saturates nothing."""
    from fliptail_sim.stepping import Stepper, SteppingConfig

    limit, period, steps = 0.02, 5e-3, 800
    law = design.law()
    plant = BilinearPlant(design.model)
    x0 = random_initial_state(5, 1)
    names = tuple(f"joint_{i + 1}" for i in range(5))
    config = SteppingConfig(mode="lockstep", period_ns=5_000_000, plant_step=period, names=names)
    st = Stepper(plant, x0, config, lambda _k: None, clock=lambda: 0.0, cpu_clock=lambda: 0.0, average_window=0.1)
    st.start()
    states, scaled = [st.state.copy()], 0
    for k in range(steps):
        raw = law.torque_at(st.state)
        m = np.abs(raw).max()
        cmd = raw * (limit / m) if m > limit else raw  # the command limit, written here with numpy
        scaled += m > limit
        st.on_command(k * 5_000_000, cmd, names)
        states.append(st.state.copy())
    assert scaled > steps // 4 and st.counts["saturated"] == 0
    loops, _ = _offline_loops_give(states, design, x0, steps * period, period, command_limit=limit)
    for tr in loops:
        assert np.abs(tr.tau).max() == pytest.approx(limit, rel=1e-15)


def test_the_offline_loops_saturate_as_the_simulator_does(design):
    """The simulator saturates every command at its ``torque_limit`` (the Stepper); the offline loops that stand for it
    must too, or a run whose law asks for more leaves the graph's trajectory (seen on MuJoCo's planar head: the
    graph saturated 3,040 of 12,000 commands and stayed inside the envelope, the unsaturated offline loop left it at
    43.0 s). With a limit the default gait exceeds, the Stepper driven by law (12), the Python loop, the compiled
    loop and the batch (SIMD lanes and one by one) give the same states and applied torques to the last bit."""
    from fliptail_sim.stepping import Stepper, SteppingConfig

    limit, period, steps = 0.02, 5e-3, 800
    law = design.law()
    plant = BilinearPlant(design.model)
    x0 = random_initial_state(5, 1)
    names = tuple(f"joint_{i + 1}" for i in range(5))
    config = SteppingConfig(mode="lockstep", period_ns=5_000_000, plant_step=period, names=names, torque_limit=limit)
    st = Stepper(plant, x0, config, lambda _k: None, clock=lambda: 0.0, cpu_clock=lambda: 0.0, average_window=0.1)
    st.start()
    states, applied = [st.state.copy()], []
    for k in range(steps):
        st.on_command(k * 5_000_000, law.torque_at(st.state), names)
        states.append(st.state.copy())
        applied.append(st.tau.copy())
    assert st.counts["saturated"] > steps // 4 and np.abs(applied).max() == limit
    duration = steps * period
    loops, alone = _offline_loops_give(states, design, x0, duration, period, torque_limit=limit)
    for tr in loops:
        np.testing.assert_array_equal(tr.tau[:-1], np.array(applied))
    assert np.abs(alone.tau).max() == limit
    # unsaturated (the safety check's view), the law asks for more than the limit
    assert np.abs(simulate(plant, law, x0, duration, period, period, torque_limit=np.inf).tau).max() > 2 * limit
