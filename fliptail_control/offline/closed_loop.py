"""The offline closed loop: the same plant and law objects as the ROS graph, wired directly.

The law is sampled every ``control_period`` and its torque held (zero-order hold) while the
plant is integrated with RK4 substeps of at most ``plant_step``. This is what the simulator
and controller nodes do over DDS, without the transport.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fliptail_control.offline.batch import compiled, law_of_design, run_sampled
from fliptail_control.offline.trajectory import LoopEvent, Trajectory, control_instants, loop_sample
from fliptail_control.theory.law import EntrainmentLaw, SampledLaw, closed_loop, sampled_step
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_control.theory.tracking import TrackingRule
from fliptail_sim.plant import Plant, random_initial_state, rk4_advance
from fliptail_sim.state import speed, state_size
from fliptail_sim.stepping import TORQUE_LIMIT, Envelope
from fliptail_sim.validation import ConfigError, DivergenceError, FloatArray, in_range, positive
from fliptail_sim.worlds import hand_over

__all__ = ["LoopEvent", "Trajectory", "random_initial_state", "simulate"]


#: The most control periods one offline run records (2.8 hours at 1 kHz; 1.4 GB of trajectory for n = 5).
MAX_STEPS = 10**7


def simulate(
    plant: Plant,
    law: EntrainmentLaw | None,
    state0: FloatArray,
    duration: float,
    control_period: float | None = 1e-3,
    plant_step: float = 1e-3,
    schedule: list[tuple[float, EntrainmentLaw]] | None = None,
    record_period: float = 0.01,
    speed_loop: SpeedLoop | None = None,
    targets: list[tuple[float, float]] | None = None,
    envelope: Envelope | None = None,
    progress: Callable[[float], None] | None = None,
    reference: bool = False,
    worlds: list[tuple[float, Plant]] | None = None,
    tracking: TrackingRule | None = None,
    torque_limit: float = TORQUE_LIMIT,
    command_limit: float = TORQUE_LIMIT,
) -> Trajectory:
    """Run the closed loop for ``duration`` seconds.

    With a ``control_period`` the law is sampled and held (what the ROS graph does) and every
    control instant is recorded. With ``control_period=None`` the law is evaluated inside every
    RK4 stage (the continuous-time loop of Theorem 4.1), recorded every ``record_period``.
    ``schedule`` holds (time, law) pairs: from that time on the new law is used, as when the
    designer pushes new gains to the controller. ``law=None`` applies zero torque.

    ``speed_loop`` (sampled loops only) closes the outer speed loop: at every control instant t_k,
    first the target changes of ``targets`` due by then ((time, target) pairs), then the head speed
    v(t_k) goes to the loop, and a design it returns is in force from t_k on, the order the designer
    and the controller keep in a lockstep run. Its updates are in ``Trajectory.loop``.

    A state that leaves ``envelope`` (default: the simulator's, :class:`~fliptail_sim.stepping.Envelope`) or
    becomes non-finite raises :class:`~fliptail_sim.validation.DivergenceError` naming what diverged and when,
    as the simulator node stops its run.

    ``torque_limit`` (sampled loops): every τ is saturated at ±torque_limit N·m before it is applied and recorded, as
    the simulator node saturates its commands (its ``torque_limit``, the same default); ``math.inf`` for the law's own
    torques (a safety check that wants to see what would be cut). The continuous-time loop is never saturated.

    ``progress`` (sampled loops) hears the simulated time about every 1,000 control periods and at the end.

    ``worlds`` (sampled loops) holds (time, plant) pairs: from the first control instant at or after that time on,
    the state is advanced in that plant (a world that changes during the run, as the simulator node's world
    parameters set at runtime; :func:`~fliptail_sim.worlds.changed_world`). Its joints must be the first plant's.

    A sampled loop of law (12) on the bilinear or the exact body runs on the compiled kernel of
    :mod:`~fliptail_control.offline.batch` (``benchmarks/bench_batch.py`` measures it against the Python loop); it
    computes what the Python loop computes, operation for operation, and what the lockstep graph computes, to the
    last bit. Other
    plants, zero torque, the continuous loop, or ``reference=True`` take the Python loop: one call of
    ``law.torque`` and ``plant.advance`` per control period.

    ``tracking`` (sampled loops) replaces law (12) by the tracking controller of
    :mod:`~fliptail_control.theory.tracking`: every gain set of the run (``law``, ``schedule``, the speed loop's
    designs) becomes the command of its natural oscillation, tracked by PD feedback, its phase continued across
    changes (what the controller node does with ``law: tracking``), on the compiled kernel like law (12).
    """
    envelope = envelope or Envelope()
    duration = positive("duration", duration, "s")
    if control_period is None:
        if speed_loop is not None:
            raise ConfigError("the speed loop needs a sampled loop (a control period), as on the ROS graph")
        if tracking is not None:
            raise ConfigError("the tracking controller is a sampled law: give a control period")
        return _simulate_continuous(plant, law, state0, duration, plant_step, schedule, record_period, envelope)
    control_period = in_range("control period", control_period, 1e-6, 10.0, "s", ConfigError)
    steps = round(duration / control_period)
    if steps > MAX_STEPS:
        raise ConfigError(f"{steps} control periods ({duration:g} s at {control_period:g} s) is more than this loop runs "
                          f"({MAX_STEPS}); shorten the duration or lengthen the control period")
    if steps < 1:
        raise ConfigError(f"duration {duration:g} s is shorter than one control period ({control_period:g} s)")
    n = plant.n
    x = np.asarray(state0, dtype=float).copy()
    if x.shape != (state_size(n),):
        raise ConfigError(f"initial state must have 2n+2 = {state_size(n)} entries, got {x.shape}")
    pending = sorted(schedule or [], key=lambda p: p[0])
    pending_targets = sorted(targets or [], key=lambda p: p[0])
    pending_worlds = sorted(worlds or [], key=lambda p: p[0])
    if any(p.n != n for _, p in pending_worlds):
        raise ConfigError(f"every world of the schedule must have the first one's n = {n} joints")
    ts = control_instants(control_period, steps)
    if tracking is not None and law is None:
        raise ConfigError("the tracking controller needs a gain set to track the natural oscillation of")
    if not reference and all(compiled(p, [law, *(g for _, g in pending)]) for p in (plant, *(q for _, q in pending_worlds))):
        assert law is not None
        return run_sampled(plant, law, x, ts, control_period, plant_step, envelope, speed_loop, pending, pending_targets,
                           progress, pending_worlds, tracking, torque_limit, command_limit)
    first = law if tracking is None or law is None else tracking.law(law)
    return _simulate_python(plant, first, x, ts, control_period, plant_step, envelope, speed_loop, pending,
                            pending_targets, progress, pending_worlds, tracking, torque_limit, command_limit)


def _simulate_python(plant: Plant, law: SampledLaw | None, x: FloatArray, ts: FloatArray, control_period: float,
                     plant_step: float, envelope: Envelope, speed_loop: SpeedLoop | None,
                     pending: list[tuple[float, EntrainmentLaw]], pending_targets: list[tuple[float, float]],
                     progress: Callable[[float], None] | None,
                     pending_worlds: list[tuple[float, Plant]] | None = None,
                     tracking: TrackingRule | None = None, torque_limit: float = TORQUE_LIMIT,
                     command_limit: float = TORQUE_LIMIT) -> Trajectory:
    """The sampled loop one control period at a time in Python (:func:`~fliptail_control.theory.law.sampled_step`):
    the reference the compiled loop is held to, and the loop of plants and laws the kernel does not know."""
    n = plant.n
    steps = len(ts) - 1
    states = np.empty((steps + 1, state_size(n)))
    taus = np.zeros((steps + 1, n))
    events: list[LoopEvent] = []
    for k in range(steps + 1):
        t = float(ts[k])
        while pending and pending[0][0] <= t + 1e-12:
            scheduled = pending.pop(0)[1]
            law = scheduled if tracking is None else tracking.law(scheduled, law)
        while pending_worlds and pending_worlds[0][0] <= t + 1e-12:
            plant = hand_over(plant, pending_worlds.pop(0)[1])
        states[k] = x
        if k == steps:
            break
        if speed_loop is not None:
            due: list[float] = []
            while pending_targets and pending_targets[0][0] <= t + 1e-12:
                due.append(pending_targets.pop(0)[1])
            changed = loop_sample(speed_loop, t, float(speed(x, n)), due, events)
            if changed is not None:
                law = law_of_design(changed, law, tracking)
        taus[k], x = sampled_step(plant, law, x, control_period, plant_step, t, torque_limit, command_limit)
        if speed_loop is not None:
            speed_loop.sample(t, states[k], taus[k])
        if not envelope.inside(x, n):
            raise DivergenceError(f"at t = {ts[k + 1]:.4f} s {envelope.violation(x, n)}", float(ts[k + 1]))
        if progress is not None and k % 1000 == 999:
            progress(float(ts[k + 1]))
    taus[steps] = taus[steps - 1]
    if progress is not None:
        progress(float(ts[steps]))
    return Trajectory(ts, states, taus, events)


def _simulate_continuous(
    plant: Plant,
    law: EntrainmentLaw | None,
    state0: FloatArray,
    duration: float,
    step: float,
    schedule: list[tuple[float, EntrainmentLaw]] | None,
    record_period: float,
    envelope: Envelope,
) -> Trajectory:
    """The continuous-time loop of Theorem 4.1: law (12) inside every RK4 stage, recorded every ``record_period``, the
    state checked against ``envelope`` at every record."""
    n = plant.n
    zero = np.zeros(n)
    per_record = max(1, round(record_period / step))
    h = record_period / per_record
    records = round(duration / record_period)
    pending = sorted(schedule or [], key=lambda p: p[0])
    x = np.asarray(state0, dtype=float).copy()
    ts = np.arange(records + 1) * record_period
    states = np.empty((records + 1, state_size(n)))
    taus = np.zeros((records + 1, n))
    field = closed_loop(plant, law)
    for k in range(records + 1):
        while pending and pending[0][0] <= ts[k] + 1e-12:
            law = pending.pop(0)[1]
            field = closed_loop(plant, law)
        states[k] = x
        taus[k] = zero if law is None else law.torque_at(x)
        if k < records:
            with np.errstate(all="ignore"):
                x = rk4_advance(field, x, zero, record_period, h)
            if not envelope.inside(x, n):
                raise DivergenceError(f"at t = {ts[k + 1]:.4f} s {envelope.violation(x, n)}", float(ts[k + 1]))
    return Trajectory(ts, states, taus)
