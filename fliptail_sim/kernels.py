"""Compiled inner loops (numba): the bilinear body (1)-(2) and its fixed-step RK4.

The numpy forms in :mod:`fliptail_sim.plant` are the reference; these compute the same
expressions in the same order, element by element, without a Python call per operation (a
5-link RK4 step costs about a microsecond instead of about a hundred). Compiled functions are
cached on disk (``cache=True``), so a process pays the compilation once per installation.

State x = (θ, θ', v, x_o), length 2n + 2; the matrices are those prepared by
:class:`~fliptail_sim.plant.BilinearPlant` (J⁻¹B, J⁻¹K_o, J⁻¹Λ, C, S, Q) and μ, c of (1), (9).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fliptail_sim.validation import FloatArray


@njit(cache=True)
def bilinear_derivative(x: FloatArray, tau: FloatArray, JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: float, c: float,
                        C: FloatArray, S: FloatArray, Q: FloatArray, out: FloatArray) -> None:
    """x' of (1)-(2) into ``out``:

        θ'' = J⁻¹B τ − μ θ' − J⁻¹K_o θ − v J⁻¹Λ θ                           (1), u = B τ, D = μ J
        v'  = −(c + θᵀCθ) v − (θ'ᵀSθ' + θᵀSθ'' + θ'ᵀQθ)                     (2), (9)
    """
    n = tau.shape[0]
    v = x[2 * n]
    for i in range(n):
        a = 0.0
        b = 0.0
        lam = 0.0
        for j in range(n):
            a += JB[i, j] * tau[j]
            b += JK[i, j] * x[j]
            lam += JL[i, j] * x[j]
        out[i] = x[n + i]
        out[n + i] = a - mu * x[n + i] - b - v * lam
    xi = 0.0
    sdd = 0.0
    sd = 0.0
    qd = 0.0
    for i in range(n):
        ci = 0.0
        si_d = 0.0
        si_dd = 0.0
        qi = 0.0
        for j in range(n):
            ci += C[i, j] * x[j]
            si_d += S[i, j] * x[n + j]
            si_dd += S[i, j] * out[n + j]
            qi += Q[i, j] * x[j]
        xi += x[i] * ci
        sd += x[n + i] * si_d
        sdd += x[i] * si_dd
        qd += x[n + i] * qi
    out[2 * n] = -(c + xi) * v - (sd + sdd + qd)
    out[2 * n + 1] = v


@njit(cache=True)
def bilinear_rk4(x0: FloatArray, tau: FloatArray, h: float, steps: int, JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: float,
                 c: float, C: FloatArray, S: FloatArray, Q: FloatArray) -> FloatArray:
    """``steps`` classical RK4 steps of length h with τ held (zero-order hold); returns the new state."""
    m = x0.shape[0]
    x = x0.copy()
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    y = np.empty(m)
    for _ in range(steps):
        bilinear_derivative(x, tau, JB, JK, JL, mu, c, C, S, Q, k1)
        for i in range(m):
            y[i] = x[i] + 0.5 * h * k1[i]
        bilinear_derivative(y, tau, JB, JK, JL, mu, c, C, S, Q, k2)
        for i in range(m):
            y[i] = x[i] + 0.5 * h * k2[i]
        bilinear_derivative(y, tau, JB, JK, JL, mu, c, C, S, Q, k3)
        for i in range(m):
            y[i] = x[i] + h * k3[i]
        bilinear_derivative(y, tau, JB, JK, JL, mu, c, C, S, Q, k4)
        for i in range(m):
            x[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return x


@njit(cache=True)
def nonlinear_derivative(x: FloatArray, tau: FloatArray, lW: FloatArray, colsum: FloatArray, ml2G: FloatArray, I_link: float,
                         K_o: FloatArray, B: FloatArray, m: float, m_o: float, mu_n: float, mu_t: float, rot: float,
                         M: FloatArray, rhs: FloatArray, out: FloatArray) -> None:
    """x' of the exact fliptail (:mod:`fliptail_sim.nonlinear`, the same expressions as its numpy
    ``accelerations``) into ``out``; ``M`` (n+1 x n+1) and ``rhs`` (n+1) are work arrays."""
    n = tau.shape[0]
    v = x[2 * n]
    c = np.empty(n)
    s = np.empty(n)
    for i in range(n):
        c[i] = math.cos(x[i])
        s[i] = math.sin(x[i])
    fx = np.empty(n)
    fy = np.empty(n)
    for i in range(n):
        p0 = 0.0  # ṗ_x − v
        p1 = 0.0  # ṗ_y
        p2 = 0.0  # a_x
        p3 = 0.0  # −a_y
        for k in range(n):
            w = lW[i, k]
            d = x[n + k]
            p0 += w * (s[k] * d)
            p1 += w * (c[k] * d)
            p2 += w * (c[k] * (d * d))
            p3 += w * (s[k] * (d * d))
        px = v + p0
        vn = px * s[i] + p1 * c[i]
        vt = p1 * s[i] - px * c[i]
        fx[i] = -mu_n * vn * s[i] + mu_t * vt * c[i] - m_o * p2
        fy[i] = -mu_n * vn * c[i] - mu_t * vt * s[i] + m_o * p3
    M[0, 0] = m
    total = 0.0
    for i in range(n):
        total += fx[i]
    rhs[0] = total
    for i in range(n):
        row = m_o * s[i] * colsum[i]
        M[0, i + 1] = row
        M[i + 1, 0] = row
        g0 = 0.0
        g1 = 0.0
        ko = 0.0
        bt = 0.0
        for k in range(n):
            M[i + 1, k + 1] = ml2G[i, k] * math.cos(x[i] - x[k]) + (I_link if i == k else 0.0)
            g0 += lW[k, i] * fx[k]
            g1 += lW[k, i] * fy[k]
            ko += K_o[i, k] * x[k]
            bt += B[i, k] * tau[k]
        rhs[i + 1] = s[i] * g0 + c[i] * g1 - rot * x[n + i] - ko + bt
    qdd = np.linalg.solve(M, rhs)
    for i in range(n):
        out[i] = x[n + i]
        out[n + i] = qdd[i + 1]
    out[2 * n] = qdd[0]
    out[2 * n + 1] = v


@njit(cache=True)
def nonlinear_rk4(x0: FloatArray, tau: FloatArray, h: float, steps: int, lW: FloatArray, colsum: FloatArray, ml2G: FloatArray,
                  I_link: float, K_o: FloatArray, B: FloatArray, m: float, m_o: float, mu_n: float, mu_t: float,
                  rot: float) -> FloatArray:
    """``steps`` RK4 steps of the exact fliptail with τ held; returns the new state."""
    mm = x0.shape[0]
    n = tau.shape[0]
    M = np.empty((n + 1, n + 1))
    rhs = np.empty(n + 1)
    x = x0.copy()
    k1 = np.empty(mm)
    k2 = np.empty(mm)
    k3 = np.empty(mm)
    k4 = np.empty(mm)
    y = np.empty(mm)
    for _ in range(steps):
        nonlinear_derivative(x, tau, lW, colsum, ml2G, I_link, K_o, B, m, m_o, mu_n, mu_t, rot, M, rhs, k1)
        for i in range(mm):
            y[i] = x[i] + 0.5 * h * k1[i]
        nonlinear_derivative(y, tau, lW, colsum, ml2G, I_link, K_o, B, m, m_o, mu_n, mu_t, rot, M, rhs, k2)
        for i in range(mm):
            y[i] = x[i] + 0.5 * h * k2[i]
        nonlinear_derivative(y, tau, lW, colsum, ml2G, I_link, K_o, B, m, m_o, mu_n, mu_t, rot, M, rhs, k3)
        for i in range(mm):
            y[i] = x[i] + h * k3[i]
        nonlinear_derivative(y, tau, lW, colsum, ml2G, I_link, K_o, B, m, m_o, mu_n, mu_t, rot, M, rhs, k4)
        for i in range(mm):
            x[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return x
