"""The efficient natural oscillation (theory/efficient.py): per-motor stiffness compensation against the floor."""

from __future__ import annotations

import numpy as np
import pytest

from fliptail_control.analysis.energy import energy_report
from fliptail_control.analysis.steady_state import whole_cycle_mean
from fliptail_control.offline.closed_loop import random_initial_state, simulate
from fliptail_control.theory.efficient import compensated, efficient_oscillation
from fliptail_control.theory.law import EntrainmentGains, EntrainmentLaw
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import BilinearPlant

BODY = FliptailParameters()


@pytest.fixture(scope="module")
def slow():
    return efficient_oscillation(BODY, 0.2)


def test_at_0_2_m_s_within_1_5_times_the_floor(slow):
    """The issue's target at 0.2 m/s: within 1.5 × the floor (the body's own natural oscillation needs 2.4 ×)."""
    assert slow.over_floor <= 1.5, slow.summary()
    assert slow.uncompensated_power / slow.floor.power > 2.0
    assert np.all(slow.stiffness_factors >= 0.0)


def test_law_12_entrains_the_body_to_it_at_the_predicted_power(slow):
    """An independent check in the time domain: law (12) for the compensated body, on the compensated bilinear
    plant (the compensation's spring is conservative, so the power it needs is the physical body's), swims the
    speed and spends the power (P) predicted."""
    model = compensated(BODY.model(), slow.k_c)
    osc = slow.oscillation
    law = EntrainmentLaw(EntrainmentGains.validated(J=model.J, Lam=model.Lam, B=model.B, v_o=osc.v_o, k_c=0.0,
                                                    rho_o=osc.rho_o, omega=osc.omega, eta=2.0, R_dagger=osc.R_dagger))
    tr = simulate(BilinearPlant(model), law, random_initial_state(5, 1), 80.0, None, 2e-3, record_period=2e-3)
    assert whole_cycle_mean(tr.t, tr.v, osc.period, 10) == pytest.approx(0.2, rel=2e-3)
    # the physical body's motors: the law's torque plus the compensation's −diag(k_c) Bᵀθ (the spring they emulate)
    tau = tr.tau - (np.diag(slow.k_c) @ (BODY.model().B.T @ tr.theta.T)).T
    e = energy_report(BODY.model().B, tr.t, tr.theta, tau, tr.x, osc.period, BODY.n * BODY.m_o)
    assert e.mean_power_w == pytest.approx(slow.power, rel=0.02)


def test_floor_command_prints_the_three_and_refuses_bad_input():
    import json
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "floor", "--speed", "0.2", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    doc = json.loads(p.stdout)
    assert doc["over_floor"] <= 1.5 and doc["floor_phases_deg"][-1] == 0.0
    assert "the floor" in p.stderr and "the efficient natural oscillation" in p.stderr
    bad = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "floor", "--speed", "0.9"], capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode == 2 and "not reachable" in bad.stderr and "Traceback" not in bad.stderr


@pytest.fixture(scope="module")
def efficient_design():
    from fliptail_control.theory.design import design_from_settings

    return design_from_settings(BODY, 0.2, "efficient", 1.25, 2.0)


