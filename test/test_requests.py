"""The designer's two kinds of request (issue 11, item 8): a target speed, or a target κ_eff at fixed α whose speed
is Fig. 7's intersection. ROS-free: the same functions the designer node and ``fliptail up``'s report use."""

from __future__ import annotations

import pytest

from fliptail_control.policy.requests import DEFAULTS, design_from_values, merge_request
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


# ---------------------------------------------------------------- issue 22, items 1 and 4: the policy, ROS-free

from fliptail_control.policy.requests import decide  # noqa: E402
from fliptail_control.policy.safety import GaitLimits, UnsafeDesign, check_design  # noqa: E402
from fliptail_control.theory.design import design_amplitude  # noqa: E402
from fliptail_control.theory.errors import InfeasibleTarget  # noqa: E402

IN_FORCE = design_amplitude(BODY, 0.3)


def _after(values, design, changes):
    """The settings after an accepted request, as the designer leaves them (the request, then what follows)."""
    d = decide(BODY, values, design, changes, limits=GaitLimits())
    return d, {**values, **changes, **d.values}


def test_the_designer_accepts_its_own_state():
    """κ_eff 0.5 swims at the slow end of the κ range; naming that speed, or clearing the κ request, must be taken."""
    values = {**BASE}
    d, values = _after(values, IN_FORCE, {"target_kappa_eff": 0.5})
    assert d.design.kappa_eff == pytest.approx(0.5) and not d.kept
    speed = d.design.target_speed
    assert speed == pytest.approx(consistent_speed(FliptailParameters(kappa=0.5).model(), 1.25), rel=1e-9)
    again, _ = _after(values, d.design, {"target_speed": speed})  # the speed in force, as status prints it
    assert again.kept and again.target == speed
    cleared, after = _after(values, d.design, {"target_kappa_eff": 0.0})  # only clears the κ request
    assert cleared.kept and cleared.target == speed and after["target_kappa_eff"] == 0.0
    # a speed at that end but not the exact one in force is designed afresh, at the end of the range
    near, _ = _after(values, d.design, {"target_speed": float(f"{speed:.6f}") + 1e-6})
    assert near.design.kappa_eff == pytest.approx(0.5, abs=1e-3)


def test_a_speed_too_low_is_refused_as_too_low():
    values = merge_request(BASE, {"strategy": "stiffness"})
    slowest = consistent_speed(FliptailParameters(kappa=0.5).model(), 1.25)  # κ_eff = κ_min at α = 1.25
    with pytest.raises(InfeasibleTarget, match=r"0\.05 m/s is too slow to reach .*; at least (\d\.\d{4}) m/s") as e:
        decide(BODY, values, IN_FORCE, {"target_speed": 0.05})
    assert e.value.lowest == pytest.approx(slowest, rel=1e-6)
    assert f"{slowest:.4f}"[:-1] in str(e.value)
    with pytest.raises(InfeasibleTarget, match=r"not reachable .*; at most"):
        decide(BODY, values, IN_FORCE, {"target_speed": 0.8})


@pytest.mark.parametrize("changes,why", [
    ({"strategy": "stiffness", "alpha": 10.0, "target_speed": 0.26},
     r"swings joint 5 through ±7\.6\d+ rad, beyond the envelope's theta_max 6\.283 rad; this mode stays inside for α ≤"),
    ({"target_speed": 0.26, "eta": 100.0},
     r"needs \|τ_\d\| = .* N·m .* beyond the simulator's torque_limit 0\.5 N·m; with this design η ≤ \d+(\.\d+)? s is "
     r"predicted safe"),
])
def test_a_design_whose_gait_leaves_the_limits_is_refused(changes, why):
    with pytest.raises(UnsafeDesign, match=why):
        decide(BODY, BASE, IN_FORCE, changes, limits=GaitLimits())
    decide(BODY, BASE, IN_FORCE, changes)  # without the limits it is a design like any other


def test_the_eta_limit_named_is_the_edge_of_what_the_body_swims():
    """The η a refusal names is accepted, and a little above it refused: the range comes from the prediction."""
    with pytest.raises(UnsafeDesign) as e:
        decide(BODY, BASE, IN_FORCE, {"target_speed": 0.26, "eta": 100.0}, limits=GaitLimits())
    import re

    eta = float(re.search(r"η ≤ ([\d.]+) s", str(e.value)).group(1))
    assert 5.0 < eta < 100.0
    decide(BODY, BASE, IN_FORCE, {"target_speed": 0.26, "eta": eta}, limits=GaitLimits())
    with pytest.raises(UnsafeDesign):
        decide(BODY, BASE, IN_FORCE, {"target_speed": 0.26, "eta": eta * 1.1}, limits=GaitLimits())


def test_two_requests_at_one_instant_combine_as_one():
    """A speed replaces a κ_eff request and the other way round (the scenario's steps at one time, issue 17)."""
    from fliptail_control.policy.requests import combine_requests

    assert combine_requests({"target_kappa_eff": 3.0, "alpha": 1.25}, {"target_speed": 0.2}) == {"alpha": 1.25,
                                                                                                "target_speed": 0.2}
    assert combine_requests({"target_speed": 0.2, "eta": 2.0}, {"target_kappa_eff": 5.0}) == {"eta": 2.0,
                                                                                             "target_kappa_eff": 5.0}
    assert combine_requests({"target_speed": 0.2}, {"alpha": 1.0}) == {"target_speed": 0.2, "alpha": 1.0}


def test_switch_checks_give_the_same_verdicts_on_the_compiled_loop():
    """The designer's switch checks move to the compiled loop once its kernel is loaded: the same refusal, word for word
    (the largest safe η of a 14-switch bisection included), and the same acceptance, as on the Python loop."""
    from fliptail_control.policy.safety import KERNEL_LOADED, load_kernel, switch_violation

    limits = GaitLimits()
    current = design_from_values(BODY, BASE)
    unsafe = design_from_values(BODY, BASE | {"alpha": 3.0, "eta": 100.0})
    slower = design_from_values(BODY, BASE | {"target_speed": 0.26})
    assert not KERNEL_LOADED.is_set()
    verdicts = []
    try:
        for loaded in (False, True):
            if loaded:
                load_kernel(current, limits)
            with pytest.raises(UnsafeDesign) as refused:
                check_design(unsafe, limits, current)
            verdicts.append((str(refused.value), switch_violation(current, slower, limits)))
    finally:
        KERNEL_LOADED.clear()
    assert verdicts[0] == verdicts[1]
    assert "η ≤" in verdicts[0][0] and verdicts[0][1] is None, verdicts[0]
