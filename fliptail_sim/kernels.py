"""Compiled inner loops (numba): the bilinear body (1)-(2), the exact fliptail, and one fixed-step RK4 driver for both.

The numpy forms in :mod:`fliptail_sim.plant` are the reference; these compute the same
expressions in the same order, element by element, without a Python call per operation
(``benchmarks/bench_batch.py`` measures the step). Compiled functions are
cached on disk (``cache=True``), so a process pays the compilation once per installation. Numba checks a
cached function against its own file only: after editing this file or ``theory/law.py``, remove the
``__pycache__/*.nbi`` and ``*.nbc`` files of ``fliptail_control/offline`` too, or the batch keeps the old code
(a fresh install has no cache; the bit-for-bit tests catch a stale one).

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


#: Members of a lane block (two AVX2 vectors of doubles): the lane forms take every quantity as a row of LANES values.
LANES = 8

@njit(cache=True)
def bilinear_derivative_lanes(X: FloatArray, T: FloatArray, JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: FloatArray, c: FloatArray,
          C: FloatArray, S: FloatArray, Q: FloatArray, Od: FloatArray, w: FloatArray) -> None:
    """The lane form of :func:`bilinear_derivative`: x' of (1)-(2) for every lane into Od, its operations in its order. w (8, L) work."""
    n = T.shape[0]
    L = LANES
    a, b, lam, xi, sd, sdd, qd = w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    for i in range(n):
        for ln in range(L):
            a[ln] = 0.0
            b[ln] = 0.0
            lam[ln] = 0.0
        for j in range(n):
            for ln in range(L):
                a[ln] += JB[i, j, ln] * T[j, ln]
                b[ln] += JK[i, j, ln] * X[j, ln]
                lam[ln] += JL[i, j, ln] * X[j, ln]
        for ln in range(L):
            Od[i, ln] = X[n + i, ln]
            Od[n + i, ln] = a[ln] - mu[ln] * X[n + i, ln] - b[ln] - X[2 * n, ln] * lam[ln]
    for ln in range(L):
        xi[ln] = 0.0
        sd[ln] = 0.0
        sdd[ln] = 0.0
        qd[ln] = 0.0
    ci, si_d, si_dd = a, b, lam
    qi = w[7]
    for i in range(n):
        for ln in range(L):
            ci[ln] = 0.0
            si_d[ln] = 0.0
            si_dd[ln] = 0.0
            qi[ln] = 0.0
        for j in range(n):
            for ln in range(L):
                ci[ln] += C[i, j, ln] * X[j, ln]
                si_d[ln] += S[i, j, ln] * X[n + j, ln]
                si_dd[ln] += S[i, j, ln] * Od[n + j, ln]
                qi[ln] += Q[i, j, ln] * X[j, ln]
        for ln in range(L):
            xi[ln] += X[i, ln] * ci[ln]
            sd[ln] += X[n + i, ln] * si_d[ln]
            sdd[ln] += X[i, ln] * si_dd[ln]
            qd[ln] += X[n + i, ln] * qi[ln]
    for ln in range(L):
        Od[2 * n, ln] = -(c[ln] + xi[ln]) * X[2 * n, ln] - (sd[ln] + sdd[ln] + qd[ln])
        Od[2 * n + 1, ln] = X[2 * n, ln]


@njit(cache=True)
def bilinear_rk4(x0: FloatArray, tau: FloatArray, h: float, steps: int, JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: float,
                 c: float, C: FloatArray, S: FloatArray, Q: FloatArray) -> FloatArray:
    """``steps`` classical RK4 steps of length h with τ held (zero-order hold); returns the new state."""
    x = x0.copy()
    e2 = np.empty((0, 0))
    e1 = np.empty(0)
    rk4_held(0, x, tau, h, steps, JB, JK, JL, mu, c, C, S, Q, e2, e1, e2, e2, e2, e1, e2, e1, np.empty((5, x.shape[0])))
    return x


