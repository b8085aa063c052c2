"""Online identification of the world (issue 18, item 1, ROS-free part): m_o, μ_n, μ_t, κ of the bilinear model
from the streams the stack has (θ, θ', v and the applied τ at the control instants), against the true world."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest
from conftest import noisy_streams

from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.identification import PARAMETERS, WorldEstimator
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import random_initial_state

MODEL = FliptailParameters()
DESIGN = design_amplitude(MODEL, 0.3)
FACTORS = [{"mu_n": 0.5}, {"mu_n": 1.5}, {"mu_t": 0.0}, {"mu_t": 3.0}, {"kappa": 0.7}, {"kappa": 1.3}, {"m_o": 0.7},
           {"m_o": 1.3}, {"mu_n": 1.5, "kappa": 0.7}, {"m_o": 1.3, "mu_t": 3.0}, {"mu_n": 0.5, "m_o": 0.7}]


def world(factors: dict[str, float]) -> FliptailParameters:
    return FliptailParameters(**{k: getattr(MODEL, k) * factors.get(k, 1.0) for k in ("m_o", "mu_n", "mu_t", "kappa")})


def identify(plant, noise: bool = False, swim: float = 20.0, settle: float = 20.0):
    """The nominal design's law on the world at 200 Hz; the estimator sees the last ``swim`` s (entrained)."""
    tr = simulate(plant, DESIGN.law(), random_initial_state(MODEL.n, 0), settle + swim, 0.005, 0.005)
    th, dth, v = noisy_streams(tr) if noise else (tr.theta, tr.dtheta, tr.v)
    est = WorldEstimator(MODEL)
    for k in np.nonzero(tr.t >= settle - 1e-9)[0]:
        est.observe(tr.t[k], th[k], dth[k], v[k], tr.tau[k])
    return est.estimate()


def _within(estimate, truth: FliptailParameters, rel: float, mu_t_abs: float) -> list[str]:
    off = []
    for k in PARAMETERS:
        want, got = getattr(truth, k), estimate.values[k]
        ok = abs(got - want) <= mu_t_abs if k == "mu_t" else abs(got / want - 1) <= rel
        if not ok:
            off.append(f"{k}: {got:.5g} against {want:.5g}")
    return off


@pytest.mark.parametrize("factors", FACTORS, ids=lambda f: ",".join(f"{k}x{v:g}" for k, v in f.items()))
def test_each_parameter_within_3_percent_after_20_s(factors):
    truth = world(factors)
    e = identify(BilinearPlant(truth.model()))
    assert e is not None
    assert _within(e, truth, 0.03, 0.003) == []
    assert e.residual < 1e-3  # the bilinear world is the model: it fits to the integration's error
    assert all(0.0 < e.std[k] < 0.01 * max(getattr(truth, k), 0.01) for k in PARAMETERS), e.std


@pytest.mark.parametrize("factors", [{}, {"mu_n": 1.5}, {"m_o": 0.7, "mu_n": 1.5}])
def test_within_10_percent_with_noisy_sensors(factors):
    truth = world(factors)
    e = identify(BilinearPlant(truth.model()), noise=True)
    assert e is not None
    assert _within(e, truth, 0.10, 0.003) == []
    exact = identify(BilinearPlant(truth.model()))
    assert e.residual > 10 * exact.residual  # the noise shows in the residual and in the standard errors
    assert all(e.std[k] > exact.std[k] for k in PARAMETERS)


def test_no_estimate_the_data_cannot_support():
    est = WorldEstimator(MODEL)
    n = MODEL.n
    for k in range(2000):  # a body at rest, no torque: no column of the regressor is excited
        est.observe(k * 0.005, np.zeros(n), np.zeros(n), 0.0, np.zeros(n))
    assert est.estimate() is None
    few = WorldEstimator(MODEL)
    for k in range(100):  # five windows: fewer than asked for
        few.observe(k * 0.005, np.full(n, 0.1), np.full(n, 0.1), 0.2, np.full(n, 0.01))
    assert few.estimate() is None


def test_on_the_exact_body_the_residual_says_how_far_the_model_is():
    """The exact fliptail is not bilinear: its effective parameters fit with a residual far above the bilinear one."""
    bilinear = identify(BilinearPlant(MODEL.model()))
    exact = identify(NonlinearFliptail(MODEL))
    assert bilinear is not None and exact is not None
    assert exact.residual > 10 * bilinear.residual
    assert 0.5 < exact.values["m_o"] / MODEL.m_o < 2.0  # effective, but of the body's order


