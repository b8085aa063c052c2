"""The general locomotor class of Section II: oscillation (1) and rectifier (2) equations.

    J θ'' + D θ' + K(v) θ = u,        u = B τ                          (1)
    v' + ξ(θ) v + φ(θ, θ', θ'') = 0                                     (2)
    D = μ J,   K(v) = K_o + v Λ
    ξ(θ) = c + θᵀ C θ,   φ = θ'ᵀ S θ' + θᵀ S θ'' + θ'ᵀ Q θ              (9)

The model is a plain value object; it imports nothing from ROS.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from fliptail_sim.validation import AssumptionViolation, FloatArray, ModelError, finite, square_matrix

__all__ = ["AssumptionViolation", "EigenData", "FloatArray", "LocomotorModel", "ModelError", "motor_gains", "spectrum"]

#: Relative tolerance used to decide that two eigenvalues (or two scores of (5)) coincide.
TIE_TOLERANCE = 1e-9
#: Spectra of M(v_o) a model keeps (:meth:`LocomotorModel.check_assumption`), cleared when full.
SPECTRA_KEPT = 4096
#: Closed-loop models (:meth:`LocomotorModel.with_stiffness_compensation`) a model keeps, one per gain set, each with its
#: own spectra: the last COMPENSATED_KEPT gain sets asked for.
COMPENSATED_KEPT = 64
#: What a model keeps beside its matrices (left out of its pickles).
_KEPT = frozenset({"_spectra", "_compensated", "_static_ok"})


def motor_gains(k_c_motor: Sequence[float] | FloatArray, n: int) -> FloatArray:
    """``k_c_motor`` as n finite per-motor gains (N·m/rad); empty means none (n zeros). ModelError otherwise."""
    k = np.asarray(k_c_motor, dtype=float).ravel()
    if k.size == 0:
        return np.zeros(n)
    if k.shape != (n,) or not np.all(np.isfinite(k)):
        raise ModelError(f"k_c_motor must be {n} finite gains in N·m/rad, one per motor (or none), got {k.tolist()!r}")
    return k


@dataclass(frozen=True)
class EigenData:
    """Spectrum of M(v_o) = J⁻¹K(v_o) with right and left eigenvectors (columns)."""

    eigenvalues: NDArray[np.complex128]
    right: NDArray[np.complex128]
    left: NDArray[np.complex128]
    scores: FloatArray  # Im(λ)/√Re(λ), the objective of (5) without μ
    index: int  # position of the minimiser λ_o


@dataclass(frozen=True)
class LocomotorModel:
    """Matrices of (1), (2) and (9). ``n`` is the number of shape variables θ.

    Parameters
    ----------
    J : inertia, symmetric positive definite (Assumption 2.1(a)).
    mu : the scalar with D = μ J (Assumption 2.1(b)).
    K_o : body stiffness (symmetric positive definite).
    Lam : skewed stiffness Λ, so that K(v) = K_o + v Λ.
    B : actuation matrix, u = B τ; must be invertible for τ = B⁻¹u.
    c, C, S, Q : coefficients of ξ and φ in (9).
    """

    J: FloatArray
    mu: float
    K_o: FloatArray
    Lam: FloatArray
    B: FloatArray
    c: float
    C: FloatArray
    S: FloatArray
    Q: FloatArray
    _J_inv: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        J = square_matrix("J", self.J, None, ModelError)
        n = J.shape[0]
        if n < 2:
            raise ModelError(f"the model needs at least 2 shape variables, got {n}")
        set_ = object.__setattr__
        set_(self, "J", J)
        for name in ("K_o", "Lam", "B", "C", "S", "Q"):
            set_(self, name, square_matrix(name, getattr(self, name), n, ModelError))
        set_(self, "mu", finite("mu", self.mu, error=ModelError))
        set_(self, "c", finite("c", self.c, error=ModelError))
        if abs(np.linalg.det(self.B)) < 1e-300 or np.linalg.cond(self.B) > 1e12:
            raise ModelError("B must be invertible (τ = B⁻¹u)")
        try:
            J_inv = np.linalg.inv(J)
        except np.linalg.LinAlgError as exc:
            raise ModelError("J must be invertible") from exc
        J_inv.setflags(write=False)
        set_(self, "_J_inv", J_inv)

    @property
    def n(self) -> int:
        """Joints per chain."""
        return int(self.J.shape[0])

    @property
    def D(self) -> FloatArray:
        """Damping matrix D = μ J (Assumption 2.1(b))."""
        return self.mu * self.J

    @property
    def J_inv(self) -> FloatArray:
        """J⁻¹, computed once."""
        return self._J_inv

    def K(self, v: float) -> FloatArray:
        """Stiffness K(v) = K_o + v Λ."""
        return self.K_o + float(v) * self.Lam

    def __getstate__(self) -> dict[str, object]:
        """What a pickle carries: the matrices, not what this model keeps for its designs (its spectra of M(v_o), its
        closed-loop models), which a worker process builds again as it needs them."""
        return {k: v for k, v in self.__dict__.items() if k not in _KEPT}

    def M(self, v: float) -> FloatArray:
        """M(v) = J⁻¹ K(v) (Assumption 2.1(c)); an overflow gives a non-finite M, which its users refuse in words."""
        with np.errstate(over="ignore", invalid="ignore"):
            return self._J_inv @ self.K(v)

    def with_stiffness_compensation(self, k_c: float, k_c_motor: Sequence[float] | FloatArray = ()) -> LocomotorModel:
        """The closed-loop body under the extra term −B diag(k_c + k_c,i) Bᵀ θ in u: K_o → K_o + B diag(k_c + k_c,i) Bᵀ
        (the design card's k_c, the same on every motor, plus ``k_c_motor``, one gain per motor, none when empty;
        PAPER-NOTES item 4, motor by motor)."""
        k_c = finite("k_c", k_c, "N·m/rad", ModelError)
        k = motor_gains(k_c_motor, self.B.shape[1])
        if k_c == 0.0 and not k.any():
            return self  # no compensation: this model itself, with what it keeps (its spectra of M(v_o))
        # one closed-loop model per gain set, kept with this one (its matrices are read-only like this model's): the
        # designs at one κ_eff and several α (the twin's grid, a design path's amplitude knob) then share its spectra
        kept: dict[tuple[float, tuple[float, ...]], LocomotorModel] = self.__dict__.setdefault("_compensated", {})
        key = (k_c, tuple(k.tolist()))
        found = kept.get(key)
        if found is None:
            found = replace(self, K_o=self.K_o + self.compensation_matrix(k_c, k))
            if len(kept) >= COMPENSATED_KEPT:
                kept.clear()
            kept[key] = found
        return found

    def compensation_matrix(self, k_c: float, k_c_motor: Sequence[float] | FloatArray = ()) -> FloatArray:
        """K_c = B diag(k_c + k_c,i) Bᵀ (k_c B Bᵀ without per-motor gains), the stiffness the compensation adds."""
        k = motor_gains(k_c_motor, self.B.shape[1])
        if not k.any():
            return float(k_c) * (self.B @ self.B.T)
        return (self.B * (float(k_c) + k)) @ self.B.T

    def xi(self, theta: FloatArray) -> float:
        """ξ(θ) = c + θᵀ C θ (9)."""
        return float(self.c + theta @ self.C @ theta)

    def phi(self, theta: FloatArray, dtheta: FloatArray, ddtheta: FloatArray) -> float:
        """φ(θ, θ', θ'') = θ'ᵀ S θ' + θᵀ S θ'' + θ'ᵀ Q θ (9)."""
        return float(dtheta @ self.S @ dtheta + theta @ self.S @ ddtheta + dtheta @ self.Q @ theta)

    def check_assumption(self, v_o: float) -> EigenData:
        """Check Assumption 2.1 at v_o and return the spectrum of M(v_o).

        Raises
        ------
        AssumptionViolation
            naming the item that fails: (a) J not symmetric positive definite, (c) a repeated
            eigenvalue or one with non-positive real part, (d) a tie in the minimiser of
            Im(λ)/√Re(λ), (e) ξ(θ) = c + θᵀCθ not positive for all θ ≠ 0. (b) holds by
            construction (D is stored as μ). c = 0 (no drag on the straight body, μ_t = 0) is
            allowed when C is positive definite, as (e) only asks ξ(θ) > 0 for θ ≠ 0.
        """
        v_o = finite("v_o", v_o, "m/s", ModelError)
        if not self.__dict__.get("_static_ok", False):
            self._check_static()
            object.__setattr__(self, "_static_ok", True)  # J and C do not depend on v_o: checked once per model
        memo: dict[float, EigenData | tuple[str, str]] = self.__dict__.setdefault("_spectra", {})
        found = memo.get(v_o)
        if found is None:  # the matrices are read-only, so M(v_o)'s spectrum is one per v_o: the design's searches
            try:  # ask for the same v_o at many amplitudes
                found = spectrum(self.M(v_o), v_o)
            except AssumptionViolation as exc:  # and where it fails (at low v_o, on every grid of speeds) it fails again
                found = (exc.item, exc.reason)
            if len(memo) >= SPECTRA_KEPT:
                memo.clear()
            memo[v_o] = found
        if isinstance(found, tuple):
            raise AssumptionViolation(*found)
        return found

    def _check_static(self) -> None:
        """Assumption 2.1 (a) and (e): J symmetric positive definite, ξ(θ) = c + θᵀCθ positive (see
        :meth:`check_assumption`)."""
        J = self.J
        if not np.allclose(J, J.T, rtol=1e-12, atol=1e-15 * np.abs(J).max()):
            raise AssumptionViolation("a", "J is not symmetric")
        j_min = float(np.linalg.eigvalsh(J).min())
        if j_min <= 0.0:
            raise AssumptionViolation("a", f"J is not positive definite (smallest eigenvalue {j_min:.3g})")
        C = self.C
        if not np.allclose(C, C.T, rtol=1e-12, atol=1e-15 * max(np.abs(C).max(), 1e-300)):
            raise AssumptionViolation("e", "C is not symmetric")
        c_min = float(np.linalg.eigvalsh(C).min())
        # ξ(θ) = c + θᵀCθ > 0 for every θ ≠ 0: c ≥ 0 with C positive definite, or c > 0 with C ⪰ 0
        if self.c < 0.0:
            raise AssumptionViolation("e", f"ξ(0) = c must not be negative, got c = {self.c:.3g}")
        if c_min < 0.0:
            raise AssumptionViolation("e", f"C is not positive definite (smallest eigenvalue {c_min:.3g}), so ξ(θ) is not positive")
        if self.c == 0.0 and c_min <= 1e-14 * max(np.abs(C).max(), 1e-300):
            raise AssumptionViolation("e", "with c = 0, C must be positive definite for ξ(θ) > 0")


def spectrum(M: FloatArray, v_o: float) -> EigenData:
    """Eigen-decomposition of M(v_o) with the checks of Assumption 2.1(c) and (d)."""
    from scipy.linalg import eig

    if not np.all(np.isfinite(M)):
        raise ModelError(f"M(v_o) = J⁻¹K(v_o) at v_o = {v_o:g} is not finite: the body's parameters overflow a double")
    lam, left, right = eig(M, left=True, right=True)
    scale = max(float(np.abs(lam).max()), 1e-300)
    n = lam.size
    gaps = np.abs(lam[:, None] - lam[None, :]) + np.eye(n) * scale
    if gaps.min() <= TIE_TOLERANCE * scale:
        i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
        raise AssumptionViolation(
            "c", f"M(v_o) at v_o = {v_o:g} has a repeated eigenvalue {lam[i]:.6g} (and {lam[j]:.6g})"
        )
    if lam.real.min() <= 0.0:
        k = int(np.argmin(lam.real))
        raise AssumptionViolation(
            "c", f"eigenvalue {lam[k]:.6g} of M(v_o) at v_o = {v_o:g} has non-positive real part"
        )
    scores = lam.imag / np.sqrt(lam.real)
    order = np.argsort(scores)
    best, second = scores[order[0]], scores[order[1]]
    if second - best <= TIE_TOLERANCE * max(np.abs(scores).max(), 1.0):
        raise AssumptionViolation(
            "d",
            f"the minimiser of Im(λ)/√Re(λ) over the eigenvalues of M(v_o) at v_o = {v_o:g} is not "
            f"unique ({lam[order[0]]:.6g} and {lam[order[1]]:.6g} both give {best:.6g}); "
            "with all eigenvalues real there is no oscillation to entrain",
        )
    for a in (lam, left, right, scores):
        a.setflags(write=False)  # kept per v_o by the model: nobody may change it
    return EigenData(lam, right, left, scores, int(order[0]))