@njit(cache=True)
def nonlinear_derivative(x: FloatArray, tau: FloatArray, lW: FloatArray, colsum: FloatArray, ml2G: FloatArray, I_link: float,
                         K_o: FloatArray, B: FloatArray, m: float, m_o: float, mu_n: float, mu_t: float, rot: float,
                         M: FloatArray, rhs: FloatArray, out: FloatArray) -> None:
    """x' of the exact fliptail (:mod:`fliptail_sim.nonlinear`, the same expressions as its numpy
    ``accelerations``, except that the mass matrix takes cos(θ_i − θ_k) as cos θ_i cos θ_k + sin θ_i sin θ_k from
    the sines and cosines it has, and the solve is a Cholesky: equal to rounding) into ``out``; ``M`` (n+1 x n+1) and
    ``rhs`` (n+1) are work arrays."""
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
            M[i + 1, k + 1] = ml2G[i, k] * (c[i] * c[k] + s[i] * s[k]) + (I_link if i == k else 0.0)
            g0 += lW[k, i] * fx[k]
            g1 += lW[k, i] * fy[k]
            ko += K_o[i, k] * x[k]
            bt += B[i, k] * tau[k]
        rhs[i + 1] = s[i] * g0 + c[i] * g1 - rot * x[n + i] - ko + bt
    spd_solve(M, rhs)
    for i in range(n):
        out[i] = x[n + i]
        out[n + i] = rhs[i + 1]
    out[2 * n] = rhs[0]
    out[2 * n + 1] = v


@njit(cache=True)
def spd_solve(A: FloatArray, b: FloatArray) -> None:
    """Solve A z = b for a symmetric positive definite A (the mass matrix) by Cholesky, in place: A's lower
    triangle becomes L (A = L Lᵀ), b becomes z. No allocation and no LAPACK call: for the 6 x 6 mass matrix of
    five links this is cheaper than ``np.linalg.solve``."""
    n = b.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            a = A[i, j]
            for k in range(j):
                a -= A[i, k] * A[j, k]
            A[i, j] = a / d
    for i in range(n):
        a = b[i]
        for k in range(i):
            a -= A[i, k] * b[k]
        b[i] = a / A[i, i]
    for i in range(n - 1, -1, -1):
        a = b[i]
        for k in range(i + 1, n):
            a -= A[k, i] * b[k]
        b[i] = a / A[i, i]


@njit(cache=True)
def nonlinear_rk4(x0: FloatArray, tau: FloatArray, h: float, steps: int, lW: FloatArray, colsum: FloatArray, ml2G: FloatArray,
                  I_link: float, K_o: FloatArray, B: FloatArray, m: float, m_o: float, mu_n: float, mu_t: float,
                  rot: float) -> FloatArray:
    """``steps`` RK4 steps of the exact fliptail with τ held; returns the new state."""
    n = tau.shape[0]
    x = x0.copy()
    e2 = np.empty((0, 0))
    nl = np.array([I_link, m, m_o, mu_n, mu_t, rot])
    rk4_held(1, x, tau, h, steps, e2, e2, e2, 0.0, 0.0, e2, e2, e2, lW, colsum, ml2G, K_o, B, nl, np.empty((n + 1, n + 1)),
             np.empty(n + 1), np.empty((5, x.shape[0])))
    return x


@njit(cache=True)
def body_derivative(kind: int, x: FloatArray, tau: FloatArray, JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: float,
                    c: float, C: FloatArray, S: FloatArray, Q: FloatArray, lW: FloatArray, colsum: FloatArray,
                    ml2G: FloatArray, K_o: FloatArray, B: FloatArray, nl: FloatArray, M: FloatArray, rhs: FloatArray,
                    out: FloatArray) -> None:
    """x' of either body into ``out``: ``kind`` 0 the bilinear model (1)-(2) (JB ... Q), 1 the exact fliptail
    (lW ... B and nl = (I_link, m, m_o, μ_n, μ_t, rot); M, rhs its work arrays). The other body's arguments are unused."""
    if kind == 0:
        bilinear_derivative(x, tau, JB, JK, JL, mu, c, C, S, Q, out)
    else:
        nonlinear_derivative(x, tau, lW, colsum, ml2G, nl[0], K_o, B, nl[1], nl[2], nl[3], nl[4], nl[5], M, rhs, out)


