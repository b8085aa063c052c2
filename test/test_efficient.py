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
