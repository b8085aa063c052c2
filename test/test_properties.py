"""Properties on random models that satisfy Assumption 2.1 (hypothesis)."""

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from fliptail_control.theory.consistency import average_speed, average_speed_fbar
from fliptail_control.theory.law import EntrainmentGains, EntrainmentLaw
from fliptail_control.theory.oscillation import Stability, damped_stability, natural_oscillation
from fliptail_sim import AssumptionViolation, LocomotorModel


@st.composite
def models(draw):
    n = draw(st.integers(2, 7))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    J = A @ A.T + 0.5 * np.eye(n)
    Kb = rng.normal(size=(n, n))
    K_o = Kb @ Kb.T + 0.5 * np.eye(n)
    Cb = rng.normal(size=(n, n))
    model = LocomotorModel(
        J=J, mu=float(rng.uniform(0.5, 20)), K_o=K_o, Lam=rng.normal(size=(n, n)),
        B=np.eye(n) + 0.3 * np.triu(rng.normal(size=(n, n)), 1), c=float(rng.uniform(0.05, 2)),
        C=Cb @ Cb.T + 0.1 * np.eye(n), S=rng.normal(size=(n, n)), Q=rng.normal(size=(n, n)),
    )
    v_o = draw(st.floats(0.05, 2.0))
    try:
        model.check_assumption(v_o)
    except AssumptionViolation:
        assume(False)
    return model, v_o


COMMON = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])


@COMMON
@given(models(), st.floats(0.05, 3.0))
def test_natural_oscillation_invariants(mv, alpha):
    model, v_o = mv
    osc = natural_oscillation(model, v_o, alpha)
    np.testing.assert_allclose(osc.R_dagger @ osc.R, np.eye(2), atol=1e-8)
    assert abs(np.vdot(osc.ell, osc.z) - 1) < 1e-9
    assert abs(np.linalg.norm(osc.z) - alpha) < 1e-12 * alpha
    assert abs(np.angle(osc.z[-1])) < 1e-12
    # s = jω solves (4) with ρ = ρ_o
    s = 1j * osc.omega
    r = (s * s * np.eye(model.n) + s * (model.mu - osc.rho_o) * np.eye(model.n) + model.M(v_o)) @ osc.z
    assert np.linalg.norm(r) < 1e-8 * (1 + np.abs(model.M(v_o)).max()) * alpha
    # ρ_o is the minimum of (5) over every eigenvalue
    lam = osc.eigenvalues
    assert osc.rho_o <= np.min(model.mu + lam.imag / np.sqrt(lam.real)) + 1e-12


@COMMON
@given(models())
def test_lemma_3_1_on_random_models(mv):
    model, v_o = mv
    osc = natural_oscillation(model, v_o)
    d = 1e-3 * max(1.0, abs(osc.rho_o))
    assert damped_stability(model, v_o, osc.rho_o - d, tol=1e-10) is Stability.STABLE
    assert damped_stability(model, v_o, osc.rho_o + d, tol=1e-10) is Stability.UNSTABLE
    assert damped_stability(model, v_o, osc.rho_o, tol=1e-6) is Stability.MARGINAL


@COMMON
@given(models())
def test_fbar_matches_exact_for_small_amplitude(mv):
    model, v_o = mv
    osc = natural_oscillation(model, v_o)
    a = 1e-3 * np.sqrt(model.c / max(np.abs(model.C).max(), 1e-12))
    f, fb = average_speed(model, v_o, a, osc), average_speed_fbar(model, v_o, a, osc)
    assert abs(f - fb) <= 1e-3 * abs(fb) + 1e-15


@COMMON
@given(models(), st.floats(0.0, 5.0))
def test_law_damping_is_rho_o_on_the_orbit(mv, eta):
    model, v_o = mv
    osc = natural_oscillation(model, v_o, 0.7)
    law = EntrainmentLaw(EntrainmentGains.from_design(model, osc, eta))
    for t in np.linspace(0, osc.period, 5):
        th = osc.profile(t)
        dth = np.real(1j * osc.omega * osc.z * np.exp(1j * osc.omega * t))
        # on the orbit with v = v_o, u = ρ_o J θ' exactly
        np.testing.assert_allclose(law.input(th, dth, v_o), osc.rho_o * model.J @ dth,
                                   atol=1e-9 * (1 + np.abs(osc.rho_o * model.J @ dth).max()))