@njit(cache=True)
def rk4_held(kind: int, x: FloatArray, tau: FloatArray, h: float, steps: int, JB: FloatArray, JK: FloatArray, JL: FloatArray,
             mu: float, c: float, C: FloatArray, S: FloatArray, Q: FloatArray, lW: FloatArray, colsum: FloatArray,
             ml2G: FloatArray, K_o: FloatArray, B: FloatArray, nl: FloatArray, M: FloatArray, rhs: FloatArray,
             wk: FloatArray) -> None:
    """``steps`` classical RK4 steps of length h of the body ``kind`` (see :func:`body_derivative`) with τ held,
    advancing ``x`` in place; ``wk`` (5, 2n+2) holds the stages. The one RK4 driver of every compiled loop: the
    simulator's step, the offline loop and the batch all run these operations in this order."""
    m = x.shape[0]
    for _ in range(steps):
        body_derivative(kind, x, tau, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, wk[0])
        for i in range(m):
            wk[4, i] = x[i] + 0.5 * h * wk[0, i]
        body_derivative(kind, wk[4], tau, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, wk[1])
        for i in range(m):
            wk[4, i] = x[i] + 0.5 * h * wk[1, i]
        body_derivative(kind, wk[4], tau, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, wk[2])
        for i in range(m):
            wk[4, i] = x[i] + h * wk[2, i]
        body_derivative(kind, wk[4], tau, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, wk[3])
        for i in range(m):
            x[i] = x[i] + (h / 6.0) * (wk[0, i] + 2.0 * wk[1, i] + 2.0 * wk[2, i] + wk[3, i])


@njit(cache=True)
def saturate(tau: FloatArray, limit: float) -> None:
    """The simulator's saturation (:meth:`fliptail_sim.stepping.Stepper.saturate`) compiled: τ clipped to ±limit in
    place, the values np.clip gives."""
    for i in range(tau.shape[0]):
        if tau[i] > limit:
            tau[i] = limit
        elif tau[i] < -limit:
            tau[i] = -limit


@njit(cache=True)
def limit_command(tau: FloatArray, limit: float) -> None:
    """The controller's command limit, in place: a τ whose largest |τ_i| exceeds ``limit`` is scaled down whole,
    τ ← τ · (limit / max_i |τ_i|), so that it keeps the direction law (12) (or tracking) asked for; a τ within it is
    left as it is. The simulator's per-joint clip (:func:`saturate`) then has nothing to cut: clipping each joint on
    its own turns the torque vector, and on the exact body in thin water that turn let a stiff, large gait coil."""
    m = 0.0
    for i in range(tau.shape[0]):
        a = abs(tau[i])
        if a > m:
            m = a
    if m > limit:
        s = limit / m
        for i in range(tau.shape[0]):
            tau[i] = tau[i] * s


@njit(cache=True)
def inside_envelope(x: FloatArray, n: int, env: FloatArray) -> bool:
    """Envelope.inside (:mod:`fliptail_sim.stepping`) compiled, env = (θ_max, θ'_max, v_max, ...): |θ_i| ≤ env[0],
    |θ'_i| ≤ env[1], |v| ≤ env[2], x_o finite (NaN fails every test)."""
    ok = True
    for i in range(n):
        if not (abs(x[i]) <= env[0]) or not (abs(x[n + i]) <= env[1]):
            ok = False
    if not (abs(x[2 * n]) <= env[2]) or not (abs(x[2 * n + 1]) < np.inf):
        ok = False
    return ok