def test_identified_from_recorded_samples_with_the_torque_a_state_carries():
    """A recorded state carries the torque applied over the period before it: identify_samples takes the torque from
    each instant on, as analyze hands it (the effort of the next state)."""
    from fliptail_control.theory.identification import identify_samples

    truth = world({"mu_n": 1.5})
    tr = simulate(BilinearPlant(truth.model()), DESIGN.law(), random_initial_state(MODEL.n, 0), 30.0, 0.005, 0.005)
    e = identify_samples(MODEL, tr.t, tr.theta, tr.dtheta, tr.v, tr.tau)
    assert e is not None and _within(e, truth, 0.03, 0.003) == []
    shifted = identify_samples(MODEL, tr.t[1:], tr.theta[1:], tr.dtheta[1:], tr.v[1:], tr.tau[:-1])  # one period off
    assert shifted is not None and shifted.residual > 10 * e.residual


def test_a_lost_state_restarts_the_window_instead_of_corrupting_it():
    """The designer pairs each state with the next one's effort (the torque applied between them). When states are
    lost, that effort is not the torque of the state before the gap: fed anyway, the windows across the gaps spoil
    the fit; with ``break_window`` at each gap the estimate is as good as without gaps."""
    d = design_amplitude(MODEL, 0.3)
    tr = simulate(BilinearPlant(MODEL.model()), d.law(), random_initial_state(5, 0), 20.0, 0.005, 0.005)
    n = MODEL.n
    lost = set(range(700, 4000, 97))  # one state in 97 lost from t = 3.5 s on

    def fed(breaks: bool) -> dict[str, float]:
        est = WorldEstimator(MODEL)
        kept = [k for k in range(tr.t.size - 1) if k not in lost]
        for a, b in pairwise(kept):
            if b != a + 1 and breaks:
                est.break_window()
                continue
            # the state a with the effort b carries: τ applied from b − 1 on, which is a's only without a gap
            est.observe(float(tr.t[a]), tr.state[a, :n], tr.state[a, n:2 * n], float(tr.v[a]), tr.tau[b - 1])
        e = est.estimate()
        assert e is not None
        return {"residual": e.residual, **{k: e.values[k] / getattr(MODEL, k) - 1 for k in ("m_o", "mu_n", "kappa")}}

    spoiled, clean = fed(False), fed(True)
    assert clean["residual"] < 1e-3 and all(abs(clean[k]) < 1e-3 for k in ("m_o", "mu_n", "kappa")), clean
    assert spoiled["residual"] > 10 * clean["residual"], (spoiled, clean)


def test_an_estimate_is_designed_for_only_when_every_check_passes_and_the_refusal_says_which():
    """theory/world_design.py: the one test the speed loop applies (designable_body) and the reason a report prints
    (not_designable). Estimates built by hand against the thresholds' definitions: each fails exactly one check."""
    from fliptail_control.theory.identification import WorldEstimate
    from fliptail_control.theory.world_design import IDENTIFY_RESIDUAL, IDENTIFY_STD, designable_body, not_designable
    from fliptail_sim.fliptail import FliptailParameters

    model = FliptailParameters()
    values = {"m_o": 0.04, "mu_n": 0.75, "mu_t": 0.01, "kappa": 5.0}  # μ_n 1.5 × the model's

    def est(residual=0.001, uncertain="", **change):
        v = {**values, **change}
        std = {k: (2.0 if k == uncertain else 0.1) * IDENTIFY_STD * (v["mu_n"] if k == "mu_t" else abs(x))
               for k, x in v.items()}
        return WorldEstimate(v, std, residual, 0.1, 50)

    good = est()
    assert not_designable(good, model, model) is None
    assert designable_body(good, model, model) == good.body(model)
    assert "no estimate" in not_designable(None, model, model) and designable_body(None, model, model) is None
    cases = {
        "fits this world to 13 %": est(residual=0.13),
        "kappa is uncertain": est(uncertain="kappa"),
        "mu_t is uncertain": est(uncertain="mu_t"),
        "not a body": est(kappa=-0.3),  # MuJoCo's ellipsoid water: κ −0.30 ± 0.88 (but there the residual says it first)
        "outside the identification range": est(m_o=0.5),
    }
    assert IDENTIFY_RESIDUAL < 0.13
    for words, e in cases.items():
        why = not_designable(e, model, model)
        assert why is not None and words in why, (words, why)
        assert designable_body(e, model, model) is None
    assert "the body designed for" in not_designable(good, model, good.body(model))
