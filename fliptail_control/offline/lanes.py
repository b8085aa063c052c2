"""Bilinear closed loops side by side in SIMD lanes: the batch's fast path for many bilinear members.

:func:`~fliptail_control.offline.batch._member` runs one member at a time, one scalar operation after another. Here
a block of :data:`LANES` bilinear members that share their control instants is run together: every quantity of the
law (12) and of the body (1)-(2) is a row of LANES values, and every loop runs innermost over the lanes, so that the
compiler issues one vector instruction for LANES members. Each lane performs the operations of
:func:`~fliptail_control.theory.law.law_torque` and :func:`~fliptail_sim.kernels.rk4_held` with
:func:`~fliptail_sim.kernels.bilinear_derivative` in their order, without fused multiply-adds (numba compiles
without fastmath), so each member's numbers are those of its single run, to the last bit (tested).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from fliptail_sim.kernels import inside_envelope
from fliptail_sim.validation import FloatArray

#: Members per block (two AVX2 vectors of doubles).
LANES = 8


@njit(cache=True)
def _law(X: FloatArray, PJ: FloatArray, PL: FloatArray, kBt: FloatArray, Rd: FloatArray, sc: FloatArray, T: FloatArray,
         w: FloatArray) -> None:
    """τ of (12) for every lane: law_torque's operations, lane by lane. X (m, L), T (n, L), w (4, L) work."""
    n = T.shape[0]
    L = LANES
    r0, r1, eps, dv = w[0], w[1], w[2], w[3]
    for ln in range(L):
        r0[ln] = 0.0
        r1[ln] = 0.0
    for j in range(n):
        for ln in range(L):
            r0[ln] += Rd[0, j, ln] * X[n + j, ln]
            r1[ln] += Rd[1, j, ln] * X[n + j, ln]
    for ln in range(L):
        eps[ln] = sc[0, ln] + sc[2, ln] * (sc[1, ln] - math.sqrt(r0[ln] * r0[ln] + r1[ln] * r1[ln]))
        dv[ln] = X[2 * n, ln] - sc[3, ln]
    for i in range(n):
        for ln in range(L):
            r0[ln] = 0.0
            r1[ln] = 0.0
            T[i, ln] = 0.0
        for j in range(n):
            for ln in range(L):
                r0[ln] += PJ[i, j, ln] * X[n + j, ln]
                r1[ln] += PL[i, j, ln] * X[j, ln]
                T[i, ln] += kBt[i, j, ln] * X[j, ln]
        for ln in range(L):
            T[i, ln] = eps[ln] * r0[ln] + dv[ln] * r1[ln] - T[i, ln]


