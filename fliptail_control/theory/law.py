"""The entrainment law (12) with the stiffness compensation term and ε of (15).

    u = ε(‖R† θ'‖) J θ' + K(v) θ − K(v_o) θ − k_c B Bᵀ θ,      τ = B⁻¹ u        (12)
    ε(x) = ρ_o + η (ω − x)                                                    (15)

(The OCR prints K(v) θ'; feedback linearisation needs K(v) θ, PAPER-NOTES.md item 3. The
k_c term moves the closed-loop stiffness from K_o to K_o + k_c B Bᵀ, item 4; ρ_o, ω and R†
then belong to the compensated body.)

Since K(v) − K(v_o) = (v − v_o) Λ, one evaluation is three small matrix-vector products on
matrices prepared once: no eigen-decomposition, no allocation beyond the result.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fliptail_control.theory.oscillation import NaturalOscillation
from fliptail_sim.model import LocomotorModel
from fliptail_sim.validation import FloatArray, GainError, finite, matrix

__all__ = ["GAIN_NAMES", "EntrainmentGains", "EntrainmentLaw", "GainError"]


#: Names of the gains, in the order of :meth:`EntrainmentGains.as_parameters`.
GAIN_NAMES: tuple[str, ...] = ("n", "J", "Lam", "B", "v_o", "k_c", "rho_o", "omega", "eta", "R_dagger")


def _matrix(name: str, values: Sequence[float] | FloatArray, rows: int, cols: int) -> FloatArray:
    return matrix(name, values, rows, cols, GainError).copy()


def _finite(name: str, value: object) -> float:
    return finite(name, value, error=GainError)


@dataclass(frozen=True)
class EntrainmentGains:
    """The complete gain set of (12): J, Λ, B, v_o, k_c, ρ_o, ω, η and R† (2 x n)."""

    J: FloatArray
    Lam: FloatArray
    B: FloatArray
    v_o: float
    k_c: float
    rho_o: float
    omega: float
    eta: float
    R_dagger: FloatArray

    @property
    def n(self) -> int:
        return int(self.J.shape[0])

    @classmethod
    def from_design(cls, body: LocomotorModel, osc: NaturalOscillation, eta: float, k_c: float = 0.0) -> EntrainmentGains:
        """Gains for the body ``body`` (uncompensated), the oscillation ``osc`` of the compensated
        body K_o + k_c B Bᵀ at v_o, and the slope η of ε (15)."""
        if osc.n != body.n:
            raise GainError(f"oscillation has {osc.n} joints, body has {body.n}")
        return cls.validated(
            J=body.J, Lam=body.Lam, B=body.B, v_o=osc.v_o, k_c=k_c, rho_o=osc.rho_o,
            omega=osc.omega, eta=eta, R_dagger=osc.R_dagger,
        )

    @classmethod
    def validated(cls, **g: Any) -> EntrainmentGains:
        """Check every gain (shapes against n = size of J, finiteness, η ≥ 0, ω > 0, B invertible)."""
        J = np.asarray(g["J"], dtype=float)
        n = round(math.sqrt(J.size)) if J.ndim < 2 else J.shape[0]
        if n < 2 or n * n != J.size:
            raise GainError(f"J must be an n x n matrix with n ≥ 2, got {J.size} entries")
        J = _matrix("J", J, n, n)
        if not np.allclose(J, J.T) or np.linalg.eigvalsh(J).min() <= 0:
            raise GainError("J must be symmetric positive definite")
        B = _matrix("B", g["B"], n, n)
        if np.linalg.cond(B) > 1e12:
            raise GainError("B must be invertible (τ = B⁻¹u)")
        eta = _finite("eta", g["eta"])
        if eta < 0:
            raise GainError(f"eta must be ≥ 0 (ε must be decreasing, Theorem 4.1), got {eta}")
        omega = _finite("omega", g["omega"])
        if omega <= 0:
            raise GainError(f"omega must be > 0 rad/s, got {omega}")
        return cls(
            J=J, Lam=_matrix("Lam", g["Lam"], n, n), B=B, v_o=_finite("v_o", g["v_o"]),
            k_c=_finite("k_c", g["k_c"]), rho_o=_finite("rho_o", g["rho_o"]), omega=omega, eta=eta,
            R_dagger=_matrix("R_dagger", g["R_dagger"], 2, n),
        )

    @classmethod
    def from_parameters(cls, params: Mapping[str, object]) -> EntrainmentGains:
        """From a flat mapping as produced by :meth:`as_parameters` (matrices row-major)."""
        missing = [k for k in GAIN_NAMES if k not in params]
        if missing:
            raise GainError(f"missing gains: {', '.join(missing)}")
        n = params["n"]
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise GainError(f"n must be an integer ≥ 2, got {n!r}")
        for name, size in (("J", n * n), ("Lam", n * n), ("B", n * n), ("R_dagger", 2 * n)):
            got = np.asarray(params[name]).size
            if got != size:
                raise GainError(f"{name} must have {size} entries for n = {n}, got {got}")
        return cls.validated(**{k: params[k] for k in GAIN_NAMES if k != "n"})

    def as_parameters(self) -> dict[str, object]:
        """Flat ROS-parameter form: floats and row-major float lists."""
        return {
            "n": self.n,
            "J": self.J.ravel().tolist(),
            "Lam": self.Lam.ravel().tolist(),
            "B": self.B.ravel().tolist(),
            "v_o": self.v_o,
            "k_c": self.k_c,
            "rho_o": self.rho_o,
            "omega": self.omega,
            "eta": self.eta,
            "R_dagger": self.R_dagger.ravel().tolist(),
        }


class EntrainmentLaw:
    """Law (12) as an object: ``torque(θ, θ', v)`` returns τ = B⁻¹u.

    Prepared once: P_J = B⁻¹J, P_Λ = B⁻¹Λ and B⁻¹ B Bᵀ = Bᵀ, so that
    τ = ε(‖R†θ'‖) P_J θ' + (v − v_o) P_Λ θ − k_c Bᵀ θ.
    """

    def __init__(self, gains: EntrainmentGains) -> None:
        self.gains = gains
        B_inv = np.linalg.inv(gains.B)
        self._PJ = B_inv @ gains.J
        self._PL = B_inv @ gains.Lam
        self._kBt = gains.k_c * gains.B.T
        self._Rd = gains.R_dagger
        self._rho_o = gains.rho_o
        self._omega = gains.omega
        self._eta = gains.eta
        self._v_o = gains.v_o
        self.n = gains.n

    def epsilon(self, x: float) -> float:
        """ε(x) = ρ_o + η(ω − x) (15)."""
        return self._rho_o + self._eta * (self._omega - x)

    def torque(self, theta: FloatArray, dtheta: FloatArray, v: float) -> FloatArray:
        """Joint torques τ = B⁻¹u of (12) at state (θ, θ', v)."""
        r = self._Rd @ dtheta
        eps = self._rho_o + self._eta * (self._omega - math.sqrt(r[0] * r[0] + r[1] * r[1]))
        return eps * (self._PJ @ dtheta) + (v - self._v_o) * (self._PL @ theta) - self._kBt @ theta

    def input(self, theta: FloatArray, dtheta: FloatArray, v: float) -> FloatArray:
        """u = B τ of (12)."""
        return self.gains.B @ self.torque(theta, dtheta, v)
