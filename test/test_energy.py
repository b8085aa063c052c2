"""Energy measures (issue 20, item 1) against independent computations: the energy balance of the model, and the
natural oscillation's average power in closed form (theory/least_power.py's (P))."""

import numpy as np
import pytest

from fliptail_control.analysis.energy import body_energy, energy_report, motor_power
from fliptail_control.offline.closed_loop import random_initial_state, simulate
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.least_power import average_power
from fliptail_sim import BilinearPlant
from fliptail_sim.validation import FliptailError


@pytest.fixture(scope="module")
def run(body):
    d = design_amplitude(body, 0.3, eta=2.0)
    tr = simulate(BilinearPlant(d.model), d.law(), random_initial_state(body.n, np.random.default_rng(3)), 30.0,
                  control_period=1e-3, plant_step=1e-3)
    return d, tr


def test_work_is_dissipation_plus_stored_energy(run, body):
    """Work in over the report's window = ∫ θ'ᵀDθ' + v θ'ᵀΛθ dt + Δ(½θ'ᵀJθ' + ½θᵀK_oθ), the balance of (1), each
    term by the trapezoid rule on the 1 kHz samples (u never enters)."""
    d, tr = run
    m = d.model  # the body the plant swims: the law's K_c is in the torque, not in K_o
    e = body_energy(body, tr.t, tr.theta, tr.tau, tr.x, d.oscillation.period)
    i0 = int(np.searchsorted(tr.t, tr.t[-1] - e.window_s - 1e-9))
    t, th, dth, v = tr.t[i0:], tr.theta[i0:], tr.dtheta[i0:], tr.v[i0:]
    sink = np.einsum("ti,ij,tj->t", dth, m.D, dth) + v * np.einsum("ti,ij,tj->t", dth, m.Lam, th)
    stored = 0.5 * np.einsum("ti,ij,tj->t", dth, m.J, dth) + 0.5 * np.einsum("ti,ij,tj->t", th, m.K_o, th)
    balance = np.trapezoid(sink, t) + stored[-1] - stored[0]
    assert e.work_per_period_j * e.periods == pytest.approx(balance, rel=2e-3)
    assert e.mean_power_w == pytest.approx(balance / e.window_s, rel=2e-3)


def test_mean_power_of_the_limit_cycle(run, body):
    """Entrained on the natural oscillation, the loop takes that gait's power, (P) in closed form (43.9 mW at 0.3 m/s,
    the figure issue 20 measured independently)."""
    d, tr = run
    e = body_energy(body, tr.t, tr.theta, tr.tau, tr.x, d.oscillation.period)
    osc = d.oscillation
    assert e.mean_power_w == pytest.approx(average_power(d.model, osc.z, osc.omega), rel=0.01)
    assert e.distance_m / e.window_s == pytest.approx(0.3, rel=0.005)
    assert e.cost_of_transport_j_per_m == pytest.approx(e.mean_power_w / 0.3, rel=0.01)
    assert e.cost_of_transport == pytest.approx(e.cost_of_transport_j_per_m / (body.n * body.m_o * 9.80665))
    assert e.positive_work_per_period_j >= e.work_per_period_j
    assert e.absolute_work_per_period_j >= e.positive_work_per_period_j
    assert sum(e.motor_work_per_period_j) == pytest.approx(e.work_per_period_j)
    assert e.periods == pytest.approx(10.0, rel=1e-3)


def test_motor_powers_add_up_to_u_dot_theta(run, body):
    """Σ_j τ_j (Bᵀθ')_j = (Bτ)ᵀθ' sample by sample."""
    d, tr = run
    B = d.model.B
    p = motor_power(B, tr.tau, tr.dtheta).sum(axis=1)
    assert np.allclose(p, np.einsum("ti,ti->t", tr.tau @ B.T, tr.dtheta), rtol=1e-12, atol=1e-15)


def test_too_short_a_run_is_refused(run):
    d, tr = run
    with pytest.raises(FliptailError, match="shorter than one gait period"):
        energy_report(d.model.B, tr.t[:100], tr.theta[:100], tr.tau[:100], tr.x[:100], d.oscillation.period, 0.2)
