"""Bad input raises a specific error that says what was wrong."""

import math

import numpy as np
import pytest

from fliptail_control.theory.consistency import InfeasibleTarget, consistency_amplitude
from fliptail_control.theory.design import design_amplitude, design_stiffness
from fliptail_control.theory.law import EntrainmentGains, GainError
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim import AssumptionViolation, FliptailParameters, LocomotorModel, ModelError


def _matrices(n=3):
    rng = np.random.default_rng(0)
    A = rng.normal(size=(n, n))
    return dict(J=A @ A.T + n * np.eye(n), mu=1.0, K_o=np.eye(n), Lam=0.1 * rng.normal(size=(n, n)),
                B=np.eye(n), c=0.5, C=np.eye(n), S=np.eye(n), Q=np.eye(n))


@pytest.mark.parametrize("speed", [math.nan, math.inf, -0.1, 0.0])
def test_bad_speed(body, speed):
    with pytest.raises(ValueError, match="speed"):
        design_amplitude(body, speed)


def test_infeasible_speed_reports_reachable(body):
    with pytest.raises(InfeasibleTarget, match="not reachable") as e:
        design_amplitude(body, 0.6)
    assert 0.3 < e.value.reachable < 0.6
    with pytest.raises(InfeasibleTarget, match="at most") as e:
        design_stiffness(body, 0.8, 1.25)
    assert 0.3 < e.value.reachable < 0.8


@pytest.mark.parametrize("field,value", [("kappa", 0.0), ("kappa", -1.0), ("kappa", math.nan), ("n", 1),
                                          ("m_o", 0.0), ("mu_n", math.inf), ("mu_t", -0.01), ("n", 2.5)])
def test_bad_body_parameters(field, value):
    with pytest.raises(ModelError, match=field):
        FliptailParameters(**{field: value})


def test_wrong_matrix_shapes():
    m = _matrices()
    m["K_o"] = np.eye(4)
    with pytest.raises(ModelError, match="K_o must be 3x3"):
        LocomotorModel(**m)
    m = _matrices()
    m["J"] = np.ones(3)
    with pytest.raises(ModelError, match="J must be a square matrix"):
        LocomotorModel(**m)
    m = _matrices()
    m["Lam"] = np.full((3, 3), np.nan)
    with pytest.raises(ModelError, match="Lam contains NaN"):
        LocomotorModel(**m)
    m = _matrices()
    m["B"] = np.zeros((3, 3))
    with pytest.raises(ModelError, match="B must be invertible"):
        LocomotorModel(**m)


def test_assumption_items_named():
    m = _matrices()
    m["J"] = -np.eye(3)
    with pytest.raises(AssumptionViolation, match=r"2\.1\(a\).*positive definite"):
        LocomotorModel(**m).check_assumption(0.1)
    m = _matrices()
    m["C"] = np.diag([1.0, -1.0, 1.0])
    with pytest.raises(AssumptionViolation, match=r"2\.1\(e\).*C is not positive definite"):
        LocomotorModel(**m).check_assumption(0.1)
    m = _matrices()
    m["c"] = -0.1
    with pytest.raises(AssumptionViolation, match=r"2\.1\(e\).*negative"):
        LocomotorModel(**m).check_assumption(0.1)
    m["c"], m["C"] = 0.0, np.diag([1.0, 0.0, 1.0])  # ξ(θ) = 0 for θ = e_2
    with pytest.raises(AssumptionViolation, match=r"2\.1\(e\)"):
        LocomotorModel(**m).check_assumption(0.1)
    m = _matrices()
    m.update(J=np.eye(3), K_o=np.diag([1.0, 1.0, 2.0]), Lam=np.zeros((3, 3)))
    with pytest.raises(AssumptionViolation, match=r"2\.1\(c\).*repeated") as e:
        LocomotorModel(**m).check_assumption(0.1)
    assert e.value.item == "c"
    m.update(K_o=np.diag([-1.0, 1.0, 2.0]))
    with pytest.raises(AssumptionViolation, match=r"2\.1\(c\).*non-positive real part"):
        LocomotorModel(**m).check_assumption(0.1)
    # symmetric K: all eigenvalues real, every score 0: the minimiser ties
    m.update(K_o=np.diag([1.0, 2.0, 3.0]))
    with pytest.raises(AssumptionViolation, match=r"2\.1\(d\).*not unique"):
        LocomotorModel(**m).check_assumption(0.1)


