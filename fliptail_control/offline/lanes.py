"""Bilinear closed loops side by side in SIMD lanes: the batch's fast path for many bilinear members.

:func:`~fliptail_control.offline.batch._member` runs one member at a time, one scalar operation after another. Here
a block of :data:`LANES` bilinear members that share their control instants is run together: every quantity of the
law (12) and of the body (1)-(2) is a row of LANES values, and every loop runs innermost over the lanes, so that the
compiler issues one vector instruction for LANES members. The lane forms of law (12) and of the body sit beside
their scalar forms (:func:`~fliptail_control.theory.law.law_torque_lanes`,
:func:`~fliptail_sim.kernels.bilinear_derivative_lanes`); each lane performs their operations in their order, without
fused multiply-adds (numba compiles without fastmath), so each member's numbers are those of its single run, to the
last bit (tested).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from fliptail_control.theory.law import forced_torque_lanes, law_torque_lanes
from fliptail_sim.kernels import LANES, bilinear_derivative_lanes, inside_envelope, limit_command, saturate
from fliptail_sim.validation import FloatArray


@njit(cache=True)
def _block(k0: int, k1: int, members: np.ndarray, cur: FloatArray, states: FloatArray, taus: FloatArray, vs: FloatArray,
           vrow: np.ndarray, every: int, h: float, sub: int, period_ns: int, PJ: FloatArray, PL: FloatArray,
           kBt: FloatArray, Rd: FloatArray, sc: FloatArray, F: FloatArray, JB: FloatArray, JK: FloatArray, JL: FloatArray,
           mu: FloatArray, c: FloatArray, C: FloatArray, S: FloatArray, Q: FloatArray, env: FloatArray, out: np.ndarray) -> None:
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
        law_torque_lanes(X, PJ, PL, kBt, Rd, sc, T, w)
        forced_torque_lanes((k * period_ns) * 1e-9, F, sc, T)
        for ln in range(L):
            limit_command(T[:, ln], env[4])  # the controller's command limit, lane by lane (a view of T's column)
        saturate(T.reshape(-1), env[3])  # the simulator's saturation, every lane's τ (a view of T)
        if k % every == 0:
            for ln in range(L):
                b = members[ln]
                for i in range(m):
                    states[b, k // every, i] = X[i, ln]
                for i in range(n):
                    taus[b, k // every, i] = T[i, ln]
        for _ in range(sub):
            bilinear_derivative_lanes(X, T, JB, JK, JL, mu, c, C, S, Q, K[0], w)
            for i in range(m):
                for ln in range(L):
                    Y[i, ln] = X[i, ln] + 0.5 * hs * K[0, i, ln]
            bilinear_derivative_lanes(Y, T, JB, JK, JL, mu, c, C, S, Q, K[1], w)
            for i in range(m):
                for ln in range(L):
                    Y[i, ln] = X[i, ln] + 0.5 * hs * K[1, i, ln]
            bilinear_derivative_lanes(Y, T, JB, JK, JL, mu, c, C, S, Q, K[2], w)
            for i in range(m):
                for ln in range(L):
                    Y[i, ln] = X[i, ln] + hs * K[2, i, ln]
            bilinear_derivative_lanes(Y, T, JB, JK, JL, mu, c, C, S, Q, K[3], w)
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
               vs: FloatArray, vrow: np.ndarray, every: int, h: float, sub: int, period_ns: int, PJ: FloatArray,
               PL: FloatArray, kBt: FloatArray, Rd: FloatArray, sc: FloatArray, F: FloatArray, JB: FloatArray,
               JK: FloatArray, JL: FloatArray, mu: FloatArray, c: FloatArray, C: FloatArray, S: FloatArray, Q: FloatArray, env: FloatArray,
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
        bRd, bsc, bmu, bc = np.empty((2, n, L)), np.empty((sc.shape[1], L)), np.empty(L), np.empty(L)
        bF = np.empty((2, n, L))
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
                bF[0, i, ln] = F[b, 0, i]
                bF[1, i, ln] = F[b, 1, i]
            for i in range(sc.shape[1]):
                bsc[i, ln] = sc[b, i]
            bmu[ln] = mu[b]
            bc[ln] = c[b]
        _block(k0[q], k1[q], mem, cur, states, taus, vs, vrow, every, h, sub, period_ns, bPJ, bPL, bkBt, bRd, bsc, bF,
               bJB, bJK, bJL, bmu, bc, bC, bS, bQ, env, out)
