"""The oscillation law (12) leaves in a world whose body is not its model.

Law (12) is built on the model's J_m, Λ_m (and k_c, v_o). In a world with J_w, D_w = μ_w J_w, K_w(v) = K_o,w + v Λ_w
the closed loop (1) reads

    J_w θ'' = (ε J_m − μ_w J_w) θ' − K_eff θ,   K_eff = K_o,w + v Λ_w − (v − v_o) Λ_m + K_c,  K_c = B diag(k_c + k_c,i) Bᵀ.

The model's skew Λ_m is cancelled, the world's is not. Over a steady gait, take v at its mean v̄ and ε at a
constant (‖R†θ'‖ is constant when the gait lies in the plane R† projects on; it ripples at 2ω as far as the
world's mode leaves that plane). Then θ = Re[z e^{jωt}] needs

    (−ω² J_w − jω (ε J_m − μ_w J_w) + K_eff) z = 0,

two real conditions (det = 0) for the two unknowns ε and ω, solved by Newton from the design's (ρ_o, ω_o); z is
the null vector, phase reference ∠z_n = 0 as in :class:`~fliptail_control.theory.oscillation.NaturalOscillation`.
With J_w = J_m this is the eigenvector of J⁻¹K_eff whose eigenvalue is ω² + j(ε − μ)ω.

The robustness map uses it to say whether a shape error against the design is the world's own mode (predicted)
or something the mean-value picture does not explain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fliptail_control.theory.oscillation import ComplexArray
from fliptail_sim.model import LocomotorModel
from fliptail_sim.validation import FliptailError


@dataclass(frozen=True)
class WorldMode:
    """The steady oscillation of the mean-value closed loop: frequency (rad/s), the constant ε, the unit-tail shape
    z (z_n = 1)."""

    omega: float
    epsilon: float
    z: ComplexArray

    @property
    def amplitude_ratios(self) -> np.ndarray:
        """|z_i / z_n|."""
        return np.abs(self.z)

    @property
    def phases(self) -> np.ndarray:
        """∠z_i in [0, 2π), ∠z_n = 0."""
        return np.mod(np.angle(self.z), 2 * math.pi)


def _companion(J_w: np.ndarray, J_m: np.ndarray, mu_w: float, K_eff: np.ndarray, eps: float) -> np.ndarray:
    """x' = A x for x = (θ, θ') of the mean-value loop at a constant ε."""
    n = J_w.shape[0]
    Ji = np.linalg.inv(J_w)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -Ji @ K_eff
    A[n:, n:] = Ji @ (eps * J_m - mu_w * J_w)
    return A


def world_mode(world: LocomotorModel, model: LocomotorModel, v_o: float, k_c: float, v_mean: float, omega_o: float,
               rho_o: float, stages: int = 20, k_c_motor: tuple[float, ...] = ()) -> WorldMode:
    """The module's mode, continued from the design's. With the world equal to the model and v̄ = v_o the loop's
    pole pair ±jω_o is neutral at ε = ρ_o (the natural oscillation, Lemma 3.1). The world's J, μ, K_o, Λ and v̄ are
    moved there from the model's in ``stages`` equal steps; at each the pair is followed to the imaginary axis in
    ε (secant iterations from the previous stage's ε, the pole nearest the previous jω). That is the mode the law,
    started on the design's, keeps; another pair may also be neutral at some ε, but not this branch.

    Raises FliptailError when the branch leaves the imaginary axis for good (no steady gait continues the design's)
    or an input is not finite (a run too irregular to have a mean speed)."""
    for name, value in (("v_o", v_o), ("k_c", k_c), ("the mean speed", v_mean), ("ω_o", omega_o), ("ρ_o", rho_o)):
        if not math.isfinite(value):
            raise FliptailError(f"the mismatched loop's mode needs a finite {name}, got {value}")
    omega, eps = float(omega_o), float(rho_o)
    BBt = model.compensation_matrix(k_c, k_c_motor)  # K_c = B diag(k_c + k_c,i) Bᵀ
    vec = np.zeros(2 * world.n, dtype=complex)
    for k in range(1, stages + 1):
        f = k / stages
        J_w = model.J + f * (world.J - model.J)
        mu_w = model.mu + f * (world.mu - model.mu)
        v = v_o + f * (v_mean - v_o)
        K_w = (model.K_o + f * (world.K_o - model.K_o)) + v * (model.Lam + f * (world.Lam - model.Lam))
        K_eff = K_w - (v - v_o) * model.Lam + BBt
        found = _neutral(J_w, model.J, mu_w, K_eff, omega, eps)
        if found is None:
            raise FliptailError(f"the design's mode does not continue to this world: its pole pair leaves the imaginary "
                                f"axis {100 * f:.0f} % of the way from the model (at ω = {omega:.4g} rad/s, ε = {eps:.4g})")
        omega, eps, vec = found
    z = vec[: world.n]
    return WorldMode(omega, eps, z / z[-1])


def _neutral(J_w: np.ndarray, J_m: np.ndarray, mu_w: float, K_eff: np.ndarray, omega0: float,
             eps0: float) -> tuple[float, float, np.ndarray] | None:
    """The pole pair near +jω0 followed in ε (secant, from ε0) to the imaginary axis: (ω, ε, eigenvector), or None."""
    target = 1j * omega0

    def pole(eps: float) -> tuple[complex, np.ndarray]:
        lam, vec = np.linalg.eig(_companion(J_w, J_m, mu_w, K_eff, eps))
        i = int(np.argmin(np.abs(lam - target)))
        return complex(lam[i]), vec[:, i]

    e0, e1 = eps0, eps0 + 1e-3 * max(1.0, abs(eps0))
    g0, g1 = pole(e0)[0].real, pole(e1)[0].real
    for _ in range(100):
        if g1 == g0:
            break
        e0, e1 = e1, e1 - g1 * (e1 - e0) / (g1 - g0)
        g0, g1 = g1, pole(e1)[0].real
        if abs(e1 - e0) <= 1e-13 * max(1.0, abs(e1)):
            break
    s, vec = pole(e1)
    if not (math.isfinite(e1) and abs(s.real) <= 1e-9 * abs(s) and s.imag > 0):
        return None
    return float(s.imag), float(e1), vec
