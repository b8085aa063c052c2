"""The tracking baseline (theory/tracking.py): its error dynamics, its gait, its power, its phase, its refusals."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_from_settings
from fliptail_control.theory.law import GainError
from fliptail_control.theory.least_power import average_power
from fliptail_control.theory.tracking import TrackingLaw, TrackingRule
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import make_state
from fliptail_sim.worlds import make_plant

BODY = FliptailParameters()


@pytest.fixture(scope="module")
def design():
    return design_from_settings(BODY, 0.3, "amplitude", 1.0, 2.0)


def test_error_is_critically_damped_on_the_model(design):
    """On the model the error of every joint obeys e'' + 2ω_c e' + ω_c² e = 0: from e(0) = δ, e'(0) = 0 it is
    δ (1 + ω_c t) e^{−ω_c t} (closed form), whatever v and the other joints do."""
    rule = TrackingRule(design.model, bandwidth=4.0)
    law = rule.law(design.law())
    theta0, dtheta0 = law.reference(0.0)
    delta = np.array([0.05, -0.03, 0.02, 0.04, -0.01])
    plant = make_plant(BODY, "bilinear")
    period = 1e-4
    tr = simulate(plant, design.law(), make_state(theta0 + delta, dtheta0, 0.1), 1.5, period, period, tracking=rule)
    wc = 4.0 * design.oscillation.omega
    closed = np.outer((1 + wc * tr.t) * np.exp(-wc * tr.t), delta)
    ref = np.real(np.multiply.outer(np.exp(1j * design.oscillation.omega * tr.t), design.oscillation.z))
    err = tr.theta - ref
    # the law is sampled and held: the error follows the continuous closed form to O(ω_c T) of its size
    assert np.abs(err - closed).max() < 0.01 * np.abs(delta).max(), np.abs(err - closed).max()
    assert np.abs(err[-1]).max() < 1e-3 * np.abs(delta).max()  # ω_c t = 31: gone


def test_steady_gait_and_power_are_the_references(design):
    """Tracked on the model, the gait is the design's oscillation, and its power is the harmonic formula's
    (theory/least_power.average_power, v ripple included) for that z and ω: the energy is the gait's, whoever
    drives it."""
    from fliptail_control.analysis.energy import body_energy
    from fliptail_control.analysis.steady_state import steady_profile
    from fliptail_control.offline.closed_loop import random_initial_state

    osc = design.oscillation
    plant = make_plant(BODY, "bilinear")
    x0 = random_initial_state(BODY.n, np.random.default_rng(3))
    tr = simulate(plant, design.law(), x0, 30.0, 1 / 1000, 1 / 1000, tracking=TrackingRule(design.model))
    prof = steady_profile(tr.t, tr.theta, osc.omega, 10, osc.amplitudes, osc.phases)
    assert np.abs(prof.amplitude_error_pct).max() < 0.1 and np.abs(prof.phase_error_deg).max() < 0.05
    energy = body_energy(BODY, tr.t, tr.theta, tr.tau, tr.x, osc.period, 10)
    assert energy.mean_power_w == pytest.approx(average_power(design.model, osc.z, osc.omega), rel=2e-3)
    assert energy.mean_power_w == pytest.approx(43.9e-3, rel=5e-3)  # the independent figure


def test_a_redesign_continues_the_phase(design):
    """A new gain set (another speed, another ω) takes over the reference where the old one was: θ_ref is
    continuous at the switch and then advances at the new frequency."""
    rule = TrackingRule(design.model)
    first = rule.law(design.law())
    other = design_from_settings(BODY, 0.22, "amplitude", 1.0, 2.0)
    t_switch = 7.3
    assert first.phase(t_switch) == pytest.approx(design.oscillation.omega * t_switch)
    second = rule.law(other.law(), first)
    assert second.phase(t_switch) == pytest.approx(first.phase(t_switch), abs=1e-12)
    assert second.phase(t_switch + 1.0) - second.phase(t_switch) == pytest.approx(other.oscillation.omega)
    # and the law of (12) before it has no phase: the tracking law then starts its clock at 0
    assert rule.law(other.law(), design.law()).phase(2.0) == pytest.approx(2.0 * other.oscillation.omega)


def test_refuses_what_is_not_a_design(design):
    g = design.gains()
    with pytest.raises(GainError, match="frequency"):
        TrackingLaw(replace(g, omega=g.omega * 1.1), design.model)
    with pytest.raises(GainError, match="bandwidth"):
        TrackingRule(design.model, bandwidth=0.0)
    with pytest.raises(GainError, match="not the body's"):
        TrackingLaw(g, FliptailParameters(m_o=0.05).model())


def test_speed_loop_holds_the_target_with_tracking(design):
    """The speed loop's interface is the same for both laws: in a world with three times the tangential drag (slower
    than the model) it raises the command until the tracked gait swims at the target."""
    from fliptail_control.analysis.steady_state import whole_cycle_mean
    from fliptail_control.offline.closed_loop import random_initial_state
    from fliptail_control.theory.speed_loop import SpeedLoop

    loop = SpeedLoop.from_design(design, 0.3)
    plant = make_plant(replace(BODY, mu_t=0.03), "bilinear")
    x0 = random_initial_state(BODY.n, np.random.default_rng(0))
    tr = simulate(plant, design.law(), x0, 90.0, 1 / 200, 1 / 200, speed_loop=loop, tracking=TrackingRule(design.model))
    final = loop.design
    assert final.predicted_speed > 0.31  # the model's speed of the command: more than the target
    assert whole_cycle_mean(tr.t, tr.v, final.oscillation.period, 10) == pytest.approx(0.3, rel=0.01)
    assert loop.state()["on_target"] and not math.isnan(float(tr.theta[-1, 0]))


def test_compiled_tracking_is_the_python_loop_bit_for_bit(design):
    """The tracking law in the compiled kernels (single run and batch: SIMD lanes, alone, nonlinear members), with the
    speed loop moving the design (the phase taken up at each redesign), equals the Python loop of TrackingLaw.torque
    and plant.advance, to the last bit."""
    from fliptail_control.offline.batch import simulate_batch
    from fliptail_control.offline.closed_loop import random_initial_state
    from fliptail_control.theory.speed_loop import SpeedLoop
    from fliptail_sim.nonlinear import NonlinearFliptail
    from fliptail_sim.plant import BilinearPlant

    rule = TrackingRule(design.model)
    worlds = [replace(BODY, mu_t=0.03), replace(BODY, kappa=4.0), BODY]
    plants = [BilinearPlant(w.model()) for w in worlds] * 3 + [NonlinearFliptail(BODY)]
    x0s = [random_initial_state(5, s) for s in range(len(plants))]

    def loop(b: int) -> SpeedLoop | None:
        return SpeedLoop.from_design(design, 0.3) if b % 2 else None

    res = simulate_batch(plants, [design.law()] * len(plants), x0s, 20.0, 5e-3, 5e-3,
                         [loop(b) for b in range(len(plants))], tracking=rule)
    moved = 0
    for b, plant in enumerate(plants):
        single = simulate(plant, design.law(), x0s[b], 20.0, 5e-3, 5e-3, speed_loop=loop(b), tracking=rule,
                          reference=True)
        compiled = simulate(plant, design.law(), x0s[b], 20.0, 5e-3, 5e-3, speed_loop=loop(b), tracking=rule)
        for got in (res.trajectories[b], compiled):
            np.testing.assert_array_equal(got.state, single.state)
            np.testing.assert_array_equal(got.tau, single.tau)
            assert got.loop == single.loop
        moved += len(single.loop) > 1
    assert moved >= 3  # the loops did redesign: the phase was taken up mid-run
