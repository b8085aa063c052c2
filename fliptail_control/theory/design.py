"""A complete controller design for the fliptail: natural oscillation, consistency, gains.

Three ways to pick the operating point (Section V.B-C):

* ``amplitude`` strategy: the body's own stiffness, α solved from v_o = f(v_o, α) (Table I);
* ``stiffness`` strategy: α fixed, k_c solved so that the compensated body reaches v_o (Fig. 8);
* :func:`design_at_stiffness`: α and κ_eff fixed, v_o read off the intersection of Fig. 7;
* ``efficient`` strategy: one compensation gain per motor, K_c = B diag(k_c,i) Bᵀ, chosen so that the natural
  oscillation swims the target with the least power (:mod:`~fliptail_control.theory.efficient`, issue 20).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from fliptail_control.theory.consistency import (
    average_speed,
    average_speed_fbar,
    consistency_amplitude,
    consistent_speed,
    speed_function,
    stiffness_for_speed,
)
from fliptail_control.theory.law import EntrainmentGains, EntrainmentLaw, check_gains
from fliptail_control.theory.oscillation import NaturalOscillation, natural_oscillation
from fliptail_control.theory.strategies import STRATEGIES
from fliptail_sim.fliptail import STIFFNESS_PER_KAPPA, FliptailParameters
from fliptail_sim.model import LocomotorModel
from fliptail_sim.validation import AssumptionViolation, FliptailError, choice, increasing_pair, nonnegative, positive

#: Default range of closed-loop stiffness κ_eff the stiffness strategy may use.
DEFAULT_KAPPA_RANGE: tuple[float, float] = (0.5, 10.0)
#: Default largest amplitude α (rad) the amplitude strategy may use.
DEFAULT_ALPHA_MAX = 3.0


class DesignSummary(TypedDict):
    """What a design says of itself (SI units, angles in degrees); the designer's latched message carries it."""

    strategy: str
    method: str
    target_speed: float
    v_o: float
    predicted_speed: float
    predicted_speed_fbar: float
    kappa_body: float
    kappa_eff: float
    k_c: float
    k_c_motor: list[float]
    alpha: float
    alpha_exact: float | None
    alpha_fbar: float | None
    eta: float
    period_s: float
    omega: float
    rho_o: float
    lambda_o: list[float]
    phases_deg: list[float]
    amplitudes_deg: list[float]


@dataclass(frozen=True)
class Design:
    """A designed operating point and its gains: the natural oscillation of the compensated body
    K_o + B diag(k_c + k_c,i) Bᵀ (``k_c`` the same on every motor, ``k_c_motor`` one gain per motor, none when empty)."""

    body: FliptailParameters
    strategy: str
    target_speed: float
    k_c: float
    eta: float
    method: str
    oscillation: NaturalOscillation
    alpha_exact: float | None = None
    alpha_fbar: float | None = None
    k_c_motor: tuple[float, ...] = ()
    _model: LocomotorModel = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_model", self.body.model())

    @property
    def model(self) -> LocomotorModel:
        """The body's model (without compensation)."""
        return self._model

    @property
    def kappa_eff(self) -> float:
        """Closed-loop stiffness κ_eff = κ + k_c / 2.5e-4 (of the uniform k_c; the per-motor k_c,i come on top)."""
        return self.body.kappa + self.k_c / STIFFNESS_PER_KAPPA

    @property
    def alpha(self) -> float:
        """Amplitude α = ‖z‖ of the natural oscillation, rad."""
        return self.oscillation.alpha

    @property
    def compensated_model(self) -> LocomotorModel:
        """The closed-loop body K_o + B diag(k_c + k_c,i) Bᵀ (PAPER-NOTES item 4)."""
        return self._model.with_stiffness_compensation(self.k_c, self.k_c_motor)

    @property
    def predicted_speed(self) -> float:
        """f(v_o, α) of the design: the average speed the closed loop reaches (Theorem 4.1)."""
        return average_speed(self.compensated_model, self.oscillation.v_o, self.alpha, self.oscillation)

    @property
    def predicted_speed_fbar(self) -> float:
        """f̄(v_o, α) of the design (10)."""
        return average_speed_fbar(self.compensated_model, self.oscillation.v_o, self.alpha, self.oscillation)

    def gains(self) -> EntrainmentGains:
        """Law (12)'s gain set for this design."""
        return EntrainmentGains.from_design(self._model, self.oscillation, self.eta, self.k_c, self.k_c_motor)

    def law(self) -> EntrainmentLaw:
        """Law (12) with this design's gains."""
        return EntrainmentLaw(self.gains())

    def summary(self) -> DesignSummary:
        """A JSON-ready description (SI units, angles in degrees)."""
        o = self.oscillation
        return {
            "strategy": self.strategy,
            "method": self.method,
            "target_speed": self.target_speed,
            "v_o": o.v_o,
            "predicted_speed": self.predicted_speed,
            "predicted_speed_fbar": self.predicted_speed_fbar,
            "kappa_body": self.body.kappa,
            "kappa_eff": self.kappa_eff,
            "k_c": self.k_c,
            "k_c_motor": list(self.k_c_motor) or [0.0] * self.body.n,
            "alpha": self.alpha,
            "alpha_exact": self.alpha_exact,
            "alpha_fbar": self.alpha_fbar,
            "eta": self.eta,
            "period_s": o.period,
            "omega": o.omega,
            "rho_o": o.rho_o,
            "lambda_o": [o.lambda_o.real, o.lambda_o.imag],
            "phases_deg": np.degrees(o.phases).tolist(),
            "amplitudes_deg": np.degrees(o.amplitudes).tolist(),
        }


