r"""The fully nonlinear fliptail (Section V.D), derived from the body description of Section V.A.

Model
-----
The head moves on the x axis; two mirror chains of n rigid links trail behind it. By the
mirror symmetry the y forces and moments of the two chains cancel at the head, and every
x force and every energy is doubled; so one chain with its own mass m = n m_o describes the
motion exactly (the factor 2 cancels). The head is a massless point (as in the paper's J and
m = n m_o). Generalised coordinates q = (x_o, θ_1..θ_n); θ_i is the angle between link i and
the negative x axis.

Geometry (exact). With c_k = cos θ_k, s_k = sin θ_k, the unit vector along link i (head to
tail) is e_i = (−c_i, s_i), its normal n_i = (s_i, c_i), and its centre

    p_i = (x_o − l_o (2 Σ_{k<i} c_k + c_i),  l_o (2 Σ_{k<i} s_k + s_i)).

Let W = Fᵀ (W_ik = 2 for k < i, 1 for k = i, 0 otherwise). Then

    ṗ_i,x = ẋ_o + l_o Σ_k W_ik s_k θ̇_k,      ṗ_i,y = l_o Σ_k W_ik c_k θ̇_k
    p̈_i   = (Jacobian) q̈ + a_i,   a_i,x = l_o Σ_k W_ik c_k θ̇_k²,   a_i,y = −l_o Σ_k W_ik s_k θ̇_k²

so with J_x = l_o W diag(s), J_y = l_o W diag(c) the Jacobian of p_i with respect to θ.

Kinetic and potential energy (one chain):

    T = ½ m_o Σ_i |ṗ_i|² + ½ (m_o l_o²/3) Σ_i θ̇_i²,      V = ½ k_o Σ_i (θ_i − θ_{i−1})² = ½ θᵀ K_o θ

(θ_0 = 0: the head does not rotate), hence the mass matrix

    M_xx = m,   M_xθ = m_o 1ᵀ J_x,   M_θθ = m_o (J_xᵀJ_x + J_yᵀJ_y) + (m_o l_o²/3) I
         = m_o l_o² (WᵀW ∘ cos(θ_i − θ_j)) + (m_o l_o²/3) I.

Resistive forces (Section V.A). The velocity of the centre of link i has the normal and
tangential components v_n = ṗ_i · n_i, v_t = ṗ_i · e_i; the force at the centre is
f_i = −μ_n v_n n_i − μ_t v_t e_i. A point at distance σ from the centre moves with the extra
normal velocity σ θ̇_i (since ė_i = θ̇_i n_i); the distributed normal force μ_n/(2 l_o) per unit
length then adds the moment −∫ μ_n/(2 l_o) σ² θ̇_i dσ = −μ_n l_o² θ̇_i / 3 about θ_i (its net force
is zero). The joints carry u = B τ (virtual work τᵀ Bᵀ δθ, since Bᵀθ are the joint angles).

Equations of motion (d'Alembert / Lagrange), exact:

    M(θ) q̈ = [Σ_i f_i,x − m_o Σ_i a_i,x ;
              J_xᵀ f_x + J_yᵀ f_y − (μ_n l_o²/3) θ̇ − m_o (J_xᵀ a_x + J_yᵀ a_y) − K_o θ + B τ]

Check against the bilinear model (tested numerically in test/test_nonlinear.py): at θ = 0,
M_xθ = 0 and M_θθ = J; ∂(θ̈)/∂θ = −J⁻¹(K_o + vΛ) with Λ = l_o(μ_n − μ_t)F (from
f_y ≈ −μ_n ṗ_y − (μ_n − μ_t) v θ); ∂(θ̈)/∂θ̇ = −(μ_n/m_o) I, i.e. D = (μ_n/m_o) J. The head
equation, expanded to second order in (θ, θ̇, θ̈), is v̇ = −(c + θᵀCθ)v − θ̇ᵀSθ̇ − θᵀSθ̈ − θ̇ᵀQθ
with c = μ_t/m_o, S = (l_o/n) diag(Fe), Q = (l_o/m)((μ_n − μ_t)F + μ_t diag(Fe)) as printed,
but C = (μ_n − μ_t) I/m (from f_x ≈ −v(μ_t + (μ_n − μ_t) θ_i²)), where the paper prints μ_n I/m.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fliptail_sim.fliptail import FliptailParameters, chain_matrices
from fliptail_sim.kernels import nonlinear_derivative, nonlinear_rk4
from fliptail_sim.model import FloatArray
from fliptail_sim.plant import SecondOrderPlant, rk4_steps
from fliptail_sim.state import dtheta, speed, state_size, theta


class NonlinearFliptail(SecondOrderPlant):
    """The exact fliptail equations above; state (θ, θ', v = ẋ_o, x_o), input τ (n joint torques)."""

    def __init__(self, params: FliptailParameters | None = None) -> None:
        p = params or FliptailParameters()
        self.params = p
        n = self.n = p.n
        F, B = chain_matrices(n)
        self.W = F.T.copy()
        self._lW = p.l_o * self.W
        self._ml2G = p.m_o * p.l_o**2 * (self.W.T @ self.W)
        self._I_link = p.m_o * p.l_o**2 / 3.0
        self._B = B
        self._K_o = p.k_o * (B @ B.T)
        self._m = n * p.m_o
        self._rot = p.mu_n * p.l_o**2 / 3.0
        self._M = np.zeros((n + 1, n + 1))
        self._M[0, 0] = self._m
        self._rhs = np.empty(n + 1)
        self._cols = np.empty((n, 4))
        self._f2 = np.empty((n, 2))
        self._lWT = self._lW.T.copy()
        self._colsum = self._lW.sum(axis=0)
        self._I_diag = self._I_link * np.eye(n)

    # -- pieces shared by the dynamics and the energy balance --------------------------
    def _kinematics(self, th: FloatArray, dth: FloatArray, v: float):
        c, s = np.cos(th), np.sin(th)
        Jx = self._lW * s  # l_o W diag(s)
        Jy = self._lW * c
        px = v + Jx @ dth
        py = Jy @ dth
        vn = px * s + py * c
        vt = -px * c + py * s
        return c, s, Jx, Jy, vn, vt

    def mass_matrix(self, th: FloatArray) -> FloatArray:
        """M(θ) of (x_o, θ)."""
        n = self.n
        c, s = np.cos(th), np.sin(th)
        M = self._M.copy()
        M[0, 0] = self._m
        row = self.params.m_o * (self._lW * s).sum(axis=0)
        M[0, 1:] = row
        M[1:, 0] = row
        M[1:, 1:] = self._ml2G * (np.outer(c, c) + np.outer(s, s)) + self._I_link * np.eye(n)
        return M

    def accelerations(self, state: FloatArray, tau: FloatArray) -> tuple[FloatArray, float]:
        """(θ'', v') at ``state`` under τ: one (n+1) x (n+1) solve of the equations above.

        J_x = l_o W diag(s) and J_y = l_o W diag(c) are never formed: J_xᵀa = s ∘ (l_o Wᵀ a), and the
        four products with l_o W (velocities and centripetal terms) are one matrix product.
        """
        n = self.n
        p = self.params
        th = state[:n]
        dth = dtheta(state, n)
        v = speed(state, n)
        c, s = np.cos(th), np.sin(th)
        w2 = dth * dth
        cols = self._cols
        cols[:, 0] = s * dth
        cols[:, 1] = c * dth
        cols[:, 2] = c * w2
        cols[:, 3] = s * w2
        prod = self._lW @ cols  # ṗ_x − v, ṗ_y, a_x, −a_y
        px = v + prod[:, 0]
        py = prod[:, 1]
        vn = px * s + py * c
        vt = py * s - px * c
        mo = p.m_o
        fx = -p.mu_n * vn * s + p.mu_t * vt * c - mo * prod[:, 2]
        fy = -p.mu_n * vn * c - p.mu_t * vt * s + mo * prod[:, 3]
        f2 = self._f2
        f2[:, 0] = fx
        f2[:, 1] = fy
        gen = self._lWT @ f2
        M = self._M
        row = mo * s * self._colsum
        M[0, 1:] = row
        M[1:, 0] = row
        M[1:, 1:] = self._ml2G * np.cos(th[:, None] - th) + self._I_diag  # cos(θ_i − θ_j)
        rhs = self._rhs
        rhs[0] = fx.sum()
        rhs[1:] = s * gen[:, 0] + c * gen[:, 1] - self._rot * dth - self._K_o @ th + self._B @ tau
        qdd = np.linalg.solve(M, rhs)
        return qdd[1:], float(qdd[0])

    def prepared(self) -> tuple[Any, ...]:
        """(l_o W, its column sums, m_o l_o² WᵀW, I_link, K_o, B, m, m_o, μ_n, μ_t, μ_n l_o²/3): what the kernels take."""
        return self._kernel_args()

    def _kernel_args(self) -> tuple[Any, ...]:
        p = self.params
        return (self._lW, self._colsum, self._ml2G, self._I_link, self._K_o, self._B, self._m, p.m_o, p.mu_n, p.mu_t,
                self._rot)

    def derivative(self, state: FloatArray, tau: FloatArray) -> FloatArray:
        """x' = (θ', θ'', v', v), compiled (:func:`fliptail_sim.kernels.nonlinear_derivative`; numpy reference:
        :meth:`accelerations`)."""
        n = self.n
        out = np.empty(state_size(n))
        args = (np.asarray(state, dtype=float), np.asarray(tau, dtype=float), *self._kernel_args(),
                np.empty((n + 1, n + 1)), np.empty(n + 1), out)
        nonlinear_derivative(*args)
        return out

    def advance(self, state: FloatArray, tau: FloatArray, duration: float, step: float) -> FloatArray:
        """The state after ``duration`` s with τ held, in equal RK4 steps ≤ ``step`` (compiled: ``kernels.nonlinear_rk4``)."""
        k = rk4_steps(duration, step)
        if k == 0:
            return np.array(state, dtype=float)
        return nonlinear_rk4(np.asarray(state, dtype=float), np.asarray(tau, dtype=float), duration / k, k,
                             *self._kernel_args())

    def head_acceleration(self, th: FloatArray, dth: FloatArray, ddth: FloatArray, v: float) -> float:
        """ẍ_o from the x equation alone with θ'' given (the rectifier (2) of the exact body)."""
        p = self.params
        c, s, Jx, _Jy, vn, vt = self._kinematics(th, dth, v)
        fx = -p.mu_n * vn * s + p.mu_t * vt * c
        ax = self._lW @ (c * dth * dth)
        mo = p.m_o
        return float((fx.sum() - mo * ax.sum() - mo * (Jx @ ddth).sum()) / self._m)

    # -- energy balance ------------------------------------------------------------------
    def energy(self, state: FloatArray) -> float:
        """Stored energy T + V of one chain (J)."""
        n = self.n
        th = state[:n]
        qd = np.concatenate([[speed(state, n)], dtheta(state, n)])
        return float(0.5 * qd @ self.mass_matrix(th) @ qd + 0.5 * th @ self._K_o @ th)

    def power_in(self, state: FloatArray, tau: FloatArray) -> float:
        """Power of the joint torques, τᵀ Bᵀ θ' (W)."""
        n = self.n
        return float(np.asarray(tau) @ (self._B.T @ dtheta(state, n)))

    def power_dissipated(self, state: FloatArray) -> float:
        """Power taken by the resistive forces and moments, Σ μ_n v_n² + μ_t v_t² + μ_n l_o² θ'²/3 (W)."""
        n = self.n
        p = self.params
        _, _, _, _, vn, vt = self._kinematics(theta(state, n), dtheta(state, n), speed(state, n))
        dth = dtheta(state, n)
        return float(p.mu_n * vn @ vn + p.mu_t * vt @ vt + self._rot * dth @ dth)
