"""Table I, Fig. 2's α and Fig. 7's intersections against the paper (values: PAPER-NOTES.md)."""

import numpy as np
import pytest
from conftest import wrap_deg

from fliptail_control.theory.consistency import consistency_amplitude, consistent_speed
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim import FliptailParameters

# (v_o, κ, period, φ_1..φ_4, |z_1..5| deg at the paper's α, paper's α); row 3's period is the
# model's 2.116 s (printed 4.14: a misprint, PAPER-NOTES item 2).
TABLE_I = [
    (0.3, 5, 1.22, [267, 190, 115, 49], [2.5, 8.1, 21.5, 34.6, 58.3], 1.25),
    (0.1, 5, 2.21, [155, 112, 66, 16], [1.3, 4.3, 7.1, 13.6, 20.2], 0.45),
    (0.1, 1, 2.116, [352, 246, 151, 69], [1.0, 3.9, 9.3, 15.9, 23.2], 0.52),
]


@pytest.mark.parametrize("v_o,kappa,period,phases,amps,alpha", TABLE_I)
def test_table_i_row(v_o, kappa, period, phases, amps, alpha):
    osc = natural_oscillation(FliptailParameters(kappa=kappa).model(), v_o, alpha)
    assert abs(osc.period - period) < 0.01
    ph = np.degrees(osc.phases)
    assert abs(ph[-1]) < 1e-9
    assert np.all(np.abs(wrap_deg(ph[:4] - np.array(phases))) < 2.0), ph
    assert np.all(np.abs(np.degrees(osc.amplitudes) - np.array(amps)) < 0.2), np.degrees(osc.amplitudes)
    assert osc.alpha == pytest.approx(alpha)


def test_row_three_period_is_not_the_printed_one():
    osc = natural_oscillation(FliptailParameters(kappa=1).model(), 0.1, 0.52)
    assert abs(osc.period - 4.14) > 1.0


def test_rho_o_row_one(model):
    assert natural_oscillation(model, 0.3).rho_o == pytest.approx(6.971, abs=1e-3)


@pytest.mark.parametrize("v_o,kappa,alpha", [(0.3, 5, 1.25), (0.1, 5, 0.45), (0.1, 1, 0.52)])
def test_alpha_from_fbar_matches_paper(v_o, kappa, alpha):
    assert consistency_amplitude(FliptailParameters(kappa=kappa).model(), v_o, "fbar") == pytest.approx(alpha, abs=0.01)


def test_exact_alpha_row_one_differs_from_fbar(model):
    # PAPER-NOTES item 6: exact consistency root ≈ 1.173, f̄ gives 1.25.
    assert consistency_amplitude(model, 0.3, "exact") == pytest.approx(1.173, abs=2e-3)


@pytest.mark.parametrize("kappa,x", list(zip([1, 2, 3, 4, 5], [0.16, 0.22, 0.26, 0.28, 0.30], strict=False)))
@pytest.mark.parametrize("method", ["exact", "fbar"])
def test_fig7_intersections(kappa, x, method):
    assert consistent_speed(FliptailParameters(kappa=kappa).model(), 1.25, method) == pytest.approx(x, abs=0.01)


def test_default_mu_n_is_the_reproducing_value():
    # With the printed μ_n = 0.2 row 1's period is 2.03 s, not 1.22 s (PAPER-NOTES item 1).
    assert FliptailParameters().mu_n == 0.5
    osc = natural_oscillation(FliptailParameters(mu_n=0.2).model(), 0.3)
    assert osc.period == pytest.approx(2.03, abs=0.01)
