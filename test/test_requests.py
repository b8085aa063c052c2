"""The designer's two kinds of request (issue 11, item 8): a target speed, or a target κ_eff at fixed α whose speed
is Fig. 7's intersection. ROS-free: the same functions the designer node and ``fliptail up``'s report use."""

from __future__ import annotations

import pytest

from fliptail_control.ros.settings import DEFAULTS, design_from_values, merge_request
from fliptail_control.theory.consistency import consistent_speed
from fliptail_sim import FliptailParameters
from fliptail_sim.validation import ConfigError

BODY = FliptailParameters()  # κ = 5
BASE = {"target_speed": 0.3, "strategy": "amplitude", "alpha": 1.25, "eta": 2.0, "method": "exact", **DEFAULTS}


@pytest.mark.parametrize("kappa_eff,paper", [(3.0, 0.26), (5.0, 0.30), (1.0, 0.16)])  # Fig. 7, read to 0.01 m/s
def test_a_kappa_request_designs_fig7s_intersection(kappa_eff, paper):
    values = merge_request(BASE, {"target_kappa_eff": kappa_eff})
    assert values["strategy"] == "stiffness"
    d = design_from_values(BODY, values)
    assert d.strategy == "stiffness" and d.alpha == pytest.approx(1.25)
    assert d.k_c == pytest.approx(2.5e-4 * (kappa_eff - BODY.kappa), abs=1e-15)  # PAPER-NOTES: k_c = 2.5e-4 (κ_eff − κ)
    assert d.kappa_eff == pytest.approx(kappa_eff)
    # the same speed as a body whose own κ is κ_eff (K_o + k_c BBᵀ is that body's stiffness), and the paper's Fig. 7
    assert d.target_speed == pytest.approx(consistent_speed(FliptailParameters(kappa=kappa_eff).model(), 1.25), rel=1e-9)
    assert d.target_speed == pytest.approx(paper, abs=0.01)
    # a speed request for that speed at that α gives back the same stiffness
    again = design_from_values(BODY, merge_request(values, {"target_speed": d.target_speed, "strategy": "stiffness"}))
    assert again.k_c == pytest.approx(d.k_c, rel=1e-6, abs=1e-12)


def test_a_speed_request_clears_a_kappa_request():
    values = merge_request(BASE, {"target_kappa_eff": 3.0})
    after = merge_request(values, {"target_speed": 0.25})
    assert after["target_kappa_eff"] == 0.0 and after["target_speed"] == 0.25
    assert design_from_values(BODY, after).target_speed == pytest.approx(0.25)


@pytest.mark.parametrize("changes,why", [
    ({"target_kappa_eff": 3.0, "target_speed": 0.2}, "give target_speed or target_kappa_eff, not both"),
    ({"target_kappa_eff": 3.0, "strategy": "amplitude"}, "target_kappa_eff is a stiffness request"),
])
def test_contradictory_requests_are_refused(changes, why):
    with pytest.raises(ConfigError, match=why):
        merge_request(BASE, changes)


def test_a_kappa_outside_the_range_is_refused():
    with pytest.raises(ConfigError, match=r"target_kappa_eff 20 is outside \[kappa_min, kappa_max\] = \[0.5, 10\]"):
        design_from_values(BODY, merge_request(BASE, {"target_kappa_eff": 20.0}))
