"""The nonlinear fliptail against the bilinear model of Section V.A: derived, not fitted."""

import numpy as np
import pytest

from fliptail_sim import FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail

PARAMS = [FliptailParameters(), FliptailParameters(n=3, m_o=0.02, l_o=0.08, mu_n=0.7, mu_t=0.05, kappa=2.0)]


def _acc(plant, th, dth, v):
    n = plant.n
    ddth, _ = plant.accelerations(np.concatenate([th, dth, [v, 0.0]]), np.zeros(n))
    return ddth


@pytest.mark.parametrize("p", PARAMS)
@pytest.mark.parametrize("v", [0.0, 0.1, 0.3])
def test_linearisation_recovers_M_and_damping(p, v):
    """Finite differences of θ'' about the straight body at speed v give −J⁻¹K(v) and −J⁻¹D."""
    plant, model = NonlinearFliptail(p), p.model()
    n, h = p.n, 1e-6
    z = np.zeros(n)
    A_th = np.column_stack([(_acc(plant, h * e, z, v) - _acc(plant, -h * e, z, v)) / (2 * h) for e in np.eye(n)])
    A_dth = np.column_stack([(_acc(plant, z, h * e, v) - _acc(plant, z, -h * e, v)) / (2 * h) for e in np.eye(n)])
    np.testing.assert_allclose(A_th, -model.M(v), rtol=1e-6, atol=1e-6 * np.abs(model.M(v)).max())
    np.testing.assert_allclose(A_dth, -model.mu * np.eye(n), atol=1e-6 * model.mu)


def _second_derivative(g, x0, i, j, h):
    def e(k):
        out = np.zeros_like(x0)
        out[k] = h
        return out

    return (g(x0 + e(i) + e(j)) - g(x0 + e(i) - e(j)) - g(x0 - e(i) + e(j)) + g(x0 - e(i) - e(j))) / (4 * h * h)


@pytest.mark.parametrize("p", PARAMS)
def test_head_equation_second_order_recovers_c_S_Q_and_C(p):
    """v' of the exact head equation, expanded to second order in (θ, θ', θ''), is (2) with (9)."""
    plant, model = NonlinearFliptail(p), p.model()
    n, v, h = p.n, 0.2, 1e-4

    def g(x):  # x = (θ, θ', θ'')
        return plant.head_acceleration(x[:n], x[n : 2 * n], x[2 * n :], v)

    x0 = np.zeros(3 * n)
    assert g(x0) == pytest.approx(-model.c * v, rel=1e-12)  # c = μ_t/m_o
    H = np.array([[_second_derivative(g, x0, i, j, h) for j in range(3 * n)] for i in range(3 * n)])
    th, dth, ddth = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n)
    # g = −v(c + θᵀCθ) − θ'ᵀSθ' − θᵀSθ'' − θ'ᵀQθ + O(3)
    C_derived = -H[th, th] / (2 * v)
    np.testing.assert_allclose(-H[dth, dth] / 2, model.S, atol=1e-6)
    np.testing.assert_allclose(-H[th, ddth], model.S, atol=1e-6)
    Q_sym = -H[dth, th]  # ∂²/∂θ'_i∂θ_j of −θ'ᵀQθ is −Q_ij
    np.testing.assert_allclose(Q_sym, model.Q, atol=1e-6)
    assert np.abs(H[ddth, ddth]).max() < 1e-6 and np.abs(H[dth, ddth]).max() < 1e-6
    # C: the derivation gives (μ_n − μ_t) I/m; the paper prints μ_n I/m (PAPER-NOTES)
    m = p.n * p.m_o
    np.testing.assert_allclose(C_derived, (p.mu_n - p.mu_t) * np.eye(n) / m, atol=1e-6)
    paper_C = model.C
    np.testing.assert_allclose(paper_C - C_derived, p.mu_t * np.eye(n) / m, atol=1e-6)


def test_energy_balance_over_a_driven_run():
    """∫ (τᵀBᵀθ' − P_dissipated) dt = ΔE over a run with large joint motions."""
    p = FliptailParameters()
    plant = NonlinearFliptail(p)
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.normal(0, 0.6, p.n), rng.normal(0, 1.0, p.n), [0.2, 0.0]])
    e0 = plant.energy(x)
    dt, work = 1e-3, 0.0
    for k in range(3000):
        tau = 0.02 * np.sin(5.0 * k * dt + np.arange(p.n))
        # Simpson over the step for the powers (τ held)
        x1 = plant.advance(x, tau, dt, dt)
        xm = plant.advance(x, tau, dt / 2, dt / 2)
        pw = [plant.power_in(s, tau) - plant.power_dissipated(s) for s in (x, xm, x1)]
        work += dt / 6 * (pw[0] + 4 * pw[1] + pw[2])
        x = x1
    e1 = plant.energy(x)
    assert abs(e1 - e0) > 1e-4  # the run moves energy around
    assert (e1 - e0) == pytest.approx(work, rel=1e-5, abs=1e-9)


