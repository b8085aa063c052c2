"""The least-power gait (issue 20, item 3): the eigenvalue solution of theory/least_power.py against a brute-force
optimisation over amplitudes and phases, with power and speed computed in the time domain by quadrature (no
harmonics, no eigenvalues), and the figures the issue measured independently."""

import numpy as np
import pytest
from scipy.optimize import minimize

from fliptail_control.theory.consistency import consistency_amplitude
from fliptail_control.theory.least_power import average_power, gait_speed, least_power_gait, power_floor
from fliptail_control.theory.oscillation import natural_oscillation

SAMPLES = 2048  # per period: the trapezoid rule on a smooth periodic integrand is spectrally accurate


def time_domain(model, z, omega):
    """(mean speed, mean power) along θ = Re[z e^{jωt}]: v the periodic solution of (2) by its integrating
    factor, u from (1), P = ⟨uᵀθ'⟩, all by quadrature over one period."""
    T = 2 * np.pi / omega
    t = np.linspace(0.0, T, SAMPLES + 1)
    e = np.exp(1j * omega * t)
    th = np.real(np.outer(e, z))
    dth = np.real(np.outer(1j * omega * e, z))
    ddth = np.real(np.outer(-(omega**2) * e, z))
    xi = model.c + np.einsum("ti,ij,tj->t", th, model.C, th)
    phi = (np.einsum("ti,ij,tj->t", dth, model.S, dth) + np.einsum("ti,ij,tj->t", th, model.S, ddth)
           + np.einsum("ti,ij,tj->t", dth, model.Q, th))
    dt = T / SAMPLES
    Xi = np.concatenate([[0.0], np.cumsum(0.5 * (xi[1:] + xi[:-1]) * dt)])
    g = np.exp(Xi) * phi
    acc = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * dt)])
    v0 = -acc[-1] / (np.exp(Xi[-1]) - 1.0)
    v = np.exp(-Xi) * (v0 - acc)
    u = ddth @ model.J.T + dth @ model.D.T + th @ model.K_o.T + v[:, None] * (th @ model.Lam.T)
    p = np.einsum("ti,ti->t", u, dth)
    return float(v[:-1].mean()), float(p[:-1].mean())


def brute_force_power(model, speed, omega, starts=6, seed=1):
    """min P̄ over shapes with the ripple dropped (v ≡ speed): amplitudes and phases free (∠z_n = 0). Each shape x is
    scaled by s² = −v c / (v⟨θᵀCθ⟩ + ⟨φ⟩), the mean of (2) at that speed; both means and ⟨θ'ᵀDθ' + v θ'ᵀΛθ⟩ by
    quadrature over a period (exact for these trigonometric polynomials of degree 2)."""
    n = model.n
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2 * np.pi / omega, 16, endpoint=False)
    e = np.exp(1j * omega * t)

    def power(p):
        x = np.abs(p[:n]) * np.exp(1j * np.concatenate([p[n:], [0.0]]))
        th, dth, ddth = (np.real(np.outer(k * e, x)) for k in (1.0, 1j * omega, -(omega**2)))
        quad = lambda a, M, b: float(np.einsum("ti,ij,tj->t", a, M, b).mean())
        den = speed * quad(th, model.C, th) + quad(dth, model.S, dth) + quad(th, model.S, ddth) + quad(dth, model.Q, th)
        if den >= 0.0:
            return 1e3  # this shape does not swim forward at this speed
        return -speed * model.c / den * (quad(dth, model.D, dth) + speed * quad(dth, model.Lam, th))

    best = np.inf
    for _ in range(starts):
        p0 = np.concatenate([rng.uniform(0.2, 1.0, n), np.cumsum(rng.uniform(0.3, 1.5, n - 1))[::-1]])
        res = minimize(power, p0, method="Powell", options={"xtol": 1e-6, "ftol": 1e-12, "maxfev": 20000})
        best = min(best, float(res.fun))
    return best


def test_time_domain_agrees_with_harmonics(model):
    """The module's (P) and (7) against quadrature on the natural oscillation at 0.3 m/s."""
    osc = natural_oscillation(model, 0.3, consistency_amplitude(model, 0.3))
    v, p = time_domain(model, osc.z, osc.omega)
    assert gait_speed(model, osc.z, osc.omega) == pytest.approx(v, rel=1e-6)
    assert average_power(model, osc.z, osc.omega) == pytest.approx(p, rel=1e-6)


@pytest.mark.parametrize("omega", [5.3, 8.0])
def test_least_power_gait_beats_every_shape(model, omega):
    """No shape found by a search over amplitudes and phases needs less power at 0.3 m/s than (E)'s gait."""
    g = least_power_gait(model, 0.3, omega)
    v, p = time_domain(model, g.z, omega)
    assert v == pytest.approx(0.3, rel=1e-6)
    assert g.power == pytest.approx(p, rel=1e-6)
    brute = brute_force_power(model, 0.3, omega)
    assert brute == pytest.approx(g.power_quadratic, rel=1e-4)
    assert brute >= g.power_quadratic * (1 - 1e-9)
    assert g.power == pytest.approx(g.power_quadratic, rel=0.01)  # the ripple's share is small at this speed


def test_floor_reproduces_the_issue(model):
    """Issue 20's independent figures at 0.3 m/s: the floor about 13.3 mW at ω 5.2-5.3 rad/s with a travelling wave
    of about 270/190/120/55° and amplitudes 8-22° along the tail; the default natural oscillation 43.9 mW."""
    f = power_floor(model, 0.3)
    assert f.power == pytest.approx(13.3e-3, rel=0.01)
    assert 5.15 <= f.omega <= 5.4
    assert np.abs(f.phases_deg[:-1] - [270, 190, 120, 55]).max() < 10
    assert f.amplitudes_deg.min() == pytest.approx(8, abs=1) and f.amplitudes_deg.max() == pytest.approx(22, abs=1)
    osc = natural_oscillation(model, 0.3, consistency_amplitude(model, 0.3))
    assert average_power(model, osc.z, osc.omega) == pytest.approx(43.9e-3, rel=0.002)
    assert f.power < min(least_power_gait(model, 0.3, w).power for w in (5.0, 5.6, 7.0))


def test_floor_scales_with_speed(model):
    """Faster costs more: the floor at 0.2 m/s is below the floor at 0.3 m/s, and both are gaits that swim at their speed."""
    lo, hi = power_floor(model, 0.2), power_floor(model, 0.3)
    assert lo.power < hi.power
    assert gait_speed(model, lo.z, lo.omega) == pytest.approx(0.2, rel=1e-9)