def test_the_efficient_strategy_is_the_search_as_law_12_gains(efficient_design, slow):
    """The designer's strategy ``efficient`` carries the search's per-motor gains into law (12)'s gain set; the gain
    check takes it, as it takes any set that is law (12)'s for the body, and refuses it with one gain changed."""
    from dataclasses import replace

    from fliptail_control.theory.design import design_from_gains
    from fliptail_control.theory.law import GainError, check_gains

    d = efficient_design
    assert d.strategy == "efficient" and d.k_c == 0.0
    np.testing.assert_allclose(d.k_c_motor, slow.k_c, rtol=1e-12)
    g = d.gains()
    assert check_gains(g, BODY.model()) == pytest.approx(slow.oscillation.alpha, rel=1e-9)
    params = g.as_parameters()
    assert params["k_c_motor"] == pytest.approx(list(slow.k_c), rel=1e-12)
    back = design_from_gains(BODY, type(g).from_parameters(params))
    assert back.strategy == "efficient" and back.k_c_motor == pytest.approx(d.k_c_motor, rel=1e-12)
    bent = g.k_c_motor.copy()
    bent[2] *= 1.05
    with pytest.raises(GainError, match=r"rho_o .* is not the critical damping"):
        check_gains(replace(g, k_c_motor=bent), BODY.model())
    with pytest.raises(GainError, match="k_c_motor must be empty or 5 finite gains"):
        type(g).from_parameters({**params, "k_c_motor": [0.0, 0.0]})
    with pytest.raises(GainError, match="k_c_motor must be empty or 5 finite gains"):
        type(g).from_parameters({**params, "k_c_motor": [0.0, 0.0, 11.0, 0.0, 0.0]})
    # a gain set without per-motor gains reads as before (none)
    plain = {k: v for k, v in params.items() if k != "k_c_motor"}
    assert not type(g).from_parameters(plain).k_c_motor.any()


def test_law_12_with_per_motor_gains_is_the_papers_law_written_out(efficient_design):
    """τ = B⁻¹(ε J θ' + (v − v_o) Λ θ − B diag(k_c + k_c,i) Bᵀ θ), ε = ρ_o + η(ω − ‖R†θ'‖), written out here with numpy
    at random states, against the compiled law."""
    g = efficient_design.gains()
    law = efficient_design.law()
    rng = np.random.default_rng(3)
    for _ in range(20):
        theta, dtheta, v = rng.normal(0, 0.5, 5), rng.normal(0, 2.0, 5), rng.uniform(0.0, 0.5)
        eps = g.rho_o + g.eta * (g.omega - np.linalg.norm(g.R_dagger @ dtheta))
        u = eps * g.J @ dtheta + (v - g.v_o) * g.Lam @ theta - g.B @ np.diag(g.k_c + g.k_c_motor) @ g.B.T @ theta
        np.testing.assert_allclose(law.torque(theta, dtheta, v), np.linalg.solve(g.B, u), rtol=1e-12, atol=1e-15)


def test_the_efficient_design_swims_its_speed_on_the_physical_body(efficient_design, slow):
    """Law (12) of the efficient design on the uncompensated bilinear body (the motors emulate the springs) swims the
    target and spends the power (P) the frequency-domain search predicted."""
    d = efficient_design
    tr = simulate(BilinearPlant(BODY.model()), d.law(), random_initial_state(5, 1), 80.0, None, 2e-3, record_period=2e-3)
    period = d.oscillation.period
    assert whole_cycle_mean(tr.t, tr.v, period, 10) == pytest.approx(0.2, rel=2e-3)
    e = energy_report(BODY.model().B, tr.t, tr.theta, tr.tau, tr.x, period, BODY.n * BODY.m_o)
    assert e.mean_power_w == pytest.approx(slow.power, rel=0.02)


def test_the_speed_loop_keeps_the_per_motor_gains_and_moves_the_uniform_one(efficient_design):
    """The speed loop's design path through the efficient design: every design on it has the same k_c,i, its own
    uniform k_c, and is law (12)'s for the body (the gain check takes it)."""
    from fliptail_control.theory.law import check_gains
    from fliptail_control.theory.speed_loop import SpeedLoop

    d = efficient_design
    loop = SpeedLoop.from_design(d, 0.2)
    for v in (0.17, 0.2, 0.23):
        p = loop.path.design(v)
        assert p.k_c_motor == pytest.approx(d.k_c_motor, rel=1e-12)
        check_gains(p.gains(), BODY.model())
        assert p.predicted_speed == pytest.approx(v, rel=1e-6)
    assert loop.path.design(0.2).k_c == pytest.approx(0.0, abs=1e-9)  # the path goes through the design itself