def test_mass_matrix_is_symmetric_positive_definite_and_reduces_to_J():
    p = FliptailParameters()
    plant, model = NonlinearFliptail(p), p.model()
    M0 = plant.mass_matrix(np.zeros(p.n))
    np.testing.assert_allclose(M0[1:, 1:], model.J, rtol=1e-12)
    assert M0[0, 0] == pytest.approx(p.n * p.m_o) and np.allclose(M0[0, 1:], 0)
    M = plant.mass_matrix(np.random.default_rng(0).normal(0, 1, p.n))
    np.testing.assert_allclose(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0


def test_small_amplitude_closed_loops_agree_on_speed():
    """α = 0.1 (μ_t = 0, the study's body): nonlinear and bilinear bodies under the same law (12)."""
    from fliptail_control.offline.closed_loop import simulate
    from fliptail_control.theory.consistency import average_speed, consistent_speed
    from fliptail_control.theory.law import EntrainmentGains, EntrainmentLaw
    from fliptail_control.theory.oscillation import natural_oscillation
    from fliptail_sim.plant import BilinearPlant, make_state

    body = FliptailParameters(mu_t=0.0)
    model = body.model()
    v_o = consistent_speed(model, 0.1)
    osc = natural_oscillation(model, v_o, 0.1)
    law = EntrainmentLaw(EntrainmentGains.from_design(model, osc, 2.0))
    x0 = make_state(osc.profile(0.0), np.real(1j * osc.omega * osc.z), 0.0)  # start at rest in x
    speeds = []
    for plant in (BilinearPlant(model), NonlinearFliptail(body)):
        tr = simulate(plant, law, x0, 400.0, None, 5e-3, record_period=0.05)
        k = round(10 * osc.period / 0.05)
        speeds.append(float(np.mean(tr.v[-k:])))
    assert speeds[1] == pytest.approx(speeds[0], rel=0.01)
    # both reach the designed speed (up to what is left of the slow velocity transient, ξ̄ ≈ 0.012 1/s)
    assert speeds[0] == pytest.approx(average_speed(model, v_o, 0.1), rel=0.03)


def test_study_writes_table_and_plot(tmp_path):
    from fliptail_control.offline.study import large_amplitude_study, write_study

    rows = large_amplitude_study((0.27, 1.07), duration=40.0, step=5e-3)
    res = write_study(tmp_path, rows)
    assert "| 0.27 |" in res["table"] and "| 1.07 |" in res["table"]
    assert (tmp_path / "study.png").stat().st_size > 5000
    from fliptail_control.offline.study import plot_study

    lines = {ln["label"]: ln for ln in plot_study(rows, tmp_path / "again.png")["axes"][0]["lines"]}
    # the bilinear body swims the designed v_o: the design line must be drawn over it, dashed, or it is hidden
    assert lines["designed v_o"]["zorder"] > lines["bilinear body"]["zorder"] and lines["designed v_o"]["linestyle"] == "--"
    small, large = rows
    assert abs(small.speed_error_pct) < abs(large.speed_error_pct)  # the bilinear design degrades with α
    assert abs(small.speed_error_pct) < 2.0
    assert small.bilinear_speed == pytest.approx(small.designed_speed, rel=1e-3)


@pytest.mark.parametrize("n", [2, 5, 12])
def test_compiled_body_equals_the_numpy_equations(n):
    """The compiled derivative and RK4 step (kernels.nonlinear_*) compute the numpy equations of the class."""
    from fliptail_sim.plant import SecondOrderPlant, random_initial_state, rk4_advance

    body = NonlinearFliptail(FliptailParameters(n=n))
    rng = np.random.default_rng(n)
    for _ in range(20):
        x = random_initial_state(n, rng, scale=1.0, v_max=0.5)
        tau = rng.normal(size=n) * 0.02
        ref = SecondOrderPlant.derivative(body, x, tau)  # packs the numpy accelerations
        np.testing.assert_allclose(body.derivative(x, tau), ref, rtol=1e-11, atol=1e-12)
    x = random_initial_state(n, 0)
    ref = rk4_advance(lambda s, t: SecondOrderPlant.derivative(body, s, t), x, np.zeros(n), 0.5, 1e-3)
    np.testing.assert_allclose(body.advance(x, np.zeros(n), 0.5, 1e-3), ref, rtol=1e-11, atol=1e-12)
