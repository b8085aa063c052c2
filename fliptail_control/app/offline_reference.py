"""The offline closed loop beside a ``fliptail up`` run: the same model, world, design, seed, rates, envelope, limits,
speed loop and controller, simulated in-process (lockstep = offline). Apart from :mod:`~fliptail_control.app.report`
so that the graph's clients (``fliptail status``, ``set-speed``) format a report without importing the simulation.
"""

from __future__ import annotations

from typing import Any

from fliptail_control.analysis.steady_state import whole_cycle_mean, window_mean
from fliptail_control.app.config import mujoco_options, world_body
from fliptail_control.offline.closed_loop import Trajectory, simulate
from fliptail_control.offline.twin import Twin
from fliptail_control.policy.requests import DEFAULTS, SETTINGS, design_from_values
from fliptail_control.theory.design import Design
from fliptail_control.theory.identification import WorldEstimator
from fliptail_control.theory.speed_loop import DEFAULT_GAIN, DEFAULT_UPDATE_PERIODS, SpeedLoop
from fliptail_control.theory.tracking import TrackingRule
from fliptail_control.theory.world_design import IDENTIFY_HORIZON
from fliptail_sim.envelope import TORQUE_LIMIT, Envelope
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import random_initial_state
from fliptail_sim.worlds import make_plant

__all__ = ["offline_reference", "offline_run"]


def offline_run(settings: dict[str, Any], sim: dict[str, Any], duration: float, world: dict[str, Any] | None = None,
                speed_loop: bool = False, identify: bool = False, controller: dict[str, Any] | None = None,
                twin: bool = False) -> tuple[Trajectory, Design]:
    """The offline closed loop of a ``fliptail up`` run: same model, world, design, seed, control period, envelope,
    torque limit and speed loop
    (``identify``: the loop identifies the world, as the designer's with ``identify``, keeping what the settings'
    ``identify_priority`` says; ``twin``: its search is guided
    by the world's twin, as the designer's with ``speed_loop_twin``) and the same controller
    (``controller``: the plan's ``law`` and ``tracking_bandwidth``; default law (12)).

    Returns the trajectory and the design in force at its end.
    """
    body = FliptailParameters.from_mapping(settings)  # the model the designer and the controller assume
    d = design_from_values(body, {k: {**DEFAULTS, **settings}[k] for k in SETTINGS})
    simulated = world_body(settings, world or {})
    kind = str(sim.get("model", "bilinear"))
    plant = make_plant(simulated, kind, mujoco_options(sim, kind) if kind == "mujoco" else None)
    loop = None
    if speed_loop:
        loop = SpeedLoop.from_design(d, d.target_speed, (float(settings["kappa_min"]), float(settings["kappa_max"])),
                                     float(settings["alpha_max"]), float(settings.get("speed_loop_gain", DEFAULT_GAIN)),
                                     int(settings.get("speed_loop_periods", DEFAULT_UPDATE_PERIODS)),
                                     WorldEstimator(body, horizon=IDENTIFY_HORIZON) if identify else None,
                                     Twin(body, float(sim["control_period"])) if twin else None,
                                     str(settings.get("identify_priority", "speed")))
    x0 = random_initial_state(body.n, int(sim.get("seed", 0)))
    tracking = (TrackingRule(d.model, float(controller["tracking_bandwidth"]))
                if controller is not None and controller.get("law") == "tracking" else None)
    # the simulator's limits: its envelope stops the run, its torque_limit saturates the law; the controller's
    # command_limit scales the law's torque down first (lockstep = offline)
    tr = simulate(plant, d.law(), x0, duration, float(sim["control_period"]), float(sim["plant_step"]), speed_loop=loop,
                  tracking=tracking, envelope=Envelope.from_mapping(sim),
                  torque_limit=float(sim.get("torque_limit", TORQUE_LIMIT)),
                  command_limit=float((controller or {}).get("command_limit", TORQUE_LIMIT)))
    return tr, (loop.design if loop is not None else d)


def offline_reference(settings: dict[str, Any], sim: dict[str, Any], duration: float, world: dict[str, Any] | None = None,
                      speed_loop: bool = False, identify: bool = False, controller: dict[str, Any] | None = None,
                      twin: bool = False) -> tuple[float, float]:
    """The offline closed loop's average speed over the last 10 periods of the design in force at the end: over the
    window of 10 design periods (as the simulator's status), and over whole ripple cycles of 10 gait periods."""
    tr, d = offline_run(settings, sim, duration, world, speed_loop, identify, controller, twin)
    period = d.oscillation.period
    return window_mean(tr.t, tr.v, float(tr.t[-1]), 10 * period), whole_cycle_mean(tr.t, tr.v, period, 10)
