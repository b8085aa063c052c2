"""Lemma 3.1, Lemma 6.1, R†R = I and the eigen-structure of the natural oscillation."""

import numpy as np
import pytest

from fliptail_control.theory.oscillation import (
    Stability,
    critical_damping,
    damped_stability,
    hurwitz_margin,
    natural_oscillation,
)


def test_r_dagger_is_left_inverse(model):
    for alpha in (0.3, 1.0, 1.25):
        osc = natural_oscillation(model, 0.3, alpha)
        np.testing.assert_allclose(osc.R_dagger @ osc.R, np.eye(2), atol=1e-12)
        assert abs(np.vdot(osc.ell, osc.z) - 1) < 1e-12
        assert np.linalg.norm(osc.z) == pytest.approx(alpha)


def test_left_and_right_eigenvectors(model):
    osc = natural_oscillation(model, 0.3)
    M = model.M(0.3)
    np.testing.assert_allclose(M @ osc.z, osc.lambda_o * osc.z, atol=1e-10)
    np.testing.assert_allclose(np.conj(osc.ell) @ M, osc.lambda_o * np.conj(osc.ell), atol=1e-10)


def test_j_omega_solves_characteristic_equation_4(model):
    osc = natural_oscillation(model, 0.3)
    s = 1j * osc.omega
    lhs = (s * s * model.J + s * (model.mu - osc.rho_o) * model.J + model.K(0.3)) @ osc.z
    assert np.linalg.norm(lhs) < 1e-10 * np.linalg.norm(model.K(0.3))


def test_norm_of_r_dagger_theta_dot_is_omega_on_orbit(model):
    osc = natural_oscillation(model, 0.3, 1.2)
    for t in np.linspace(0, osc.period, 17):
        dth = np.real(1j * osc.omega * osc.z * np.exp(1j * osc.omega * t))
        assert np.linalg.norm(osc.R_dagger @ dth) == pytest.approx(osc.omega, rel=1e-12)


@pytest.mark.parametrize("v_o", [0.1, 0.3, 0.5])
def test_lemma_3_1_three_cases(model, v_o):
    rho_o, _ = critical_damping(model, v_o)
    assert damped_stability(model, v_o, rho_o - 0.05) is Stability.STABLE
    assert damped_stability(model, v_o, rho_o) is Stability.MARGINAL
    assert damped_stability(model, v_o, rho_o + 0.05) is Stability.UNSTABLE


def test_lemma_6_1_against_roots():
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(2000):
        lam = complex(rng.uniform(0.01, 10), rng.uniform(-10, 10))
        c = rng.uniform(-1, 8)
        margin = hurwitz_margin(lam)
        if abs(c - margin) < 1e-6:
            continue
        hurwitz = bool(np.all(np.roots([1.0, c, lam]).real < 0))
        assert hurwitz == (c > margin), (lam, c, margin)
        checked += 1
    assert checked > 1900


def test_lemma_6_1_requires_positive_real_part():
    with pytest.raises(ValueError, match="Re"):
        hurwitz_margin(-1 + 1j)


def test_profile_is_real_part(model):
    osc = natural_oscillation(model, 0.3, 1.0)
    t = 0.37
    np.testing.assert_allclose(osc.profile(t), np.abs(osc.z) * np.cos(osc.omega * t + np.angle(osc.z)))


def test_the_spectrum_kept_per_speed_is_the_one_computed_afresh(model):
    """check_assumption keeps M(v_o)'s spectrum per v_o: the same numbers as an independent eig of J⁻¹K(v_o), read-only,
    and a body whose K(v) differs (another model) does not share it."""
    from scipy.linalg import eig

    first = model.check_assumption(0.3)
    again = model.check_assumption(0.3)
    assert again is first
    lam = eig(np.linalg.solve(model.J, model.K_o + 0.3 * model.Lam), right=False)
    np.testing.assert_allclose(np.sort_complex(first.eigenvalues), np.sort_complex(lam), rtol=1e-10)
    with pytest.raises(ValueError):
        first.right[0, 0] = 0.0
    stiffer = model.with_stiffness_compensation(0.01)
    assert stiffer.check_assumption(0.3) is not first
    assert not np.allclose(stiffer.check_assumption(0.3).eigenvalues, first.eigenvalues)


def test_a_closed_loop_model_is_kept_per_gain_set_and_a_failure_is_the_same_failure_again(model):
    """with_stiffness_compensation gives one closed-loop model per gain set (its K_o the compensated one, computed here
    afresh as K_o + k_c B Bᵀ), so the designs at one κ_eff share its spectra; a speed where Assumption 2.1 fails fails
    again with the same reason; a pickle carries the matrices only."""
    import pickle

    from fliptail_sim.validation import AssumptionViolation

    a = model.with_stiffness_compensation(0.01)
    assert model.with_stiffness_compensation(0.01) is a
    assert model.with_stiffness_compensation(0.02) is not a
    np.testing.assert_array_equal(a.K_o, model.K_o + 0.01 * (model.B @ model.B.T))
    per_motor = model.with_stiffness_compensation(0.01, (0.0, 0.0, 0.0, 0.0, 0.001))
    assert per_motor is not a and per_motor is model.with_stiffness_compensation(0.01, (0.0, 0.0, 0.0, 0.0, 0.001))
    reasons = []
    for _ in range(2):  # at 1 mm/s the eigenvalues of M(v) are real on this body: no oscillation
        with pytest.raises(AssumptionViolation) as err:
            a.check_assumption(1e-3)
        reasons.append((err.value.item, str(err.value)))
    assert reasons[0] == reasons[1] and reasons[0][0] in "cd"
    a.check_assumption(0.3)
    copy = pickle.loads(pickle.dumps(model))
    assert not {"_spectra", "_compensated"} & set(copy.__dict__)
    np.testing.assert_array_equal(copy.K_o, model.K_o)
    assert copy.check_assumption(0.3).eigenvalues.tolist() == model.check_assumption(0.3).eigenvalues.tolist()
