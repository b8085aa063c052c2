"""Batched closed loops: N worlds (bilinear or nonlinear bodies) under N gain sets of law (12), sampled and held as on the graph, from N
initial states, stepped together by one compiled kernel (numba, one thread per member).

Each member computes what :func:`~fliptail_control.offline.closed_loop.simulate` computes for it: at every control
instant t_k, first the speed loop's sample (when the member has a loop), then τ_k of (12) from x_k, then the
RK4 substeps of the plant with τ_k held, and the envelope check. The law is the same expression as
:meth:`EntrainmentLaw.torque <fliptail_control.theory.law.EntrainmentLaw.torque>`, element by element, so a
member's trajectory equals the single run's to rounding (tested to 1e-10).

The speed loop (a plain Python object, :class:`~fliptail_control.theory.speed_loop.SpeedLoop`) runs batched as
well: it can move the design only at its scheduled update instants, so the kernel runs every member up to the
earliest pending update, each member's regulator then takes its samples, and the members whose design moved
continue with the new gains.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, prange

from fliptail_control.offline.closed_loop import LoopEvent, Trajectory
from fliptail_control.theory.law import EntrainmentLaw
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_sim import wire
from fliptail_sim.kernels import bilinear_derivative, nonlinear_derivative
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import BilinearPlant, Plant, rk4_steps
from fliptail_sim.stepping import Envelope
from fliptail_sim.validation import ConfigError, DivergenceError, FloatArray, in_range, positive

#: members whose state left the envelope are stopped and reported, not raised (a map over many worlds goes on)
RUNNING = -1


@njit(cache=True)
def _law_torque(x: FloatArray, n: int, PJ: FloatArray, PL: FloatArray, kBt: FloatArray, Rd: FloatArray, rho_o: float,
                omega: float, eta: float, v_o: float, out: FloatArray) -> None:
    """τ of (12) at x, as EntrainmentLaw.torque: ε(‖R†θ'‖) P_J θ' + (v − v_o) P_Λ θ − k_c Bᵀ θ, ε of (15)."""
    r0 = 0.0
    r1 = 0.0
    for j in range(n):
        r0 += Rd[0, j] * x[n + j]
        r1 += Rd[1, j] * x[n + j]
    eps = rho_o + eta * (omega - math.sqrt(r0 * r0 + r1 * r1))
    v = x[2 * n]
    for i in range(n):
        a = 0.0
        b = 0.0
        c = 0.0
        for j in range(n):
            a += PJ[i, j] * x[n + j]
            b += PL[i, j] * x[j]
            c += kBt[i, j] * x[j]
        out[i] = eps * a + (v - v_o) * b - c


@njit(cache=True)
def _derivative(kind: int, x: FloatArray, tau: FloatArray, JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: float,
                c: float, C: FloatArray, S: FloatArray, Q: FloatArray, lW: FloatArray, colsum: FloatArray, ml2G: FloatArray,
                K_o: FloatArray, B: FloatArray, nl: FloatArray, M: FloatArray, rhs: FloatArray, out: FloatArray) -> None:
    """x' of the member's body: 0 the bilinear model (1)-(2), 1 the exact fliptail (nl = I_link, m, m_o, μ_n, μ_t, rot)."""
    if kind == 0:
        bilinear_derivative(x, tau, JB, JK, JL, mu, c, C, S, Q, out)
    else:
        nonlinear_derivative(x, tau, lW, colsum, ml2G, nl[0], K_o, B, nl[1], nl[2], nl[3], nl[4], nl[5], M, rhs, out)


@njit(cache=True)
def _member(k0: int, k1: int, states: FloatArray, taus: FloatArray, h: float, sub: int, PJ: FloatArray, PL: FloatArray,
            kBt: FloatArray, Rd: FloatArray, scal: FloatArray, kind: int, JB: FloatArray, JK: FloatArray, JL: FloatArray,
            mu: float, c: float, C: FloatArray, S: FloatArray, Q: FloatArray, lW: FloatArray, colsum: FloatArray,
            ml2G: FloatArray, K_o: FloatArray, B: FloatArray, nl: FloatArray, env: FloatArray) -> int:
    """Control instants k0 ≤ k < k1 of one member: τ_k from states[k], states[k+1]. Returns the index of the first
    state outside the envelope, or -1."""
    m = states.shape[1]
    n = taus.shape[1]
    hs = h / sub
    k1v = np.empty(m)
    k2v = np.empty(m)
    k3v = np.empty(m)
    k4v = np.empty(m)
    y = np.empty(m)
    x = np.empty(m)
    tau = np.empty(n)
    M = np.empty((n + 1, n + 1))
    rhs = np.empty(n + 1)
    for k in range(k0, k1):
        for i in range(m):
            x[i] = states[k, i]
        _law_torque(x, n, PJ, PL, kBt, Rd, scal[0], scal[1], scal[2], scal[3], tau)
        for i in range(n):
            taus[k, i] = tau[i]
        for _ in range(sub):
            _derivative(kind, x, tau, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, k1v)
            for i in range(m):
                y[i] = x[i] + 0.5 * hs * k1v[i]
            _derivative(kind, y, tau, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, k2v)
            for i in range(m):
                y[i] = x[i] + 0.5 * hs * k2v[i]
            _derivative(kind, y, tau, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, k3v)
            for i in range(m):
                y[i] = x[i] + hs * k3v[i]
            _derivative(kind, y, tau, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, k4v)
            for i in range(m):
                x[i] = x[i] + (hs / 6.0) * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i])
        inside = True
        for i in range(n):
            if not (abs(x[i]) <= env[0]) or not (abs(x[n + i]) <= env[1]):
                inside = False
        if not (abs(x[2 * n]) <= env[2]) or not (abs(x[2 * n + 1]) < np.inf):
            inside = False
        for i in range(m):
            states[k + 1, i] = x[i]
        if not inside:
            return k + 1
    return -1


@njit(cache=True, parallel=True)
def _batch(k0: np.ndarray, k1: np.ndarray, states: FloatArray, taus: FloatArray, h: float, sub: int, PJ: FloatArray,
           PL: FloatArray, kBt: FloatArray, Rd: FloatArray, scal: FloatArray, kind: np.ndarray, JB: FloatArray,
           JK: FloatArray, JL: FloatArray, mu: FloatArray, c: FloatArray, C: FloatArray, S: FloatArray, Q: FloatArray,
           lW: FloatArray, colsum: FloatArray, ml2G: FloatArray, K_o: FloatArray, B: FloatArray, nl: FloatArray,
           env: FloatArray, active: np.ndarray, out: np.ndarray) -> None:
    for b in prange(states.shape[0]):
        if active[b]:
            out[b] = _member(k0[b], k1[b], states[b], taus[b], h, sub, PJ[b], PL[b], kBt[b], Rd[b], scal[b], kind[b],
                             JB[b], JK[b], JL[b], mu[b], c[b], C[b], S[b], Q[b], lW[b], colsum[b], ml2G[b], K_o[b], B[b],
                             nl[b], env)


def _plant_arrays(plants: Sequence[Plant], n: int) -> tuple[np.ndarray, ...]:
    """Each member's body for the kernel: its kind, the bilinear pack and the nonlinear pack (zeros for the other)."""
    count = len(plants)
    kind = np.zeros(count, dtype=np.int64)
    JB, JK, JL, C, S, Q, lW, ml2G, K_o, B = (np.zeros((count, n, n)) for _ in range(10))
    mu, c = np.zeros(count), np.zeros(count)
    colsum, nl = np.zeros((count, n)), np.zeros((count, 6))
    for b, p in enumerate(plants):
        if isinstance(p, BilinearPlant):
            JB[b], JK[b], JL[b], mu[b], c[b], C[b], S[b], Q[b] = p.prepared()
        elif isinstance(p, NonlinearFliptail):
            kind[b] = 1
            lw, cs, g, i_link, ko, bb, m, m_o, mu_n, mu_t, rot = p.prepared()
            lW[b], colsum[b], ml2G[b], K_o[b], B[b] = lw, cs, g, ko, bb
            nl[b] = (i_link, m, m_o, mu_n, mu_t, rot)
        else:
            raise ConfigError(f"the batched kernel drives BilinearPlant and NonlinearFliptail members, not {type(p).__name__}")
    return kind, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl


@dataclass
class BatchResult:
    """Every member's trajectory (as :func:`simulate` returns it) and where it left the envelope (None: never)."""

    trajectories: list[Trajectory]
    diverged_at: list[float | None]


def _law_arrays(law: EntrainmentLaw) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    PJ, PL, kBt, Rd = law.prepared()
    g = law.gains
    return PJ, PL, kBt, Rd, np.array([g.rho_o, g.omega, g.eta, g.v_o])


def simulate_batch(plants: Sequence[Plant], laws: Sequence[EntrainmentLaw], states0: Sequence[FloatArray],
                   duration: float, control_period: float = 5e-3, plant_step: float = 5e-3,
                   speed_loops: Sequence[SpeedLoop | None] | None = None, envelope: Envelope | None = None) -> BatchResult:
    """N closed loops at once (bilinear or nonlinear bodies, law (12) sampled every ``control_period``); see the module."""
    count = len(plants)
    if not (len(laws) == count == len(states0)) or count == 0:
        raise ConfigError(f"a batch needs as many laws and initial states as plants (got {count} plants, {len(laws)} laws, "
                          f"{len(states0)} states; at least one)")
    loops = list(speed_loops) if speed_loops is not None else [None] * count
    if len(loops) != count:
        raise ConfigError(f"speed_loops must have one entry (or None) per member, got {len(loops)} for {count}")
    duration = positive("duration", duration, "s")
    control_period = in_range("control period", control_period, 1e-6, 10.0, "s", ConfigError)
    env = envelope or Envelope()
    n = plants[0].n
    if any(p.n != n for p in plants) or any(law.n != n for law in laws):
        raise ConfigError("every member of a batch must have the same number of links")
    period_ns = round(control_period * 1e9)
    steps = round(duration / control_period)
    if steps < 1:
        raise ConfigError(f"duration {duration:g} s is shorter than one control period ({control_period:g} s)")
    sub = rk4_steps(control_period, plant_step)
    m = 2 * n + 2
    ts = np.array([wire.seconds(k * period_ns) for k in range(steps + 1)])
    states = np.zeros((count, steps + 1, m))
    for b, x0 in enumerate(states0):
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (m,):
            raise ConfigError(f"initial state {b} must have 2n+2 = {m} entries, got {x0.shape}")
        states[b, 0] = x0
    taus = np.zeros((count, steps + 1, n))
    PJ, PL, kBt, Rd, scal = (np.zeros((count, n, n)), np.zeros((count, n, n)), np.zeros((count, n, n)),
                             np.zeros((count, 2, n)), np.zeros((count, 4)))

    def set_law(b: int, law: EntrainmentLaw) -> None:
        PJ[b], PL[b], kBt[b], Rd[b], scal[b] = _law_arrays(law)

    for b, law in enumerate(laws):
        set_law(b, law)
    body = _plant_arrays(plants, n)
    env_arr = np.array([env.theta_max, env.dtheta_max, env.speed_max])
    events: list[list[LoopEvent]] = [[] for _ in range(count)]
    at = np.zeros(count, dtype=np.int64)  # the next control instant of each member
    stopped: list[int | None] = [None] * count
    out = np.full(count, RUNNING, dtype=np.int64)

    def observe(b: int, k: int) -> None:
        """The member's speed loop at instant k, before τ_k (as simulate orders it)."""
        loop = loops[b]
        if loop is None:
            return
        updates = loop.updates
        changed = loop.observe(float(ts[k]), float(states[b, k, 2 * n]))
        if changed is not None:
            set_law(b, changed.law())
        if changed is not None or loop.updates > updates:
            events[b].append(LoopEvent(float(ts[k]), loop.target, loop.v_cmd, loop.measured, loop.design.kappa_eff,
                                       loop.design.alpha))

    def due(b: int) -> int:
        """The instant before which the member's regulator cannot move: its next update (or the end)."""
        loop = loops[b]
        if loop is None or math.isnan(loop.next_update):
            return steps
        k = int(np.searchsorted(ts, loop.next_update - 1e-12))
        return min(max(k, int(at[b]) + 1), steps)

    for b in range(count):
        observe(b, 0)  # the first sample schedules the loop
    while True:
        live = [b for b in range(count) if stopped[b] is None and at[b] < steps]
        if not live:
            break
        k1 = np.array([due(b) if b in live else 0 for b in range(count)], dtype=np.int64)
        active = np.array([b in live for b in range(count)])
        out[:] = RUNNING
        # each member runs to its own next update; the samples in between only accumulate in its regulator
        args: tuple[Any, ...] = (at, k1, states, taus, control_period, sub, PJ, PL, kBt, Rd, scal, *body, env_arr, active, out)
        _batch(*args)
        for b in live:
            if out[b] != RUNNING:
                stopped[b] = int(out[b])
                continue
            for k in range(int(at[b]) + 1, int(k1[b])):
                observe(b, k)
            at[b] = k1[b]
            if at[b] < steps:
                observe(b, int(at[b]))
    trajectories, diverged = [], []
    for b in range(count):
        end = stopped[b]
        last = steps if end is None else end
        tau_b = taus[b, : last + 1].copy()
        tau_b[last] = tau_b[last - 1] if last > 0 else tau_b[last]
        trajectories.append(Trajectory(ts[: last + 1].copy(), states[b, : last + 1].copy(), tau_b, events[b]))
        diverged.append(None if end is None else float(ts[end]))
    return BatchResult(trajectories, diverged)


def simulate_fast(plant: Plant, law: EntrainmentLaw, state0: FloatArray, duration: float,
                  control_period: float = 5e-3, plant_step: float = 5e-3, speed_loop: SpeedLoop | None = None,
                  envelope: Envelope | None = None) -> Trajectory:
    """One closed loop on the compiled kernel (a batch of one); raises DivergenceError as simulate does."""
    res = simulate_batch([plant], [law], [state0], duration, control_period, plant_step, [speed_loop], envelope)
    tr = res.trajectories[0]
    if res.diverged_at[0] is not None:
        env = envelope or Envelope()
        raise DivergenceError(f"at t = {res.diverged_at[0]:.4f} s {env.violation(tr.state[-1], plant.n)}")
    return tr