@njit(cache=True)
def _body(X: FloatArray, T: FloatArray, JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: FloatArray, c: FloatArray,
          C: FloatArray, S: FloatArray, Q: FloatArray, Od: FloatArray, w: FloatArray) -> None:
    """x' of (1)-(2) for every lane into Od: bilinear_derivative's operations, lane by lane. w (8, L) work."""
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
def _block(k0: int, k1: int, members: np.ndarray, cur: FloatArray, states: FloatArray, taus: FloatArray, vs: FloatArray,
           vrow: np.ndarray, every: int, h: float, sub: int, PJ: FloatArray, PL: FloatArray, kBt: FloatArray,
           Rd: FloatArray, sc: FloatArray, JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: FloatArray, c: FloatArray,
           C: FloatArray, S: FloatArray, Q: FloatArray, env: FloatArray, out: np.ndarray) -> None:
    """Control instants k0 ≤ k < k1 of the block's members (their indices in ``members``, the last repeated to fill
    the lanes), as :func:`~fliptail_control.offline.batch._member` runs each: from ``cur``, recording every
    ``every``-th instant, v to its row of ``vs`` (``vrow``), ``out[b]`` the first instant outside the envelope
    (a member that left is still computed, in its lane, but no longer written)."""
    m = cur.shape[1]
    n = taus.shape[2]
    L = LANES
    hs = h / sub
    X = np.empty((m, L))
    Y = np.empty((m, L))
    K = np.empty((4, m, L))
    T = np.empty((n, L))
    w = np.empty((8, L))
    x = np.empty(m)
    for i in range(m):
        for ln in range(L):
            X[i, ln] = cur[members[ln], i]
    for k in range(k0, k1):
        _law(X, PJ, PL, kBt, Rd, sc, T, w)
        if k % every == 0:
            for ln in range(L):
                b = members[ln]
                for i in range(m):
                    states[b, k // every, i] = X[i, ln]
                for i in range(n):
                    taus[b, k // every, i] = T[i, ln]
        for _ in range(sub):
            _body(X, T, JB, JK, JL, mu, c, C, S, Q, K[0], w)
            for i in range(m):
                for ln in range(L):
                    Y[i, ln] = X[i, ln] + 0.5 * hs * K[0, i, ln]
            _body(Y, T, JB, JK, JL, mu, c, C, S, Q, K[1], w)
            for i in range(m):
                for ln in range(L):
                    Y[i, ln] = X[i, ln] + 0.5 * hs * K[1, i, ln]
            _body(Y, T, JB, JK, JL, mu, c, C, S, Q, K[2], w)
            for i in range(m):
                for ln in range(L):
                    Y[i, ln] = X[i, ln] + hs * K[2, i, ln]
            _body(Y, T, JB, JK, JL, mu, c, C, S, Q, K[3], w)
            for i in range(m):
                for ln in range(L):
                    X[i, ln] = X[i, ln] + (hs / 6.0) * (K[0, i, ln] + 2.0 * K[1, i, ln] + 2.0 * K[2, i, ln] + K[3, i, ln])
        for ln in range(L):
            b = members[ln]
            if out[b] >= 0:
                continue
            if vrow[b] >= 0:
                vs[vrow[b], k + 1] = X[2 * n, ln]
            for i in range(m):
                x[i] = X[i, ln]
            if not inside_envelope(x, n, env):
                out[b] = k + 1
                if (k + 1) % every == 0:
                    for i in range(m):
                        states[b, (k + 1) // every, i] = x[i]
                for i in range(m):
                    cur[b, i] = x[i]
    for ln in range(L):
        b = members[ln]
        if out[b] < 0:
            for i in range(m):
                cur[b, i] = X[i, ln]
            if k1 % every == 0:
                for i in range(m):
                    states[b, k1 // every, i] = X[i, ln]


@njit(cache=True, parallel=True)
def run_blocks(k0: np.ndarray, k1: np.ndarray, blocks: np.ndarray, cur: FloatArray, states: FloatArray, taus: FloatArray,
               vs: FloatArray, vrow: np.ndarray, every: int, h: float, sub: int, PJ: FloatArray, PL: FloatArray,
               kBt: FloatArray, Rd: FloatArray, sc: FloatArray, JB: FloatArray, JK: FloatArray, JL: FloatArray,
               mu: FloatArray, c: FloatArray, C: FloatArray, S: FloatArray, Q: FloatArray, env: FloatArray,
               out: np.ndarray) -> None:
    """Every block (a row of member indices) from k0[block] to k1[block], a thread per block. The law and body
    arrays are the batch's (member first); each block gathers its members' into lanes-last copies."""
    n = taus.shape[2]
    L = LANES
    for q in prange(blocks.shape[0]):
        mem = blocks[q]
        bPJ, bPL, bkBt = np.empty((n, n, L)), np.empty((n, n, L)), np.empty((n, n, L))
        bJB, bJK, bJL = np.empty((n, n, L)), np.empty((n, n, L)), np.empty((n, n, L))
        bC, bS, bQ = np.empty((n, n, L)), np.empty((n, n, L)), np.empty((n, n, L))
        bRd, bsc, bmu, bc = np.empty((2, n, L)), np.empty((4, L)), np.empty(L), np.empty(L)
        for ln in range(L):
            b = mem[ln]
            for i in range(n):
                for j in range(n):
                    bPJ[i, j, ln] = PJ[b, i, j]
                    bPL[i, j, ln] = PL[b, i, j]
                    bkBt[i, j, ln] = kBt[b, i, j]
                    bJB[i, j, ln] = JB[b, i, j]
                    bJK[i, j, ln] = JK[b, i, j]
                    bJL[i, j, ln] = JL[b, i, j]
                    bC[i, j, ln] = C[b, i, j]
                    bS[i, j, ln] = S[b, i, j]
                    bQ[i, j, ln] = Q[b, i, j]
                bRd[0, i, ln] = Rd[b, 0, i]
                bRd[1, i, ln] = Rd[b, 1, i]
            for i in range(4):
                bsc[i, ln] = sc[b, i]
            bmu[ln] = mu[b]
            bc[ln] = c[b]
        _block(k0[q], k1[q], mem, cur, states, taus, vs, vrow, every, h, sub, bPJ, bPL, bkBt, bRd, bsc, bJB, bJK, bJL,
               bmu, bc, bC, bS, bQ, env, out)