def _alphas(model: LocomotorModel, v_o: float, alpha_max: float) -> tuple[float | None, float | None]:
    out: list[float | None] = []
    for m in ("exact", "fbar"):
        try:
            out.append(consistency_amplitude(model, v_o, m, alpha_max))
        except FliptailError:
            out.append(None)
    return out[0], out[1]


def design_amplitude(
    body: FliptailParameters,
    v_o: float,
    eta: float = 2.0,
    method: str = "exact",
    alpha_max: float = DEFAULT_ALPHA_MAX,
    alpha: float | None = None,
    k_c: float = 0.0,
    both_alphas: bool = True,
    k_c_motor: tuple[float, ...] = (),
) -> Design:
    """Amplitude strategy: the stiffness fixed (the body's, or K_o + B diag(k_c + k_c,i) Bᵀ), α from v_o = f(v_o, α)
    (Theorem 3.1), or the given α.

    ``both_alphas`` also solves the other method's α for the summary (the exact root and f̄'s); the
    speed loop, which designs every few periods, skips it.

    Raises InfeasibleTarget when no α ≤ α_max is consistent, AssumptionViolation when
    Assumption 2.1 fails at v_o.
    """
    speed_function(method)
    v_o = positive("target speed", v_o, "m/s")
    eta = nonnegative("eta", eta)
    model = body.model().with_stiffness_compensation(k_c, k_c_motor)
    a_exact, a_fbar = _alphas(model, v_o, alpha_max) if both_alphas else (None, None)
    if alpha is None:
        alpha = consistency_amplitude(model, v_o, method, alpha_max)
        if method == "exact" and a_exact is None:
            a_exact = alpha
        elif method == "fbar" and a_fbar is None:
            a_fbar = alpha
    osc = natural_oscillation(model, v_o, positive("alpha", alpha, "rad"))
    return Design(body, "amplitude", v_o, float(k_c), eta, method, osc, a_exact, a_fbar, tuple(k_c_motor))


def design_stiffness(
    body: FliptailParameters,
    v_o: float,
    alpha: float,
    eta: float = 2.0,
    method: str = "exact",
    kappa_range: tuple[float, float] = DEFAULT_KAPPA_RANGE,
    k_c_motor: tuple[float, ...] = (),
    near_k_c: float | None = None,
) -> Design:
    """Stiffness strategy: α fixed, k_c such that K_o + k_c B Bᵀ reaches v_o (Figs. 7-8); with ``k_c_motor`` the
    uniform k_c is solved on top of those per-motor gains; ``near_k_c``: a k_c close to the answer, where the
    solve starts (:func:`~fliptail_control.theory.consistency.stiffness_for_speed`)."""
    v_o = positive("target speed", v_o, "m/s")
    alpha = positive("alpha", alpha, "rad")
    lo, hi = increasing_pair("kappa range", kappa_range)
    model = body.model().with_stiffness_compensation(0.0, k_c_motor)
    k_c = stiffness_for_speed(
        model, v_o, alpha, STIFFNESS_PER_KAPPA * (lo - body.kappa), STIFFNESS_PER_KAPPA * (hi - body.kappa), method,
        near=near_k_c,
    )
    osc = natural_oscillation(model.with_stiffness_compensation(k_c), v_o, alpha)
    return Design(body, "stiffness", v_o, k_c, float(eta), method, osc, k_c_motor=tuple(k_c_motor))


