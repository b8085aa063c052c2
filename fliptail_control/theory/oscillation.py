"""Natural oscillation of the frozen system (Section III: Lemma 3.1, Theorem 3.1).

With v ≡ v_o and damping compensation u = ρ J θ', (1) becomes

    J θ'' + (μ − ρ) J θ' + K(v_o) θ = 0                                 (6)

and the critical damping is

    ρ_o = min over λ ∈ eig(M(v_o)) of  μ + Im(λ)/√Re(λ)                 (5)

The minimiser λ_o gives ω = √Re(λ_o) and the mode shape z (its right eigenvector); the natural
oscillation is ϑ(t) = Re[z e^{jωt}] (3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fliptail_sim.model import LocomotorModel
from fliptail_sim.validation import FliptailError, FloatArray, ModelError, finite, in_range

ComplexArray = NDArray[np.complexfloating[Any, Any]]


class Stability(str, Enum):
    """Stability of (6) for a given damping compensation ρ (Lemma 3.1)."""

    STABLE = "stable"
    MARGINAL = "marginal"
    UNSTABLE = "unstable"


#: The largest amplitude ‖z‖ the library takes (rad): beyond it the quadratic terms of (9) overflow a double.
MAX_AMPLITUDE = 1e3


def _check_amplitude(alpha: float) -> float:
    return in_range("amplitude α = ‖z‖", alpha, 0.0, MAX_AMPLITUDE, "rad", lo_open=True)


def _check_speed(v_o: float) -> float:
    return finite("v_o", v_o, "m/s")


@dataclass(frozen=True)
class NaturalOscillation:
    """The natural oscillation ϑ(t) = Re[z e^{jωt}] at v_o (Definition 3.1, Lemma 3.1).

    ``z`` has norm α and phase reference ∠z_n = 0; ``ell`` is the left eigenvector of M(v_o) for
    λ_o (ℓ* M = λ_o ℓ*) scaled so that ℓ* z = 1 (Theorem 4.1).
    """

    v_o: float
    mu: float
    lambda_o: complex
    rho_o: float
    z: ComplexArray
    ell: ComplexArray
    eigenvalues: ComplexArray

    @property
    def n(self) -> int:
        """Joints per chain."""
        return int(self.z.size)

    @property
    def omega(self) -> float:
        """Natural frequency ω = √Re(λ_o), rad/s."""
        return math.sqrt(self.lambda_o.real)

    @property
    def period(self) -> float:
        """Period 2π/ω of the natural oscillation, s."""
        return 2.0 * math.pi / self.omega

    @property
    def alpha(self) -> float:
        """Amplitude α = ‖z‖ (rad)."""
        return float(np.linalg.norm(self.z))

    @property
    def mode_shape(self) -> ComplexArray:
        """Unit-norm mode shape z/α."""
        return self.z / self.alpha

    @property
    def amplitudes(self) -> FloatArray:
        """|z_i| in rad."""
        return np.abs(self.z)

    @property
    def phases(self) -> FloatArray:
        """∠z_i in rad, in [0, 2π), with ∠z_n = 0."""
        return np.mod(np.angle(self.z), 2.0 * math.pi)

    @property
    def R(self) -> FloatArray:
        """R = [Im z, Re z] (Section IV)."""
        return np.column_stack([self.z.imag, self.z.real])

    @property
    def R_dagger(self) -> FloatArray:
        """R† = 2 [Im ℓ, Re ℓ]ᵀ (12); R† R = I₂."""
        return 2.0 * np.vstack([self.ell.imag, self.ell.real])

    def with_amplitude(self, alpha: float) -> NaturalOscillation:
        """The same oscillation scaled to ‖z‖ = α (ℓ scales as 1/α)."""
        s = _check_amplitude(alpha) / self.alpha
        return NaturalOscillation(self.v_o, self.mu, self.lambda_o, self.rho_o, self.z * s, self.ell / s, self.eigenvalues)

    def profile(self, t: float | FloatArray) -> FloatArray:
        """ϑ(t) = Re[z e^{jωt}] (3); shape (n,) for scalar t, (len(t), n) for an array."""
        tt = np.asarray(t, dtype=float)
        out = np.real(np.multiply.outer(np.exp(1j * self.omega * tt), self.z))
        return out


def critical_damping(model: LocomotorModel, v_o: float) -> tuple[float, complex]:
    """ρ_o and its minimiser λ_o from (5); checks Assumption 2.1 at v_o."""
    v_o = _check_speed(v_o)
    eig = model.check_assumption(v_o)
    return model.mu + float(eig.scores[eig.index]), complex(eig.eigenvalues[eig.index])


def natural_oscillation(model: LocomotorModel, v_o: float, alpha: float = 1.0) -> NaturalOscillation:
    """The natural oscillation at v_o with amplitude α (Lemma 3.1, Theorem 3.1).

    Parameters
    ----------
    model : the locomotor (for a stiffness-compensated design pass
        ``model.with_stiffness_compensation(k_c)``).
    v_o : the velocity that freezes (1), m/s.
    alpha : ‖z‖ in rad; the consistent value comes from
        :func:`fliptail_control.consistency.consistency_amplitude`.

    Raises
    ------
    AssumptionViolation : Assumption 2.1 fails at v_o.
    FliptailError : v_o or α not finite, α ≤ 0.
    """
    v_o = _check_speed(v_o)
    alpha = _check_amplitude(alpha)
    eig = model.check_assumption(v_o)
    i = eig.index
    lam = complex(eig.eigenvalues[i])
    z = eig.right[:, i].astype(complex)
    z = z / np.linalg.norm(z)
    z = z * np.exp(-1j * np.angle(z[-1]))  # phase reference φ_n = 0
    z = alpha * z
    ell = eig.left[:, i].astype(complex)  # scipy: ell^H M = λ ell^H
    ell = ell / np.conj(np.vdot(ell, z))  # ℓ* z = 1
    return NaturalOscillation(
        v_o=v_o,
        mu=model.mu,
        lambda_o=lam,
        rho_o=model.mu + float(eig.scores[i]),
        z=z,
        ell=ell,
        eigenvalues=eig.eigenvalues,
    )


def hurwitz_margin(lam: complex) -> float:
    """|Im λ|/√Re λ: by Lemma 6.1, s² + c s + λ is Hurwitz iff c exceeds this (Re λ > 0)."""
    lam = complex(lam)
    if not lam.real > 0.0:
        raise FliptailError(f"Lemma 6.1 needs Re(λ) > 0, got λ = {lam}")
    return abs(lam.imag) / math.sqrt(lam.real)


def damped_system_poles(model: LocomotorModel, v_o: float, rho: float) -> ComplexArray:
    """Characteristic roots of (6): eigenvalues of [[0, I], [−M(v_o), −(μ − ρ) I]]."""
    n = model.n
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -model.M(_check_speed(v_o))
    A[n:, n:] = -(model.mu - float(rho)) * np.eye(n)
    poles: ComplexArray = np.linalg.eigvals(A).astype(complex)
    return poles


def damped_stability(model: LocomotorModel, v_o: float, rho: float, tol: float = 1e-7) -> Stability:
    """Stability of (6) for damping compensation ρ, from its characteristic roots.

    Lemma 3.1 predicts: stable for ρ < ρ_o, marginal at ρ = ρ_o, unstable for ρ > ρ_o. This
    function does not use ρ_o; it classifies the roots of (6) directly (a root with real part
    within ``tol`` of zero counts as on the axis).
    """
    finite("ρ", rho, "1/s", ModelError)
    re = damped_system_poles(model, v_o, rho).real
    if re.max() > tol:
        return Stability.UNSTABLE
    if re.max() >= -tol:
        return Stability.MARGINAL
    return Stability.STABLE