def test_fliptail_has_no_oscillation_at_very_low_speed(model):
    with pytest.raises(AssumptionViolation) as e:
        natural_oscillation(model, 0.005)
    assert e.value.item == "d"


@pytest.mark.parametrize("alpha", [0.0, -1.0, math.nan])
def test_bad_alpha(model, alpha):
    with pytest.raises(ValueError, match="α"):
        natural_oscillation(model, 0.3, alpha)


def test_bad_method(model):
    with pytest.raises(ValueError, match="method must be one of"):
        consistency_amplitude(model, 0.3, "magic")


def test_gain_validation(body):
    g = design_amplitude(body, 0.3).gains().as_parameters()
    EntrainmentGains.from_parameters(g)
    for key, bad, msg in [("inertia", g["inertia"][:-1], r"inertia \(J\) must have 25"),
                          ("r_dagger", [0.0] * 9, r"r_dagger \(R_dagger\) must have 10"),
                          ("eta", math.nan, "eta must be a finite number in"), ("eta", -1.0, r"eta must be a finite number in \[0, 100\]"),
                          ("omega", 0.0, r"omega must be a finite number in \[0.001"), ("n", 2.0, "n must be an integer"),
                          ("stiffness_skew", [math.inf] * 25, "stiffness_skew Λ contains NaN")]:
        h = dict(g, **{key: bad})
        with pytest.raises(GainError, match=msg):
            EntrainmentGains.from_parameters(h)
    h = dict(g)
    del h["k_c"]
    with pytest.raises(GainError, match="missing gains: k_c"):
        EntrainmentGains.from_parameters(h)


def _scaled(values, factor):
    return [factor * x for x in values]


@pytest.mark.parametrize("change,names", [
    ({"v_o": -1.0}, "v_o must be a finite number in"),
    ({"v_o": 1e308}, "v_o must be a finite number in"),
    ({"v_o": 0.25}, "rho_o = .* is not the critical damping"),  # v_o alone: the rest is not its oscillation
    ({"k_c": -1.0}, "no natural oscillation"),
    ({"k_c": 1e308}, "k_c must be a finite number in"),
    ({"rho_o": 1e308}, "rho_o must be a finite number in"),
    ({"rho_o": -1e308}, "rho_o must be a finite number in"),
    ({"omega": 50.0, "rho_o": 100.0}, "rho_o = 100 is not the critical damping"),
    ("J", r"inertia \(J\) is not the body's"),
    ("-B", r"actuation \(B\) is not the body's"),
    ("Lam", r"stiffness_skew \(Lam\) is not the body's"),
    ({"r_dagger": [0.0] * 10}, r"r_dagger \(R†\) must be a finite non-zero"),
    ("R_huge", r"r_dagger \(R†\) must be a finite non-zero"),  # found by the fuzz: its norm overflowed and passed
])
def test_gain_sets_that_would_destroy_the_plant_are_refused(body, change, names):
    """Issue 10: each of these was accepted and left the plant non-finite; each is refused, naming the gain."""
    from fliptail_control.theory.law import check_gains

    g = design_amplitude(body, 0.3).gains().as_parameters()
    if change == "J":
        change = {"inertia": _scaled(g["inertia"], 1e300)}
    elif change == "-B":
        change = {"actuation": _scaled(g["actuation"], -1.0)}
    elif change == "Lam":
        change = {"stiffness_skew": _scaled(g["stiffness_skew"], 1e300)}
    elif change == "R_huge":
        change = {"r_dagger": [5.5e299 if k == 3 else x for k, x in enumerate(g["r_dagger"])]}
    with pytest.raises(GainError, match=names):
        check_gains(EntrainmentGains.from_parameters(dict(g, **change)), body.model())


def test_a_consistent_gain_set_passes_and_names_its_amplitude(body):
    from fliptail_control.theory.design import design_stiffness
    from fliptail_control.theory.law import check_gains

    for d in (design_amplitude(body, 0.3), design_stiffness(body, 0.26, 1.25)):
        assert check_gains(d.gains(), body.model()) == pytest.approx(d.alpha, rel=1e-9)