def design_efficient(body: FliptailParameters, v_o: float, eta: float = 2.0, method: str = "exact",
                     alpha_max: float = DEFAULT_ALPHA_MAX) -> Design:
    """Efficient strategy: the per-motor compensation k_c,i whose consistent natural oscillation swims v_o with
    the least power (:func:`~fliptail_control.theory.efficient.efficient_oscillation`); the uniform k_c is 0.
    Raises InfeasibleTarget when the body's own natural oscillation cannot reach v_o (the search starts there)."""
    from fliptail_control.theory.efficient import efficient_oscillation

    speed_function(method)
    v_o = positive("target speed", v_o, "m/s")
    eff = efficient_oscillation(body, v_o, alpha_max, method=method)
    return Design(body, "efficient", v_o, 0.0, float(nonnegative("eta", eta)), method, eff.oscillation,
                  k_c_motor=tuple(float(k) for k in eff.k_c))


def design_at_stiffness(
    body: FliptailParameters, kappa_eff: float, alpha: float, eta: float = 2.0, method: str = "exact",
    k_c_motor: tuple[float, ...] = (), near_speed: float | None = None,
) -> Design:
    """Fixed α and closed-loop κ_eff: v_o is the intersection of f(x, α) with y = x (Fig. 7); κ_eff is the uniform
    k_c's, on top of the per-motor ``k_c_motor``; ``near_speed``: a speed close to it, where the solve starts
    (:func:`~fliptail_control.theory.consistency.consistent_speed`)."""
    kappa_eff = positive("kappa_eff", kappa_eff, "")
    alpha = positive("alpha", alpha, "rad")
    k_c = STIFFNESS_PER_KAPPA * (kappa_eff - body.kappa)
    model = body.model().with_stiffness_compensation(k_c, k_c_motor)
    v_o = consistent_speed(model, alpha, method, near=near_speed)
    return Design(body, "stiffness", v_o, k_c, float(eta), method, natural_oscillation(model, v_o, alpha),
                  k_c_motor=tuple(k_c_motor))


__all__ = [
    "DEFAULT_ALPHA_MAX",
    "DEFAULT_KAPPA_RANGE",
    "STRATEGIES",
    "AssumptionViolation",
    "Design",
    "DesignSummary",
    "design_amplitude",
    "design_at_stiffness",
    "design_efficient",
    "design_from_gains",
    "design_from_settings",
    "design_stiffness",
]


def design_from_settings(
    body: FliptailParameters,
    target_speed: float,
    strategy: str,
    alpha: float,
    eta: float,
    method: str = "exact",
    kappa_range: tuple[float, float] = DEFAULT_KAPPA_RANGE,
    alpha_max: float = DEFAULT_ALPHA_MAX,
) -> Design:
    """The design the designer node and the controller's start-up compute from their parameters.

    ``amplitude``: α solved at the body's κ (``alpha`` unused); ``stiffness``: α fixed at
    ``alpha``, k_c solved within ``kappa_range``; ``efficient``: the per-motor compensation of least power, α up to
    ``alpha_max`` (``alpha`` unused).
    """
    if choice("strategy", strategy, STRATEGIES) == "amplitude":
        return design_amplitude(body, target_speed, eta, method, alpha_max)
    if strategy == "stiffness":
        return design_stiffness(body, target_speed, alpha, eta, method, kappa_range)
    if strategy == "efficient":
        return design_efficient(body, target_speed, eta, method, alpha_max)
    raise AssertionError("unreachable")


def design_from_gains(body: FliptailParameters, gains: EntrainmentGains, method: str = "exact") -> Design:
    """The design a gain set of law (12) is for: the natural oscillation of K(v_o) + B diag(k_c + k_c,i) Bᵀ at v_o
    with the amplitude its R† names (:func:`~fliptail_control.theory.law.check_gains` validates it first); per-motor
    gains name the efficient strategy, a uniform k_c the stiffness strategy, none the amplitude strategy."""
    alpha = check_gains(gains, body.model())
    osc = natural_oscillation(gains.compensated(body.model()), gains.v_o, alpha)
    per_motor = bool(gains.k_c_motor.any())
    strategy = "efficient" if per_motor else "amplitude" if gains.k_c == 0.0 else "stiffness"
    return Design(body, strategy, gains.v_o, gains.k_c, gains.eta, method, osc,
                  k_c_motor=tuple(float(k) for k in gains.k_c_motor) if per_motor else ())
