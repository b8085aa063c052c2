"""``fliptail simulate``'s work: the offline closed loop of a design on a world, and what it swam.

The design is made on the model; law (12) then drives the world (by default the model itself, else a world spec
of :func:`~fliptail_control.app.config.parse_world`), sampled at ``control_rate`` (0: the continuous-time law), with
the speed loop optional. The result is measured over the last whole periods of the design in force at the end.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fliptail_control.analysis.energy import body_energy
from fliptail_control.analysis.steady_state import steady_profile, whole_cycle_mean
from fliptail_control.app.config import mujoco_options, parse_world, world_body
from fliptail_control.offline.closed_loop import random_initial_state, simulate
from fliptail_control.offline.twin import Twin
from fliptail_control.theory.design import Design
from fliptail_control.theory.identification import WorldEstimator
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_control.theory.tracking import BANDWIDTH_RANGE, CONTROLLERS, DEFAULT_BANDWIDTH, TrackingRule
from fliptail_control.theory.world_design import IDENTIFY_HORIZON, checked_priority, not_designable
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.mujoco_world import MujocoPlant
from fliptail_sim.validation import ConfigError, choice, in_range
from fliptail_sim.worlds import changed_world, make_plant

__all__ = ["SimulateRun", "simulate_design"]


@dataclass(frozen=True)
class SimulateRun:
    """What an offline run swam: the JSON-ready result, the design in force at its end, the world, the periods."""

    result: dict[str, Any]
    design: Design
    final: Design
    world: FliptailParameters
    periods: int
    loop: SpeedLoop | None


def _estimate_at_end(loop: SpeedLoop | None) -> dict[str, Any] | None:
    """The loop's identification at the end of a run (``--identify``): the estimate (or None), and, when the loop
    did not design for the world, why not (:func:`~fliptail_control.theory.world_design.not_designable`)."""
    if loop is None or loop.estimator is None:
        return None
    est = loop.estimator.estimate()
    used = loop.identified is not None
    why = None if used else not_designable(est, loop.model, loop.path.body)
    if not used and why is None and loop.unreachable is not None:
        why = (f"the identified body's design path does not reach the target {loop.target:g} m/s, or there is none "
               "(--identify-priority shape swims the path's end there)")
    return {"estimate": est.summary() if est is not None else None, "designed_for": used, "why_not": why}


def simulate_design(d: Design, world_spec: str | None, model: str, duration: float, control_rate: float,
                    plant_step: float, seed: int, speed_loop: bool,
                    progress: Callable[[float], None] | None = None, identify: bool = False, twin: bool = True,
                    world_changes: list[tuple[float, dict[str, float]]] | None = None, controller: str = "entrainment",
                    tracking_bandwidth: float | None = None, identify_priority: str = "speed") -> SimulateRun:
    """Run law (12) of ``d`` (``controller="tracking"``: the tracking baseline of theory/tracking.py, bandwidth
    ``tracking_bandwidth``) on the world from a random state (``seed``) and measure the last ≤ 10 whole periods;
    ``identify``: the speed loop identifies the world and designs for it (theory/world_design.py; ``identify_priority``:
    what it keeps where the identified body's path does not reach the target, PRIORITIES); ``twin``: its search
    for the world's fastest gait swims the twin's guess first (offline/twin.py; law (12) only);
    ``world_changes``: (sim time, world parameters) pairs, the world changing during the run as a scenario's
    ``world:`` steps change the simulator's."""
    duration = in_range("--duration", duration, 0.0, 1e4, "s", ConfigError, lo_open=True)
    plant_step = in_range("--plant-step", plant_step, 1e-6, 0.1, "s", ConfigError)
    world = parse_world(world_spec) if world_spec else {}
    model_kind = str(world.pop("model", model))
    options = mujoco_options(world, model_kind)
    simulated = world_body({k: getattr(d.body, k) for k in d.body.FIELDS}, world)
    plant = make_plant(simulated, model_kind, options)
    x0 = random_initial_state(d.body.n, np.random.default_rng(seed))
    period = None if control_rate == 0 else 1.0 / in_range("--control-rate", control_rate, 1.0, 1e5,
                                                           "Hz (or 0 for the continuous law)", ConfigError)
    loop = None
    if speed_loop:
        if period is None:
            raise ConfigError("--speed-loop needs a sampled loop: give --control-rate > 0")
        estimator = WorldEstimator(d.body, horizon=IDENTIFY_HORIZON) if identify else None
        guide = Twin(d.body, period) if twin and controller == "entrainment" else None  # the twin simulates law (12)
        loop = SpeedLoop.from_design(d, d.target_speed, estimator=estimator, guide=guide, priority=identify_priority)
    elif identify:
        raise ConfigError("--identify is the speed loop's: give --speed-loop too")
    checked_priority(identify_priority, identify)
    worlds, changed = [], simulated
    for t_change, values in sorted(world_changes or [], key=lambda c: c[0]):
        in_range("a world change's time", t_change, 0.0, duration, "s", ConfigError, hi_open=True)
        changed = changed_world(changed, values)
        worlds.append((t_change, make_plant(changed, model_kind, options)))
    controller = choice("--controller", controller, CONTROLLERS, ConfigError)
    bandwidth = DEFAULT_BANDWIDTH if tracking_bandwidth is None else in_range(
        "--tracking-bandwidth", tracking_bandwidth, *BANDWIDTH_RANGE, "× the gait frequency", ConfigError)
    if tracking_bandwidth is not None and controller != "tracking":
        raise ConfigError("--tracking-bandwidth is the tracking controller's: give --controller tracking too")
    tracking = TrackingRule(d.model, bandwidth) if controller == "tracking" else None
    if tracking is not None and period is None:
        raise ConfigError("--controller tracking is a sampled law: give --control-rate > 0")
    tr = simulate(plant, d.law(), x0, duration, period, plant_step, speed_loop=loop, progress=progress, worlds=worlds,
                  tracking=tracking)
    final = loop.design if loop is not None else d
    osc = final.oscillation
    periods = min(10, int(duration / osc.period) - 1)
    if periods < 1:
        raise ConfigError(f"--duration {duration:g} s is shorter than two periods of the design ({osc.period:.3g} s); "
                          "nothing to measure")
    prof = steady_profile(tr.t, tr.theta, osc.omega, periods, osc.amplitudes, osc.phases)
    assert prof.amplitude_error_pct is not None and prof.phase_error_deg is not None
    result: dict[str, Any] = {
        "design": final.summary(),
        "duration_s": duration,
        "control_rate_hz": control_rate,
        "controller": {"law": controller, "tracking_bandwidth": bandwidth},
        "model": model_kind,
        "mujoco": options,
        "world": {k: getattr(simulated, k) for k in simulated.FIELDS},
        "world_changes": [{"t": t_c, **values} for t_c, values in sorted(world_changes or [], key=lambda c: c[0])],
        "world_at_end": {k: getattr(changed, k) for k in changed.FIELDS},
        "average_speed": whole_cycle_mean(tr.t, tr.v, osc.period, periods),
        "target_speed": d.target_speed,
        "predicted_speed": final.predicted_speed,
        "frequency_shift_pct": 100 * (prof.omega / osc.omega - 1),
        "amplitude_error_pct": prof.amplitude_error_pct.tolist(),
        "phase_error_deg": prof.phase_error_deg.tolist(),
        "speed_loop": loop.state() if loop is not None else {"enabled": False},
        "world_identified": (loop.identified.summary() if loop is not None and loop.identified is not None else None),
        "world_estimate": _estimate_at_end(loop),
        "energy": body_energy(changed, tr.t, tr.theta, tr.tau, tr.x, osc.period, periods).as_dict(),
    }
    if isinstance(plant, MujocoPlant) and period is not None:
        steps = round(periods * osc.period / period)
        drift = plant.drift(steps)
        x, y, yaw = plant.pose()
        result["head"] = {"lateral_drift_m_per_period": drift["lateral_m"] / periods,
                          "heading_change_deg_per_period": drift["heading_change_deg"] / periods,
                          "pose_at_end": {"x": x, "y": y, "yaw_deg": math.degrees(yaw)},
                          "chain_asymmetry_rad": plant.asymmetry()}
    return SimulateRun(result, d, final, simulated, periods, loop)
