"""Batched closed loops: N worlds (bilinear or nonlinear bodies) under N gain sets of law (12), sampled and held as on
the graph, from N initial states, stepped together by compiled kernels (numba): bilinear members that share their
control instants in SIMD lanes (:mod:`~fliptail_control.offline.lanes`), the others one by one, a thread each.

Each member computes what :func:`~fliptail_control.offline.closed_loop.simulate` computes for it: at every control
instant t_k, first the speed loop's sample (when the member has a loop), then τ_k of (12) from x_k
(:func:`~fliptail_control.theory.law.law_torque`, which ``EntrainmentLaw.torque`` calls too), then the RK4 substeps
of the plant with τ_k held (:func:`~fliptail_sim.kernels.rk4_held`, the simulator node's step), and the envelope
check: the same operations in the same order, so a member's trajectory is its single run's, bit for bit (tested).
:func:`run_sampled` is that single run, on the same member kernel.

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

from fliptail_control.offline.lanes import LANES, run_blocks
from fliptail_control.offline.trajectory import LoopEvent, Trajectory, control_instants, instant_at, loop_sample
from fliptail_control.theory.design import Design
from fliptail_control.theory.law import KERNEL_SCALARS, EntrainmentLaw, SampledLaw, forced_torque, law_torque
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_control.theory.tracking import TrackingRule
from fliptail_sim.kernels import inside_envelope, limit_command, rk4_held, saturate
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import BilinearPlant, Plant, rk4_steps
from fliptail_sim.state import speed, state_size
from fliptail_sim.stepping import TORQUE_LIMIT, Envelope
from fliptail_sim.validation import ConfigError, DivergenceError, FloatArray, in_range, integer, positive

#: members whose state left the envelope are stopped and reported, not raised (a map over many worlds goes on)
RUNNING = -1


@njit(cache=True)
def _member(k0: int, k1: int, cur: FloatArray, states: FloatArray, taus: FloatArray, vs: FloatArray, every: int, h: float,
            sub: int, period_ns: int, PJ: FloatArray, PL: FloatArray, kBt: FloatArray, Rd: FloatArray, scal: FloatArray,
            F: FloatArray, kind: int,
            JB: FloatArray, JK: FloatArray, JL: FloatArray, mu: float, c: float, C: FloatArray, S: FloatArray,
            Q: FloatArray, lW: FloatArray, colsum: FloatArray, ml2G: FloatArray, K_o: FloatArray, B: FloatArray,
            nl: FloatArray, env: FloatArray) -> int:
    """Control instants k0 ≤ k < k1 of one member from its state ``cur`` at k0 (left holding the state at k1, or the
    first state outside the envelope): τ_k of the law (12)'s kernel, plus its clock-driven term at t_k when scal[6] ≠ 0
    (the tracking law; t_k = k ``period_ns`` ns, the stamp), scaled within env[4] (the controller's command_limit) and
    saturated at ±env[3] (the simulator's torque_limit;
    ``env``: :meth:`~fliptail_sim.envelope.Envelope.as_array`), then RK4 with τ_k held. Instants k that are multiples of
    ``every`` go to states[k // every] and taus[k // every]; v at every instant to ``vs`` when it is not empty (the
    speed loop's samples). Returns the index of the first state outside the envelope, or -1."""
    m = cur.shape[0]
    n = taus.shape[1]
    hs = h / sub
    x = cur.copy()
    tau = np.empty(n)
    M = np.empty((n + 1, n + 1))
    rhs = np.empty(n + 1)
    wk = np.empty((5, m))
    keep_v = vs.shape[0] > 0
    bad = -1
    for k in range(k0, k1):
        law_torque(x, PJ, PL, kBt, Rd, scal[0], scal[1], scal[2], scal[3], tau)
        if scal[6] != 0.0:
            forced_torque((k * period_ns) * 1e-9, F, scal[4], scal[5], tau)
        limit_command(tau, env[4])
        saturate(tau, env[3])
        if k % every == 0:
            for i in range(m):
                states[k // every, i] = x[i]
            for i in range(n):
                taus[k // every, i] = tau[i]
        rk4_held(kind, x, tau, hs, sub, JB, JK, JL, mu, c, C, S, Q, lW, colsum, ml2G, K_o, B, nl, M, rhs, wk)
        if keep_v:
            vs[k + 1] = x[2 * n]
        if not inside_envelope(x, n, env):
            bad = k + 1
            break
    last = k1 if bad < 0 else bad
    if last % every == 0:
        for i in range(m):
            states[last // every, i] = x[i]
    for i in range(m):
        cur[i] = x[i]
    return bad


@njit(cache=True, parallel=True)
def _batch(k0: np.ndarray, k1: np.ndarray, cur: FloatArray, states: FloatArray, taus: FloatArray, vs: FloatArray,
           vrow: np.ndarray, every: int, h: float, sub: int, period_ns: int, PJ: FloatArray, PL: FloatArray,
           kBt: FloatArray, Rd: FloatArray, scal: FloatArray, F: FloatArray, kind: np.ndarray, JB: FloatArray,
           JK: FloatArray, JL: FloatArray, mu: FloatArray, c: FloatArray, C: FloatArray, S: FloatArray, Q: FloatArray,
           lW: FloatArray, colsum: FloatArray, ml2G: FloatArray, K_o: FloatArray, B: FloatArray, nl: FloatArray,
           env: FloatArray, active: np.ndarray, out: np.ndarray) -> None:
    """The active members one by one, a thread per member (``vrow[b]``: the member's row of ``vs``, or -1)."""
    none = np.empty(0)
    for b in prange(states.shape[0]):
        if active[b]:
            v_b = vs[vrow[b]] if vrow[b] >= 0 else none
            out[b] = _member(k0[b], k1[b], cur[b], states[b], taus[b], v_b, every, h, sub, period_ns, PJ[b], PL[b],
                             kBt[b], Rd[b], scal[b], F[b], kind[b], JB[b], JK[b], JL[b], mu[b], c[b], C[b], S[b], Q[b], lW[b], colsum[b],
                             ml2G[b], K_o[b], B[b], nl[b], env)


def _lane_blocks(bilinear: list[int], at: np.ndarray, k1: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Blocks of LANES bilinear members with the same instants (the last block of a group filled with its last
    member), and the members left to run alone (a group of one)."""
    groups: dict[tuple[int, int], list[int]] = {}
    for b in bilinear:
        groups.setdefault((int(at[b]), int(k1[b])), []).append(b)
    rows: list[list[int]] = []
    alone: list[int] = []
    for members in groups.values():
        if len(members) < 2:
            alone += members
            continue
        for i in range(0, len(members), LANES):
            row = members[i : i + LANES]
            rows.append(row + [row[-1]] * (LANES - len(row)))
    return np.array(rows, dtype=np.int64).reshape(len(rows), LANES), alone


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


def law_of_design(design: Design, previous: SampledLaw | None, tracking: TrackingRule | None) -> SampledLaw:
    """The law of a design the speed loop moved to: law (12)'s, or its tracking law continuing the phase of
    ``previous`` (for the body the design is for, which the world-aware loop may have identified)."""
    return design.law() if tracking is None else tracking.law(design.gains(), previous, design.model)


def simulate_batch(plants: Sequence[Plant], laws: Sequence[EntrainmentLaw], states0: Sequence[FloatArray],
                   duration: float, control_period: float = 5e-3, plant_step: float = 5e-3,
                   speed_loops: Sequence[SpeedLoop | None] | None = None, envelope: Envelope | None = None,
                   record_every: int = 1, tracking: TrackingRule | None = None,
                   torque_limit: float = TORQUE_LIMIT, command_limit: float = TORQUE_LIMIT) -> BatchResult:
    """N closed loops at once (bilinear or nonlinear bodies, law (12) sampled every ``control_period``); see the module.

    ``tracking``: every member runs the tracking law of its gain sets instead (theory/tracking.py), as
    :func:`~fliptail_control.offline.closed_loop.simulate` with ``tracking`` does, bit for bit.

    ``record_every``: the trajectories keep every k-th control instant (each member still runs, and its speed loop
    still samples, every instant). A map over a thousand 60 s loops at 1 kHz would otherwise write 8 GB; at 10 ms it
    writes 0.8 GB, and on a virtual machine first touching memory costs as much as the arithmetic.

    ``torque_limit``: every member's τ is saturated there, as the simulator's and simulate's; ``command_limit``: before
    that, scaled down whole to it as the controller does (:func:`~fliptail_sim.kernels.limit_command`)."""
    count = len(plants)
    loops = list(speed_loops) if speed_loops is not None else [None] * count
    if not all(kernel_body(p) for p in plants):
        return _one_by_one(plants, laws, states0, duration, control_period, plant_step, loops, envelope, record_every,
                           tracking, torque_limit, command_limit)
    n, steps, every, cur = _batch_shape(plants, laws, states0, loops, duration, control_period, record_every)
    control_period = float(control_period)
    env = envelope or Envelope()
    records = steps // every
    sub = rk4_steps(control_period, plant_step)
    m = state_size(n)
    ts = control_instants(control_period, steps)
    states = np.empty((count, records + 1, m))
    states[:, 0] = cur
    taus = np.empty((count, records + 1, n))
    vrow, vs = _speed_samples(loops, cur, n, steps)
    PJ, PL, kBt, Rd, scal, F = (np.zeros((count, n, n)), np.zeros((count, n, n)), np.zeros((count, n, n)),
                                np.zeros((count, 2, n)), np.zeros((count, KERNEL_SCALARS)), np.zeros((count, 2, n)))
    in_force: list[SampledLaw] = []

    def set_law(b: int, law: SampledLaw, t: float) -> None:
        PJ[b], PL[b], kBt[b], Rd[b], scal[b], F[b] = law.kernel_arrays(t)
        in_force[b] = law

    for b, law in enumerate(laws):
        in_force.append(law)
        set_law(b, law if tracking is None else tracking.law(law), 0.0)
    period_ns = round(control_period * 1e9)
    body = _plant_arrays(plants, n)
    kind = body[0]
    env_arr = env.as_array(torque_limit, command_limit)
    events: list[list[LoopEvent]] = [[] for _ in range(count)]
    at = np.zeros(count, dtype=np.int64)  # the next control instant of each member
    stopped: list[int | None] = [None] * count
    out = np.full(count, RUNNING, dtype=np.int64)

    def observe(b: int, k: int) -> None:
        """The member's speed loop at instant k, before τ_k (as simulate orders it)."""
        loop = loops[b]
        if loop is None:
            return
        changed = loop_sample(loop, float(ts[k]), float(vs[vrow[b], k]), (), events[b])
        if changed is not None:
            set_law(b, law_of_design(changed, in_force[b], tracking), float(ts[k]))

    def due(b: int) -> int:
        """The instant before which the member's regulator cannot move: its next update (or the end)."""
        loop = loops[b]
        if loop is None or math.isnan(loop.next_update):
            return steps
        return min(max(instant_at(ts, loop.next_update), int(at[b]) + 1), steps)

    for b in range(count):
        observe(b, 0)  # the first sample schedules the loop
    while True:
        live = [b for b in range(count) if stopped[b] is None and at[b] < steps]
        if not live:
            break
        k1 = np.zeros(count, dtype=np.int64)
        for b in live:
            k1[b] = due(b)
        out[:] = RUNNING
        # each member runs to its own next update; the samples in between only accumulate in its regulator. Bilinear
        # members that share their instants run in SIMD lanes, the others one by one
        blocks, alone = _lane_blocks([b for b in live if kind[b] == 0], at, k1)
        active = np.zeros(count, dtype=np.bool_)
        active[alone + [b for b in live if kind[b] != 0]] = True
        arrays = (cur, states, taus, vs, vrow, every, control_period, sub, period_ns, PJ, PL, kBt, Rd, scal, F)
        _run_round(at, k1, blocks, active, arrays, body, env_arr, out)
        for b in live:
            if out[b] != RUNNING:
                stopped[b] = int(out[b])
                continue
            loop = loops[b]
            if loop is not None:  # the estimator's samples at..k1 − 1 (τ applied from each on), before the update at k1
                loop.sample_block(ts[at[b]:k1[b]], states[b, at[b]:k1[b]], taus[b, at[b]:k1[b]])
            lo, hi = int(at[b]) + 1, int(k1[b]) + (1 if k1[b] < steps else 0)  # the samples run through
            if loop is not None and hi - lo > 1:  # those before the update only accumulate: at once
                lo += loop.accumulate(ts[lo:hi - 1], vs[vrow[b], lo:hi - 1])
            for k in range(lo, hi):
                observe(b, k)
            at[b] = k1[b]
    return _results(ts, every, records, states, taus, cur, stopped, events)


def _one_by_one(plants: Sequence[Plant], laws: Sequence[EntrainmentLaw], states0: Sequence[FloatArray],
                duration: float, control_period: float, plant_step: float, loops: Sequence[SpeedLoop | None],
                envelope: Envelope | None, record_every: int, tracking: TrackingRule | None,
                torque_limit: float, command_limit: float) -> BatchResult:
    """The members on plants the kernel does not drive (a MuJoCo world), each by the Python loop of
    :func:`~fliptail_control.offline.closed_loop.simulate`, one after the other: the trajectories every
    ``record_every``-th instant and when a member left the envelope. Unlike the kernel's, a diverged member's
    trajectory holds its initial state only (the Python loop raises where it leaves; every caller measures nothing of
    a diverged run). Each member needs a plant of its own: a MuJoCo plant holds state beyond the stack's."""
    from fliptail_control.offline.closed_loop import simulate

    if len({id(p) for p in plants}) != len(plants):
        raise ConfigError("members of a batch on plants the compiled kernel does not drive (MuJoCo) need a plant "
                          "each: such a plant holds state beyond the stack's")
    every = integer("record_every", record_every, 1, 10**9, ConfigError)
    trajectories: list[Trajectory] = []
    diverged: list[float | None] = []
    for plant, law, x0, loop in zip(plants, laws, states0, loops, strict=True):
        try:
            tr = simulate(plant, law, x0, duration, control_period, plant_step, speed_loop=loop, envelope=envelope,
                          tracking=tracking, torque_limit=torque_limit, command_limit=command_limit)
        except DivergenceError as exc:
            x = np.asarray(x0, dtype=float)[None].copy()
            trajectories.append(Trajectory(np.zeros(1), x, np.zeros((1, plant.n))))
            diverged.append(exc.t if exc.t is not None else duration)
            continue
        trajectories.append(Trajectory(tr.t[::every], tr.state[::every], tr.tau[::every], tr.loop))
        diverged.append(None)
    return BatchResult(trajectories, diverged)


def _run_round(at: np.ndarray, k1: np.ndarray, blocks: np.ndarray, active: np.ndarray, arrays: tuple[Any, ...],
               body: tuple[Any, ...], env: FloatArray, out: np.ndarray) -> None:
    """One round of the batch: the lane blocks from their instant ``at`` to ``k1``, then the other active members one by
    one (``arrays``: the states, trajectories, samples and laws; ``body``: :func:`_plant_arrays`)."""
    if blocks.size:
        lane_args: tuple[Any, ...] = (at[blocks[:, 0]].copy(), k1[blocks[:, 0]].copy(), blocks, *arrays, *body[1:9], env, out)
        run_blocks(*lane_args)  # a numba dispatcher: its arity is checked when it is called
    if active.any():
        member_args: tuple[Any, ...] = (at, k1, *arrays, *body, env, active, out)
        _batch(*member_args)


def _speed_samples(loops: Sequence[SpeedLoop | None], cur: FloatArray, n: int, steps: int) -> tuple[np.ndarray, FloatArray]:
    """Where each member with a speed loop keeps its samples of v (its row of the second array; -1 for none), the
    first sample in."""
    vrow = np.full(len(loops), -1, dtype=np.int64)
    with_loop = [b for b, loop in enumerate(loops) if loop is not None]
    vrow[with_loop] = np.arange(len(with_loop))
    vs = np.empty((len(with_loop), steps + 1))
    vs[:, 0] = speed(cur[with_loop], n)
    return vrow, vs


def _batch_shape(plants: Sequence[Plant], laws: Sequence[EntrainmentLaw], states0: Sequence[FloatArray],
                 loops: Sequence[SpeedLoop | None], duration: float, control_period: float,
                 record_every: int) -> tuple[int, int, int, FloatArray]:
    """Refuse a batch that cannot run (ConfigError naming why); else (n, control periods, record_every, the initial
    states as one (count, 2n + 2) array)."""
    count = len(plants)
    if not (len(laws) == count == len(states0)) or count == 0:
        raise ConfigError(f"a batch needs as many laws and initial states as plants (got {count} plants, {len(laws)} laws, "
                          f"{len(states0)} states; at least one)")
    if len(loops) != count:
        raise ConfigError(f"speed_loops must have one entry (or None) per member, got {len(loops)} for {count}")
    duration = positive("duration", duration, "s")
    control_period = in_range("control period", control_period, 1e-6, 10.0, "s", ConfigError)
    n = plants[0].n
    if any(p.n != n for p in plants) or any(law.n != n for law in laws):
        raise ConfigError("every member of a batch must have the same number of links")
    steps = round(duration / control_period)
    if steps < 1:
        raise ConfigError(f"duration {duration:g} s is shorter than one control period ({control_period:g} s)")
    every = integer("record_every", record_every, 1, steps, ConfigError)
    if every > 1 and any(loop is not None and loop.estimator is not None for loop in loops):
        raise ConfigError("a speed loop that identifies the world needs every control instant: record_every must be 1")
    if steps % every:
        raise ConfigError(f"record_every = {every} does not divide the {steps} control periods of the run: choose a "
                          f"divisor, or a duration that is a whole number of {every} control periods")
    m = state_size(n)
    cur = np.empty((count, m))
    for b, x0 in enumerate(states0):
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (m,):
            raise ConfigError(f"initial state {b} must have 2n+2 = {m} entries, got {x0.shape}")
        cur[b] = x0
    return n, steps, every, cur


def _results(ts: FloatArray, every: int, records: int, states: FloatArray, taus: FloatArray, cur: FloatArray,
             stopped: Sequence[int | None], events: Sequence[list[LoopEvent]]) -> BatchResult:
    """Each member's trajectory (a view of the batch's arrays when it ran to the end) and when it left the envelope."""
    trajectories, diverged = [], []
    t_rec = ts[::every]
    for b in range(len(stopped)):
        end = stopped[b]
        if end is None:
            # views of the batch's arrays: no copy of what may be gigabytes; the last instant has no torque of its own
            taus[b, records] = taus[b, records - 1] if records > 0 else taus[b, records]
            trajectories.append(Trajectory(t_rec, states[b], taus[b], events[b]))
        else:
            # up to the last recorded instant, then the state that left the envelope
            r = end // every
            t_b = np.append(t_rec[: r + 1], ts[end]) if end % every else t_rec[: r + 1]
            x_b = np.vstack((states[b, : r + 1], cur[b])) if end % every else states[b, : r + 1]
            tau_b = np.vstack((taus[b, : r + 1], taus[b, r])) if end % every else taus[b, : r + 1].copy()
            if not end % every:
                tau_b[r] = tau_b[r - 1] if r > 0 else tau_b[r]
            trajectories.append(Trajectory(t_b, x_b, tau_b, events[b]))
        diverged.append(None if end is None else float(ts[end]))
    return BatchResult(trajectories, diverged)


def kernel_body(plant: Plant) -> bool:
    """Whether the compiled kernels drive this body (the bilinear model and the exact fliptail; not a MuJoCo world)."""
    return isinstance(plant, (BilinearPlant, NonlinearFliptail))


def compiled(plant: Plant, laws: Sequence[EntrainmentLaw | None]) -> bool:
    """Whether :func:`run_sampled` can run this loop: a body the kernel knows and law (12)'s gain sets throughout (run
    as law (12) or as its tracking law)."""
    return kernel_body(plant) and all(isinstance(law, EntrainmentLaw) for law in laws)


def run_sampled(plant: Plant, law: EntrainmentLaw, x0: FloatArray, ts: FloatArray, control_period: float, plant_step: float,
                envelope: Envelope, speed_loop: SpeedLoop | None = None,
                schedule: Sequence[tuple[float, EntrainmentLaw]] = (), targets: Sequence[tuple[float, float]] = (),
                progress: Any = None, worlds: Sequence[tuple[float, Plant]] = (),
                tracking: TrackingRule | None = None, torque_limit: float = TORQUE_LIMIT,
                command_limit: float = TORQUE_LIMIT) -> Trajectory:
    """The sampled loop of :func:`~fliptail_control.offline.closed_loop.simulate` on the compiled kernel (the caller
    has validated the arguments; ``schedule`` and ``targets`` sorted by time, ``ts`` the control instants).

    The kernel runs from one event to the next: a scheduled law, a target change, a change of world, an update of
    the speed loop, a progress tick. At each event instant t_k the order is simulate's: the laws due, the targets due, the loop's
    sample of v(t_k), then τ_k. The loop's samples between two of its updates only accumulate, so they are given to
    it after the kernel has run through them."""
    steps = ts.size - 1
    n = plant.n
    states = np.empty((steps + 1, state_size(n)))
    states[0] = x0
    cur = np.array(x0, dtype=float)
    none = np.empty(0)
    taus = np.empty((steps + 1, n))
    body = tuple(a[0] for a in _plant_arrays([plant], n))
    sub = rk4_steps(control_period, plant_step)
    env_arr = envelope.as_array(torque_limit, command_limit)
    in_force: SampledLaw = law if tracking is None else tracking.law(law)
    gains = list(in_force.kernel_arrays(0.0))
    period_ns = round(control_period * 1e9)
    laws = [(instant_at(ts, t), g) for t, g in schedule]
    changes = [(instant_at(ts, t), p) for t, p in worlds]
    due_targets = [(instant_at(ts, t), v) for t, v in targets] if speed_loop is not None else []
    events: list[LoopEvent] = []
    k = 0
    while k < steps:
        while laws and laws[0][0] <= k:
            scheduled = laws.pop(0)[1]
            in_force = scheduled if tracking is None else tracking.law(scheduled, in_force)
            gains = list(in_force.kernel_arrays(float(ts[k])))
        while changes and changes[0][0] <= k:
            body = tuple(a[0] for a in _plant_arrays([changes.pop(0)[1]], n))
        if speed_loop is not None:
            due: list[float] = []
            while due_targets and due_targets[0][0] <= k:
                due.append(due_targets.pop(0)[1])
            changed = loop_sample(speed_loop, float(ts[k]), float(speed(states[k], n)), due, events)
            if changed is not None:
                in_force = law_of_design(changed, in_force, tracking)
                gains = list(in_force.kernel_arrays(float(ts[k])))
        k1 = min(steps, (k // 1000 + 1) * 1000)
        for pending in (laws, due_targets, changes):
            if pending:
                k1 = min(k1, pending[0][0])
        if speed_loop is not None and not math.isnan(speed_loop.next_update):
            k1 = min(k1, max(instant_at(ts, speed_loop.next_update), k + 1))
        args: tuple[Any, ...] = (k, k1, cur, states, taus, none, 1, control_period, sub, period_ns, *gains, *body, env_arr)
        bad = _member(*args)
        if bad != RUNNING:
            raise DivergenceError(f"at t = {ts[bad]:.4f} s {envelope.violation(states[bad], n)}", float(ts[bad]))
        if speed_loop is not None:
            speed_loop.sample_block(ts[k:k1], states[k:k1], taus[k:k1])  # the estimator's (τ applied from each on)
            for j in range(k + 1, k1):
                if speed_loop.observe(float(ts[j]), float(speed(states[j], n))) is not None:
                    raise AssertionError(f"the speed loop moved the design at t = {ts[j]} s, before its update at "
                                         f"{speed_loop.next_update} s")
        if progress is not None and k1 % 1000 == 0:
            progress(float(ts[k1]))
        k = k1
    taus[steps] = taus[steps - 1]
    if progress is not None:
        progress(float(ts[steps]))
    return Trajectory(ts, states, taus, events)
