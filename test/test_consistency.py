"""f(v_o, α) of (7) against independent computations, and f̄ (10)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fliptail_control.theory.consistency import average_speed, average_speed_fbar, rectifier_harmonics
from fliptail_control.theory.oscillation import natural_oscillation


def _phi_xi(model, osc):
    z, w = osc.z, osc.omega

    def terms(t):
        e = np.exp(1j * w * t)
        th, dth, ddth = np.real(z * e), np.real(1j * w * z * e), np.real(-w * w * z * e)
        return model.xi(th), model.phi(th, dth, ddth)

    return terms


@pytest.mark.parametrize("v_o,alpha", [(0.3, 1.25), (0.1, 0.45), (0.3, 0.2)])
def test_exact_average_matches_simulated_rectifier(model, v_o, alpha):
    """Simulate (2) along ϑ until the transient has died out (independent of the harmonic solve)."""
    osc = natural_oscillation(model, v_o, alpha)
    terms = _phi_xi(model, osc)
    T = osc.period
    rhs = lambda t, v: [-terms(t)[0] * v[0] - terms(t)[1]]
    k = int(np.ceil(30.0 / (model.c * T)))  # ξ ≥ c: the transient has decayed by e^-30
    sol = solve_ivp(rhs, [0, k * T], [0.0], rtol=1e-11, atol=1e-13, dense_output=True)
    tt = np.linspace((k - 1) * T, k * T, 4001)
    mean = np.trapezoid(sol.sol(tt)[0], tt) / T
    assert average_speed(model, v_o, alpha) == pytest.approx(mean, abs=1e-8)


def test_exact_average_matches_formula_7(model):
    """℘(0) from the explicit formula (7) by quadrature, then (2) over one period from it."""
    from scipy.integrate import cumulative_trapezoid, simpson

    osc = natural_oscillation(model, 0.3, 1.25)
    terms = _phi_xi(model, osc)
    T = osc.period
    tt = np.linspace(0, T, 20001)
    xi, phi = np.array([terms(t) for t in tt]).T
    Xi = cumulative_trapezoid(xi, tt, initial=0.0)
    wp0 = simpson(np.exp(Xi) * phi, x=tt) / (1 - np.exp(Xi[-1]))
    rhs = lambda t, v: [-terms(t)[0] * v[0] - terms(t)[1]]
    sol = solve_ivp(rhs, [0, T], [wp0], rtol=1e-11, atol=1e-13, dense_output=True)
    assert sol.y[0, -1] == pytest.approx(wp0, abs=1e-7)  # periodic, as (7) says
    mean = np.trapezoid(sol.sol(tt)[0], tt) / T
    assert average_speed(model, 0.3, 1.25) == pytest.approx(mean, abs=1e-7)


def test_harmonics_reproduce_xi_and_phi(model):
    osc = natural_oscillation(model, 0.3, 1.0)
    h = rectifier_harmonics(model, osc)
    terms = _phi_xi(model, osc)
    for t in np.linspace(0, osc.period, 11):
        e2 = np.exp(2j * osc.omega * t)
        xi, phi = terms(t)
        assert xi == pytest.approx(h.xi0 + 2 * np.real(h.xi1 * e2), rel=1e-12)
        assert phi == pytest.approx(h.phi0 + 2 * np.real(h.phi1 * e2), abs=1e-12)


def test_fbar_is_the_small_amplitude_limit(model):
    ratios = [average_speed(model, 0.3, a) / average_speed_fbar(model, 0.3, a) for a in (0.4, 0.2, 0.1, 0.05)]
    errs = np.abs(np.array(ratios) - 1)
    assert errs[-1] < 1e-3
    assert np.all(np.diff(errs) < 0)


def test_f_increases_with_amplitude(model):
    fs = [average_speed(model, 0.3, a) for a in np.linspace(0.1, 2.0, 20)]
    assert np.all(np.diff(fs) > 0)


def test_the_fastest_speed_kept_per_model_is_the_one_computed_afresh():
    """A body's model is shared (FliptailParameters.model) and keeps its fastest consistent speed per α range: the same
    (α, v) as the search on a model built afresh, and a different range is searched anew."""
    from fliptail_control.theory.consistency import fastest_consistent_speed
    from fliptail_sim import FliptailParameters
    from fliptail_sim.fliptail import fliptail_model

    p = FliptailParameters(kappa=10.0)
    shared = p.model()
    assert FliptailParameters(kappa=10.0).model() is shared
    kept = fastest_consistent_speed(shared, 0.005, 3.0)
    assert fastest_consistent_speed(shared, 0.005, 3.0) is kept
    assert kept == fastest_consistent_speed(fliptail_model(p), 0.005, 3.0)
    assert fastest_consistent_speed(shared, 0.005, 1.0)[1] < kept[1]


def test_the_periodic_solution_is_the_banded_solve_of_7(model):
    """periodic_solution_coefficients calls LAPACK's tridiagonal solver itself: the same numbers as
    scipy.linalg.solve_banded on the banded system of (7) written out here, and a solution of it."""
    from scipy.linalg import solve_banded

    from fliptail_control.theory.consistency import periodic_solution_coefficients

    for v_o, alpha in ((0.3, 1.25), (0.1, 0.45), (0.5, 2.0)):
        h = rectifier_harmonics(model, natural_oscillation(model, v_o, alpha))
        for N in (8, 32):
            k = np.arange(-N, N + 1)
            ab = np.zeros((3, 2 * N + 1), dtype=complex)
            ab[0, 1:], ab[1], ab[2, :-1] = np.conj(h.xi1), 2j * h.omega * k + h.xi0, h.xi1
            rhs = np.zeros(2 * N + 1, dtype=complex)
            rhs[N], rhs[N + 1], rhs[N - 1] = -h.phi0, -h.phi1, -np.conj(h.phi1)
            V = periodic_solution_coefficients(h, N)
            np.testing.assert_array_equal(V, solve_banded((1, 1), ab, rhs))
            full = np.diag(ab[1]) + np.diag(ab[0, 1:], 1) + np.diag(ab[2, :-1], -1)
            np.testing.assert_allclose(full @ V, rhs, atol=1e-12 * np.abs(rhs).max())
