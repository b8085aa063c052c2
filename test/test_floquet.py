"""Floquet multipliers of the entrained gait (issue 13, item 3): the trivial multiplier, and the largest non-trivial
one against the decay of a perturbation measured on a simulated transient (the offline closed loop, an integration
apart from the monodromy's finite differences)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.floquet import floquet
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail

DESIGN = design_amplitude(FliptailParameters(), 0.3)


@pytest.fixture(scope="module")
def continuous():
    return floquet(DESIGN, BilinearPlant(DESIGN.model))


def _section_states(t, y, n):
    """States where θ_n crosses zero upwards, located on cubic splines of the record (error ~ h⁴)."""
    spline = CubicSpline(t, y)
    q = y[:, n - 1]
    out = []
    for k in np.nonzero((q[:-1] < 0) & (q[1:] >= 0))[0]:
        a, b = t[k], t[k + 1]
        for _ in range(60):  # bisection on the spline of θ_n
            m = 0.5 * (a + b)
            if spline(m)[n - 1] < 0:
                a = m
            else:
                b = m
        out.append(spline(0.5 * (a + b)))
    return np.array(out)


def test_trivial_multiplier_and_a_simulated_transient(continuous):
    r = continuous
    n = DESIGN.body.n
    assert r.period == pytest.approx(DESIGN.oscillation.period, rel=1e-6)  # the design's period (Lemma 3.1)
    assert abs(r.trivial - 1.0) < 1e-6  # the shift along the orbit
    assert 0.0 < r.largest < 1.0  # locally attracting (Theorem 4.1)
    # perturb y* along the eigenvector of the largest non-trivial multiplier; on the section θ_n = 0 (upwards) the
    # distance to y* then shrinks by |μ| per period
    mu, vecs = np.linalg.eig(r.monodromy)
    k = int(np.argmin(np.abs(np.abs(mu) - r.largest) + 10 * (np.abs(mu - 1) < 1e-3)))
    assert abs(mu[k].imag) < 1e-9  # real for this design (the printed multipliers say so too)
    w = np.real(vecs[:, k])
    y0 = r.point + 1e-3 * w / np.linalg.norm(w) * np.linalg.norm(r.point)
    tr = simulate(BilinearPlant(DESIGN.model), DESIGN.law(), np.append(y0, 0.0), 4.5 * r.period, None, 1e-3,
                  record_period=1e-3)
    sec = _section_states(tr.t, tr.state[:, :-1], n)
    d = np.linalg.norm(sec - r.point, axis=1)
    ratios = d[1:] / d[:-1]
    assert len(ratios) >= 3
    np.testing.assert_allclose(ratios[1:3], r.largest, rtol=0.03)


def test_sampled_at_200_hz_and_the_nonlinear_body(continuous):
    s = floquet(DESIGN, BilinearPlant(DESIGN.model), control_period=5e-3)
    assert abs(s.trivial - 1.0) < 5 * s.return_error + 1e-6  # 1 to within the return error of N control periods
    assert s.period == pytest.approx(continuous.period * 1.0086, rel=2e-3)  # the hold's −0.86 % frequency (README)
    assert s.largest < 1.0 and s.largest == pytest.approx(continuous.largest, rel=0.15)
    nl = floquet(DESIGN, NonlinearFliptail(DESIGN.body), step=2e-3)
    assert abs(nl.trivial - 1.0) < 1e-4
    assert nl.largest < 1.0  # the bilinear design still entrains the nonlinear body at α = 1.17 rad
