"""The mode law (12) leaves in a world that is not its model (theory/mismatch.py): checked against Lemma 3.1 where
the two must agree exactly, and against simulated gaits where they differ from the design's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fliptail_control.analysis.steady_state import steady_profile, whole_cycle_mean
from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_amplitude, design_at_stiffness
from fliptail_control.theory.mismatch import world_mode
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.plant import random_initial_state
from fliptail_sim.validation import FliptailError

D = design_amplitude(FliptailParameters(), 0.3)


def test_in_the_model_world_it_is_the_design():
    osc = D.oscillation
    m = world_mode(D.model, D.model, osc.v_o, D.k_c, osc.v_o, osc.omega, osc.rho_o)
    assert m.omega == pytest.approx(osc.omega, rel=1e-10) and m.epsilon == pytest.approx(osc.rho_o, rel=1e-9)
    np.testing.assert_allclose(m.z, osc.z / osc.z[-1], rtol=0, atol=1e-9)


@pytest.mark.parametrize("kappa", [3.5, 6.5])
def test_a_stiffness_mismatch_gives_the_worlds_natural_oscillation(kappa):
    """Only K_o differs: Λ_w = Λ_m cancels whatever v̄ is, K_eff = K_w(v_o), J_w = J_m, so the branch must end on
    the world's own natural oscillation at v_o (Lemma 3.1, computed by theory/oscillation.py from the spectrum of
    M(v_o)): the same ω, the same shape, and ε at the world's critical damping ρ_o."""
    world = FliptailParameters(kappa=kappa).model()
    osc = D.oscillation
    m = world_mode(world, D.model, osc.v_o, 0.0, 0.27, osc.omega, osc.rho_o)
    ref = natural_oscillation(world, osc.v_o)
    assert m.omega == pytest.approx(ref.omega, rel=1e-9)
    assert m.epsilon == pytest.approx(ref.rho_o, rel=1e-8)
    np.testing.assert_allclose(m.z, ref.z / ref.z[-1], rtol=0, atol=1e-8)


def test_compensation_k_c_is_in_the_effective_stiffness():
    """A design at κ_eff = 7 on the κ = 5 body (k_c > 0), run in the κ = 5 world that it models: its own mode."""
    d = design_at_stiffness(FliptailParameters(), 7.0, 1.0)
    osc = d.oscillation
    m = world_mode(d.model, d.model, osc.v_o, d.k_c, osc.v_o, osc.omega, osc.rho_o)
    assert d.k_c > 0 and m.omega == pytest.approx(osc.omega, rel=1e-10)
    np.testing.assert_allclose(m.z, osc.z / osc.z[-1], rtol=0, atol=1e-9)


@pytest.mark.parametrize("world", [dict(kappa=6.5), dict(mu_n=0.75, kappa=3.5), dict(m_o=0.028, mu_t=0.03)],
                         ids=["stiffer", "more drag, softer", "lighter, more tangential drag"])
def test_simulated_gaits_take_the_worlds_mode_not_the_designs(world):
    """60 s of the nominal law in a mismatched world: the gait's shape (amplitude ratios to θ_5, phases) is the
    predicted mode's to 1.5 % and 1.5°, its frequency within 2.5 % (the mean-value picture ignores the ripple of
    v and ε), while the design's shape is 15° or more away on some joint."""
    w = FliptailParameters(**world).model()
    osc = D.oscillation
    tr = simulate(BilinearPlant(w), D.law(), random_initial_state(5, 1), 60.0, 5e-3, 5e-3)
    prof = steady_profile(tr.t, tr.theta, osc.omega, 10, osc.amplitudes, osc.phases)
    v = whole_cycle_mean(tr.t, tr.v, 2 * math.pi / prof.omega, 10)
    m = world_mode(w, D.model, osc.v_o, D.k_c, v, osc.omega, osc.rho_o)
    ratios = prof.fit.amplitudes / prof.fit.amplitudes[-1]
    np.testing.assert_allclose(ratios, m.amplitude_ratios, rtol=0.015)
    phase = np.degrees(np.angle(np.exp(1j * (prof.fit.phases - m.phases))))
    assert np.max(np.abs(phase)) < 1.5, phase
    assert prof.omega == pytest.approx(m.omega, rel=0.025)
    assert np.max(np.abs(prof.phase_error_deg)) > 15 or np.max(np.abs(prof.amplitude_error_pct)) > 15


def test_no_mode_is_refused_with_a_reason():
    """A world with no stiffness: J θ'' = ... − 0 θ has no oscillating pole pair to continue to."""
    osc = D.oscillation
    flat = D.model
    from dataclasses import replace

    limp = replace(flat, K_o=0.0 * flat.K_o, Lam=0.0 * flat.Lam)
    with pytest.raises(FliptailError, match="does not continue to this world"):
        world_mode(limp, D.model, osc.v_o, 0.0, osc.v_o, osc.omega, osc.rho_o)


def test_a_run_without_a_mean_speed_is_refused_not_crashed():
    osc = D.oscillation
    with pytest.raises(FliptailError, match="finite the mean speed, got nan"):
        world_mode(D.model, D.model, osc.v_o, 0.0, math.nan, osc.omega, osc.rho_o)
