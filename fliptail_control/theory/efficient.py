"""The efficient natural oscillation (issue 20, item 4): the per-joint stiffness compensation whose natural
oscillation swims a speed with the least power.

The design card's k_c generalised to one gain per motor, K_c = B diag(k_c,1 … k_c,n) Bᵀ, moves the closed-loop
stiffness from K_o to K_o + K_c (PAPER-NOTES item 4, joint by joint). Each K_c has its natural oscillation at v_o
(Lemma 3.1) and its consistent amplitude α (v_o = f(v_o, α), Theorem 3.1); law (12) entrains the body to it, an
autonomous limit cycle, not a tracked trajectory. The compensation is a spring, so it does no net work over a
period: the actuators' average power is that of the gait on the uncompensated body,
:func:`~fliptail_control.theory.least_power.average_power` (P). This module minimises (P) over the joints'
closed-loop stiffnesses k_o x_i (x_i ≥ 0: a joint spring cancelled at most, never made negative: Assumption 2.1
allows some negative ones, and they reach 1.46 × the floor at 0.3 m/s on the model, but with the head spring at
−4.5 k_o the exact body's first joint runs away within 5 s, README) by Nelder-Mead from the uncompensated body
(x = 1), restarted once from where it stopped (a simplex that collapsed early starts afresh there), and reports the
result beside the floor of :func:`~fliptail_control.theory.least_power.power_floor`. Starts at x = 0.8 and 1.2
(Nelder-Mead from each) found the same optimum at 0.2 and 0.3 m/s to 1e-9 in 2.4-2.5 times the evaluations. The
designer's ``efficient`` strategy (:func:`~fliptail_control.theory.design.design_efficient`) is this search, about
400-500 evaluations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from fliptail_control.theory.consistency import consistency_amplitude
from fliptail_control.theory.least_power import LeastPowerGait, average_power, power_floor
from fliptail_control.theory.oscillation import NaturalOscillation, natural_oscillation
from fliptail_sim.fliptail import STIFFNESS_PER_KAPPA, FliptailParameters
from fliptail_sim.model import LocomotorModel
from fliptail_sim.validation import FliptailError, FloatArray, positive

__all__ = ["EfficientOscillation", "compensated", "efficient_oscillation", "oscillation_power"]


def compensated(model: LocomotorModel, k_c: FloatArray) -> LocomotorModel:
    """The closed-loop body K_o + B diag(k_c) Bᵀ (one compensation gain per motor, N·m/rad)."""
    k = np.asarray(k_c, dtype=float)
    if k.shape != (model.B.shape[1],):
        raise FliptailError(f"k_c must be {model.B.shape[1]} finite gains, one per motor, got {k!r}")
    return model.with_stiffness_compensation(0.0, k)


def oscillation_power(model: LocomotorModel, k_c: FloatArray, speed: float, alpha_max: float = 3.0,
                      method: str = "exact") -> tuple[NaturalOscillation, float]:
    """The consistent natural oscillation of the compensated body at ``speed`` and the average power (W) the
    actuators spend on it (P)."""
    body = compensated(model, k_c)
    alpha = consistency_amplitude(body, speed, method, alpha_max=alpha_max)
    osc = natural_oscillation(body, speed, alpha)
    return osc, average_power(model, osc.z, osc.omega)


@dataclass(frozen=True)
class EfficientOscillation:
    """The least-power natural oscillation found, its per-motor compensation and the floor it is measured against."""

    speed: float
    k_c: FloatArray  # per motor, N·m/rad
    stiffness_factors: FloatArray  # closed-loop joint stiffness over the body's k_o
    oscillation: NaturalOscillation
    power: float  # W, (P)
    uncompensated_power: float  # W: the body's own natural oscillation at this speed
    floor: LeastPowerGait
    evaluations: int

    @property
    def over_floor(self) -> float:
        """Power over the least-power harmonic gait's at the same speed."""
        return self.power / self.floor.power

    def summary(self) -> dict[str, object]:
        """A JSON-ready description (SI units, angles in degrees)."""
        o = self.oscillation
        return {"speed": self.speed, "k_c": self.k_c.tolist(), "stiffness_factors": self.stiffness_factors.tolist(),
                "alpha": o.alpha, "omega": o.omega, "amplitudes_deg": np.degrees(o.amplitudes).tolist(),
                "phases_deg": np.degrees(o.phases).tolist(), "power_w": self.power,
                "uncompensated_power_w": self.uncompensated_power, "floor_power_w": self.floor.power,
                "floor_omega": self.floor.omega, "over_floor": self.over_floor, "evaluations": self.evaluations}


def efficient_oscillation(body: FliptailParameters, speed: float, alpha_max: float = 3.0,
                          max_evaluations: int = 1500, method: str = "exact") -> EfficientOscillation:
    """The per-motor compensation whose consistent natural oscillation at ``speed`` needs the least power (module
    docstring). Raises :class:`~fliptail_control.theory.errors.InfeasibleTarget` when the body's own natural
    oscillation cannot reach ``speed`` (the search starts there)."""
    speed = positive("speed", speed, "m/s")
    model = body.model()
    k_o = STIFFNESS_PER_KAPPA * body.kappa
    n = body.n
    _, p_own = oscillation_power(model, np.zeros(n), speed, alpha_max, method)

    def gains(s: FloatArray) -> FloatArray:
        return k_o * (np.asarray(s) ** 2 - 1.0)  # x_i = s_i² ≥ 0: a joint spring cancelled at most

    def power(s: FloatArray) -> float:
        try:
            return oscillation_power(model, gains(s), speed, alpha_max, method)[1]
        except FliptailError:
            return math.inf

    best = None
    evaluations = 0
    start = np.ones(n)  # the body's own oscillation, which swims
    for _ in range(2):  # from x = 1, then restarted where it stopped
        res = minimize(power, start, method="Nelder-Mead",
                       options={"maxfev": max_evaluations // 2, "xatol": 1e-4, "fatol": 1e-9 * p_own})
        evaluations += int(res.nfev)
        if math.isfinite(res.fun) and (best is None or res.fun < best.fun):
            best = res
        start = np.asarray(res.x) if best is None else np.asarray(best.x)
    assert best is not None  # the start swims, so Nelder-Mead keeps a finite best
    k_c = gains(best.x)
    osc, p = oscillation_power(model, k_c, speed, alpha_max, method)
    return EfficientOscillation(speed, k_c, np.asarray(best.x) ** 2, osc, p, p_own, power_floor(model, speed),
                                evaluations)
