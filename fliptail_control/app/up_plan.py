"""``fliptail up``, step 1: the plan. What to start, with which parameters, in which environment; every refusal
(a bad option, file, world or scenario; discovery off) before anything starts. No ROS."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fliptail_control.app.config import (
    GraphEnvironment,
    Scenario,
    check_steps_fit,
    config_dir,
    graph_environment,
    load_parameters,
    load_scenario,
    mujoco_options,
    parse_world,
    world_body,
)
from fliptail_control.policy.pairing import GAINS_WAIT_TIMEOUT
from fliptail_control.policy.requests import DEFAULTS
from fliptail_control.theory.strategies import STRATEGIES
from fliptail_control.theory.tracking import BANDWIDTH_RANGE, CONTROLLERS, DEFAULT_BANDWIDTH
from fliptail_control.theory.world_design import checked_priority
from fliptail_sim import wire
from fliptail_sim.envelope import TORQUE_LIMIT, TORQUE_LIMIT_RANGE
from fliptail_sim.ros.priority import PRIORITY_RANGE
from fliptail_sim.stepping import LOCKSTEP_COMMAND_TIMEOUT
from fliptail_sim.validation import ConfigError, FliptailError, choice, in_range, integer

#: The nodes of the graph: name -> module run with ``python -m``.
NODE_MODULES: dict[str, str] = {
    "designer": "fliptail_control.ros.designer_node",
    "controller": "fliptail_control.ros.controller_node",
    "simulator": "fliptail_sim.ros.simulator_node",
    "recorder": "fliptail_control.ros.recorder_node",
}
#: Children ``--respawn`` may name, and how often each may be restarted in one run.
RESPAWNABLE = ("controller", "designer")
MAX_RESPAWNS = 5
#: The order in which ``up`` stops its children, group by group: the clock first, the recorder (closing the bag) last;
#: the controller and the designer together (neither needs the other to stop; one at a time took 0.66 s of a 1 s run).
STOP_ORDER = (("simulator",), ("controller", "designer"), ("recorder",))


#: Lockstep with the speed loop: the simulator waits for a command this much longer than the controller waits at the
#: redesign barrier (wall s), so that a slow redesign ends at the controller's timeout with the gains in force, not
#: at the simulator's with zero torque.
BARRIER_MARGIN = 1.0

@dataclass(frozen=True)
class UpOptions:
    """What ``fliptail up`` is asked to do (the command line's options, typed)."""

    params: Path | None = None
    duration: float | None = None
    scenario: Path | None = None
    domain_id: int | None = None
    mode: str | None = None
    control_rate: float | None = None
    seed: int | None = None
    model: str | None = None
    quiet: bool = False
    offline: bool = True
    json: bool = False
    record: Path | None = None
    overwrite: bool = False
    report: Path | None = None
    world: str | None = None  # key=value pairs or a YAML file: the simulated body, where it differs from the model
    speed_loop: bool = False
    identify: bool = False  # the designer identifies the world online
    identify_priority: str = "speed"  # the designer's identify_priority (theory/world_design.py's PRIORITIES)
    twin: bool = True  # the speed loop's search swims the identified world's twin's guess first (law (12) only)
    respawn: tuple[str, ...] = ()  # children restarted, with the same command line, when they die
    controller: str | None = None  # the controller's law: entrainment (12) or tracking (default: the file's)
    tracking_bandwidth: float | None = None  # the tracking law's ω_c / ω (default: the file's)
    strict_realtime: bool = False  # exit 4 when a realtime run fell behind the wall clock or missed too many commands
    thread_priority: int | None = None  # the simulator's and controller's SCHED_FIFO priority (0: the default scheduler)
    strategy: str | None = None  # the designer's strategy (default: the file's); the controller starts on it too


#: The controller's gains_wait_timeout (wall s) in a lockstep speed-loop run with the twin: a guess simulates ~110 designs
#: in the designer while the controller holds the state at the barrier (0.7 s on an idle machine; a fresh-clone CI run
#: with two graphs on two loaded cores passed the default 5 s, and the graph parted from its offline loop).
TWIN_GAINS_WAIT = 30.0
#: Wall seconds ``up`` waits for the designer's first design (its start and its first design take a few seconds).
DESIGN_WAIT = 30.0


class GraphUnreachable(FliptailError):
    """``up`` cannot hear its own children: a one-line refusal (exit 2), not a traceback."""


def no_design_reason(waited: float, env: Mapping[str, str]) -> str:
    """Why no design arrived, as likely as can be told from the environment the children run in."""
    peers = env.get("ROS_STATIC_PEERS", "").strip()
    setting = f"ROS_AUTOMATIC_DISCOVERY_RANGE={env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')}" + (
        f", ROS_STATIC_PEERS={peers}" if peers else "")
    return (f"the designer ({wire.DESIGNER_NODE}) published no design on {wire.DESIGNER_NODE}/natural_oscillation within "
            f"{waited:g} s while its process runs: this process cannot hear the graph's nodes, most likely the discovery "
            f"settings ({setting}, ROS_DOMAIN_ID={env.get('ROS_DOMAIN_ID', '')}) or a blocked loopback or shared memory")


def second_terminal(domain: int, discovery: str) -> list[str]:
    """What ``up`` prints first: the ROS domain of the graph and the exact lines that reach it from another terminal."""
    env = f"ROS_DOMAIN_ID={domain} ROS_AUTOMATIC_DISCOVERY_RANGE={discovery}"
    return [f"fliptail up: the graph runs on ROS domain {domain} (discovery {discovery}); from a second terminal:",
            f"    {env} fliptail set-speed 0.26",
            f"    {env} ros2 param set {wire.DESIGNER_NODE} target_speed 0.26"]


@dataclass
class Plan:
    """What ``up`` starts: the parameter file and what it sets, the overrides of the simulator and the designer,
    the scenario, the duration and the children's environment."""

    options: UpOptions
    params_file: Path
    settings: dict[str, Any]  # the designer's settings (the model and the design)
    sim: dict[str, Any]  # the simulator's parameters, the overrides included
    sim_over: dict[str, Any]  # what up sets for the simulator beyond the file
    designer_over: dict[str, Any]  # what up sets for the designer beyond the file
    controller: dict[str, Any]  # the controller's law and tracking bandwidth (the file's, then the options)
    scenario: Scenario
    duration: float
    graph: GraphEnvironment
    lockstep: bool
    warnings: list[str] = field(default_factory=list)


def make_plan(options: UpOptions, environ: Mapping[str, str] | None = None) -> Plan:
    """The plan for ``options``; raises ConfigError with the reason for anything that cannot run."""
    params_file = options.params or config_dir() / "fliptail.yaml"
    settings = load_parameters(params_file, wire.DESIGNER_NODE)
    for key, value in DEFAULTS.items():
        settings.setdefault(key, value)
    sim = load_parameters(params_file, wire.SIMULATOR_NODE)
    controller_file = load_parameters(params_file, wire.CONTROLLER_NODE)
    scenario = load_scenario(options.scenario) if options.scenario else Scenario()
    duration = in_range("--duration", options.duration if options.duration is not None else (scenario.duration or 60.0),
                        0.0, 1e7, "simulated s", ConfigError, lo_open=True)
    check_steps_fit(scenario, duration)
    unknown = sorted(set(options.respawn) - set(RESPAWNABLE))
    if unknown:
        raise ConfigError(f"--respawn names {', '.join(unknown)}; it may name {', '.join(RESPAWNABLE)} (the simulator is the clock)")
    if options.record and options.record.exists() and not options.overwrite:
        raise ConfigError(f"{options.record} exists; refusing to overwrite it (pass --overwrite)")
    graph = graph_environment(os.environ if environ is None else environ, options.domain_id)
    sim_over: dict[str, Any] = {"duration": float(duration)}
    if options.mode:
        sim_over["mode"] = options.mode
    if options.control_rate is not None:  # the simulator's control_period: 1e-4 .. 1 s
        sim_over["control_period"] = 1.0 / in_range("--control-rate", options.control_rate, 1.0, 1e4, "Hz", ConfigError)
    if options.seed is not None:
        sim_over["seed"] = integer("--seed", options.seed, 0, 2**31 - 1, ConfigError)
    world = parse_world(options.world) if options.world else {}
    if options.model:
        if world.get("model", options.model) != options.model:
            raise ConfigError(f"--model {options.model} and --world model={world['model']} disagree; give one")
        world["model"] = options.model
    world_body(settings, world)  # refused here, with the reason, if the world is not a body or has other links
    mujoco_options(world, str(world.get("model", sim.get("model", "bilinear"))))  # and a MuJoCo option without MuJoCo
    sim_over.update(world)
    sim.update(sim_over)
    lockstep = sim.get("mode", "lockstep") == "lockstep"
    designer_over: dict[str, Any] = {k: sim_over[k] for k in ("control_period",) if k in sim_over}  # it designs within
    if options.identify:
        designer_over["identify"] = True
    if checked_priority(options.identify_priority, options.identify) != "speed":
        designer_over["identify_priority"] = settings["identify_priority"] = options.identify_priority
    controller = controller_settings(controller_file, options)
    if options.thread_priority is not None:  # the control pair only: the designer, up and a recorder are not in the loop
        sim_over["thread_priority"] = sim["thread_priority"] = controller["thread_priority"] = integer(
            "--thread-priority", options.thread_priority, *PRIORITY_RANGE, ConfigError)
    if not twin_on(options, controller):  # the twin simulates law (12): not the tracking controller's world
        designer_over["speed_loop_twin"] = False
    if options.strategy is not None:
        designer_over["strategy"] = settings["strategy"] = choice("--strategy", options.strategy, STRATEGIES, ConfigError)
    if options.speed_loop:  # on from t = 0; the barrier keeps lockstep redesigns at their instants (realtime has none)
        designer_over.update(speed_loop=True, redesign_barrier=lockstep)
        if lockstep:
            # a redesign that makes a design path (a newly identified world, the search handing back to integral
            # action: 0.1-0.8 s of CPU) keeps the controller at the barrier, up to its gains_wait_timeout: a lockstep
            # simulator waits longer than that instead of stepping on with zero torque
            barrier = float(controller_file.get("gains_wait_timeout", GAINS_WAIT_TIMEOUT))
            if twin_on(options, controller):  # a twin's guess (~110 simulated designs) waits there too
                barrier = controller["gains_wait_timeout"] = max(barrier, TWIN_GAINS_WAIT)
            wait = max(float(sim.get("lockstep_command_timeout", LOCKSTEP_COMMAND_TIMEOUT)), barrier + BARRIER_MARGIN)
            sim_over["lockstep_command_timeout"] = sim["lockstep_command_timeout"] = wait
    return Plan(options, params_file, settings, sim, sim_over, designer_over, controller,
                scenario, float(duration), graph, lockstep, list(graph.warnings))


def twin_on(options: UpOptions, controller: Mapping[str, Any]) -> bool:
    """Whether the designer's speed loop has its twin (:mod:`fliptail_control.offline.twin`): unless ``--no-twin``, and
    only under law (12), the law the twin simulates."""
    return options.twin and controller.get("law", "entrainment") == "entrainment"


def streams_read(options: UpOptions, controller: Mapping[str, Any]) -> bool:
    """Whether the designer reads the joint states from t = 0: to identify the world, or for its loop's twin."""
    return options.identify or (options.speed_loop and twin_on(options, controller))


def controller_settings(found: Mapping[str, Any], options: UpOptions) -> dict[str, Any]:
    """The controller's ``law``, ``tracking_bandwidth`` and ``command_limit``: the parameter file's (``found``, its controller
    parameters), then the options'; refused (ConfigError) outside :data:`~fliptail_control.theory.tracking.CONTROLLERS`
    and the bandwidth range."""
    law = str(options.controller or found.get("law", CONTROLLERS[0]))
    bandwidth = options.tracking_bandwidth if options.tracking_bandwidth is not None else found.get(
        "tracking_bandwidth", DEFAULT_BANDWIDTH)
    design = {"strategy": options.strategy} if options.strategy is not None else {}  # its first gains: the designer's
    return {**design, "law": choice("the controller's law", law, CONTROLLERS, ConfigError),
            "tracking_bandwidth": in_range("the tracking bandwidth", bandwidth, *BANDWIDTH_RANGE, "× the gait frequency",
                                           ConfigError),
            "command_limit": in_range("the controller's command_limit", found.get("command_limit", TORQUE_LIMIT),
                                      *TORQUE_LIMIT_RANGE, "N·m", ConfigError)}
