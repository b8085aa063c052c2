"""Compiled inner loops (numba): the bilinear body (1)-(2) and its fixed-step RK4.

The numpy forms in :mod:`fliptail_sim.plant` are the reference; these compute the same
expressions in the same order, element by element, without a Python call per operation (a
5-link RK4 step costs about a microsecond instead of about a hundred). Compiled functions are
cached on disk (``cache=True``), so a process pays the compilation once per installation.

State x = (θ, θ', v, x_o), length 2n + 2; the matrices are those prepared by
:class:`~fliptail_sim.plant.BilinearPlant` (J⁻¹B, J⁻¹K_o, J⁻¹Λ, C, S, Q) and μ, c of (1), (9).
"""

from __future__ import annotations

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
