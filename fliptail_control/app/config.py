"""What the entry script reads before it starts anything: parameter files, scenarios, the ROS environment.

Every malformed input is refused here with a :class:`ConfigError` that names the file or variable,
what was wrong and what is allowed, before a single process starts.
"""

from __future__ import annotations

import math
import os
import secrets
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from fliptail_sim.fliptail import BODY_RANGES, FliptailParameters
from fliptail_sim.mujoco_options import FLUIDS, HEADS, MujocoOptions
from fliptail_sim.validation import ConfigError, FliptailError, in_range, integer, positive
from fliptail_sim.wire import COMMAND_KEY_ENV
from fliptail_sim.worlds import MODELS, WORLD_PARAMETERS

#: Designer settings a scenario step may set (``target_kappa_eff``: a stiffness request, Fig. 7).
STEP_KEYS: tuple[str, ...] = ("target_speed", "target_kappa_eff", "strategy", "alpha", "eta", "method", "kappa_min",
                              "kappa_max", "alpha_max", "speed_loop")
#: Older spellings a scenario file may still use.
STEP_ALIASES = {"kappa_eff": "target_kappa_eff"}

#: ROS's default domain when ROS_DOMAIN_ID is unset (rmw).
DEFAULT_DOMAIN_ID = 0
#: The largest ROS_DOMAIN_ID that maps to valid ports on every RMW (REP 2000 / DDS port mapping).
MAX_DOMAIN_ID = 232


def config_dir() -> Path:
    """config/ of the source tree, or share/fliptail/config of an install."""
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("fliptail")) / "config"
    except (ImportError, LookupError, ValueError):
        return Path(sys.prefix) / "share" / "fliptail" / "config"


def read_yaml(path: Path, what: str) -> object:
    """A YAML document from a file, or a ConfigError naming the file and the problem."""
    if not path.exists():
        raise ConfigError(f"{what} {path} does not exist")
    if not path.is_file():
        raise ConfigError(f"{what} {path} is not a file")
    try:
        return yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{what} {path} is not valid YAML: {first}") from exc


def load_parameters(path: Path, node: str) -> dict[str, Any]:
    """The parameters a node gets from a ROS parameter file (``/**`` then the node's own key)."""
    data = read_yaml(path, "parameter file")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"parameter file {path} must map node names to ros__parameters, got a {type(data).__name__}")
    out: dict[str, Any] = {}
    for key in ("/**", node, node.lstrip("/")):
        entry = data.get(key)
        if entry is None:
            continue
        params = entry.get("ros__parameters") if isinstance(entry, dict) else None
        if not isinstance(params, dict):
            raise ConfigError(f"parameter file {path}: {key} must hold a ros__parameters mapping")
        out.update(params)
    return out


@dataclass(frozen=True)
class ScenarioStep:
    """Designer settings, and world changes (the simulator's, ``world:``), applied at sim time ``t``."""

    t: float
    values: dict[str, Any]
    world: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    """A scenario file: its duration (s, optional) and its steps in time order."""
    duration: float | None = None
    steps: list[ScenarioStep] = field(default_factory=list)


def _step(path: Path, k: int, raw: object) -> ScenarioStep:
    where = f"scenario {path}, step {k + 1}"
    if not isinstance(raw, dict):
        raise ConfigError(f"{where} must be a mapping like {{t: 100.0, target_kappa_eff: 5.0}}, got {raw!r}")
    if "t" not in raw:
        raise ConfigError(f"{where} has no time t (s)")
    try:
        t = in_range("t", raw["t"], 0.0, 1e7, "s", ConfigError)
    except FliptailError as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    values = {STEP_ALIASES.get(str(k2), str(k2)): v for k2, v in raw.items() if k2 not in ("t", "world")}
    unknown = sorted(set(values) - set(STEP_KEYS))
    allowed = ", ".join((*STEP_KEYS, "world"))
    if unknown:
        raise ConfigError(f"{where} sets {', '.join(unknown)}; a step may set {allowed}")
    world = _world_change(where, raw.get("world", {}))
    if not values and not world:
        raise ConfigError(f"{where} sets nothing; a step may set {allowed}")
    for key, v in values.items():
        if key in ("strategy", "method"):
            if not isinstance(v, str):
                raise ConfigError(f"{where}: {key} must be a string, got {v!r}")
        elif key == "speed_loop":
            if not isinstance(v, bool):
                raise ConfigError(f"{where}: speed_loop must be true or false, got {v!r}")
        else:
            try:
                values[key] = positive(key, v, error=ConfigError) if key != "eta" else float(in_range(key, v, 0.0, 100.0))
            except FliptailError as exc:
                raise ConfigError(f"{where}: {exc}") from exc
    return ScenarioStep(t, values, world)


def _world_change(where: str, raw: object) -> dict[str, float]:
    """A step's ``world:`` mapping (the simulator's world parameters and their new values), checked."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: world must be a mapping like {{mu_n: 0.3}}, got {raw!r}")
    unknown = sorted(set(map(str, raw)) - set(WORLD_PARAMETERS))
    if unknown:
        raise ConfigError(f"{where}: world sets {', '.join(unknown)}; during a run a world may change "
                          f"{', '.join(WORLD_PARAMETERS)}")
    out: dict[str, float] = {}
    for key, v in raw.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"{where}: world {key} must be a number, got {v!r}")
        lo, hi, unit = BODY_RANGES[str(key)]
        try:
            out[str(key)] = in_range(f"world {key}", v, lo, hi, unit, ConfigError)
        except FliptailError as exc:
            raise ConfigError(f"{where}: {exc}") from exc
    return out


def load_scenario(path: Path) -> Scenario:
    """A scenario file: ``duration`` (s, optional) and ``steps``, a list of {t, designer settings}.

    Steps are sorted by time (stable: steps at the same time are applied in file order).
    """
    data = read_yaml(path, "scenario")
    if not isinstance(data, dict):
        raise ConfigError(f"scenario {path} must be a mapping with 'steps' (and optionally 'duration'), got "
                          f"{'an empty file' if data is None else 'a ' + type(data).__name__}")
    unknown = sorted(set(data) - {"duration", "steps"})
    if unknown:
        raise ConfigError(f"scenario {path} has unknown keys {', '.join(map(str, unknown))}; allowed: duration, steps")
    raw_steps = data.get("steps", [])
    if not isinstance(raw_steps, list):
        raise ConfigError(f"scenario {path}: steps must be a list, got {type(raw_steps).__name__}")
    steps = sorted((_step(path, k, s) for k, s in enumerate(raw_steps)), key=lambda s: s.t)
    duration = data.get("duration")
    if duration is not None:
        duration = positive("duration", duration, "s", ConfigError) if not isinstance(duration, bool) else None
        if duration is None:
            raise ConfigError(f"scenario {path}: duration must be a number of seconds > 0, got {data.get('duration')!r}")
    return Scenario(duration, steps)


def pop_due(pending: list[ScenarioStep], t: float) -> list[ScenarioStep]:
    """Remove from ``pending`` (sorted by time) and return every step due at sim time ``t``, in order.

    Several steps may share a time: all of them are due together.
    """
    due = []
    while pending and t >= pending[0].t - 1e-9:
        due.append(pending.pop(0))
    return due


def check_steps_fit(scenario: Scenario, duration: float) -> None:
    """Refuse a step that would come at or after the end of the run (it would never be applied)."""
    late = [s.t for s in scenario.steps if s.t >= duration - 1e-9 and s.t > 0.0]
    if late:
        raise ConfigError(f"scenario steps at t = {', '.join(f'{t:g}' for t in late)} s come at or after the end of the "
                          f"run ({duration:g} s) and would never be applied; lengthen --duration or drop them")


# ---------------------------------------------------------------------------- the simulated world

#: What a world may set apart from the model the designer and the controller assume: the body, the model it is
#: simulated by, and a MuJoCo world's water and head (:class:`~fliptail_sim.mujoco_world.MujocoOptions`).
WORLD_KEYS: tuple[str, ...] = ("m_o", "l_o", "mu_n", "mu_t", "kappa", "n", "model", *MujocoOptions.NAMES)
#: The world keys whose values are words, not numbers.
WORD_KEYS: dict[str, tuple[str, ...]] = {"model": MODELS, "fluid": FLUIDS, "head": HEADS}


def parse_world(spec: str) -> dict[str, Any]:
    """A world from ``--world``: ``key=value`` pairs separated by commas (``mu_n=0.75,mu_t=0.03``), or a YAML file
    holding such a mapping (or a ROS parameter file: its ``/fliptail/simulator`` entry)."""
    path = Path(spec)
    if path.suffix in (".yaml", ".yml") or path.exists():
        data = read_yaml(path, "world file")
        if isinstance(data, dict) and "/fliptail/simulator" in data:
            entry = data["/fliptail/simulator"]
            data = entry.get("ros__parameters") if isinstance(entry, dict) else None
        if not isinstance(data, dict):
            raise ConfigError(f"world file {path} must map world parameters ({', '.join(WORLD_KEYS)}) to values")
        raw: dict[str, Any] = {str(k): v for k, v in data.items()}
    else:
        raw = {}
        for item in (x.strip() for x in spec.split(",")):
            if not item:
                continue
            key, sep, value = item.partition("=")
            if not sep:
                raise ConfigError(f"--world takes key=value pairs separated by commas (e.g. mu_n=0.75,mu_t=0.03), got {item!r}")
            raw[key.strip()] = value.strip()
    unknown = sorted(set(raw) - set(WORLD_KEYS))
    if unknown:
        raise ConfigError(f"--world sets {', '.join(unknown)}; a world may set {', '.join(WORLD_KEYS)}")
    world: dict[str, Any] = {}
    for key, value in raw.items():
        if key in WORD_KEYS:
            if value not in WORD_KEYS[key]:
                raise ConfigError(f"--world {key} must be one of {', '.join(WORD_KEYS[key])}, got {value!r}")
            world[key] = value
            continue
        try:
            number = float(value) if not isinstance(value, bool) else math.nan
        except (TypeError, ValueError):
            raise ConfigError(f"--world {key} must be a number, got {value!r}") from None
        world[key] = int(number) if key == "n" and number.is_integer() else number
    return world


def mujoco_options(world: Mapping[str, Any], model: str) -> dict[str, Any] | None:
    """The MuJoCo world options of ``world`` (a ``--world`` mapping or the simulator's parameters), validated, for a
    world simulated by ``model``: None for a model that is not MuJoCo, which may not set them (ConfigError)."""
    given = {k: world[k] for k in MujocoOptions.NAMES if k in world}
    if model != "mujoco":
        if given:
            raise ConfigError(f"--world {', '.join(given)}: a MuJoCo world's options; give model=mujoco too (the model "
                              f"here is {model})")
        return None
    return MujocoOptions.from_mapping(given).as_dict()


def world_body(model: Mapping[str, Any], world: Mapping[str, Any]) -> FliptailParameters:
    """The simulated body: the model's parameters with the world's on top. Its links must be the model's."""
    merged = {k: model[k] for k in FliptailParameters.FIELDS} | {k: v for k, v in world.items() if k in FliptailParameters.FIELDS}
    try:
        body = FliptailParameters.from_mapping(merged)
    except FliptailError as exc:
        raise ConfigError(f"--world: {exc}") from exc
    if body.n != int(model["n"]):
        raise ConfigError(f"--world has n = {body.n} links per chain, the model {model['n']}: the controller's gains are for "
                          f"{model['n']} joints (a world may differ in m_o, l_o, mu_n, mu_t, kappa and model)")
    return body


# ---------------------------------------------------------------------------- ROS environment

#: ROS 2 discovery ranges from the narrowest to the widest.
DISCOVERY_RANGES: tuple[str, ...] = ("OFF", "LOCALHOST", "SUBNET", "SYSTEM_DEFAULT")


def domain_id(env: Mapping[str, str], override: int | None = None) -> int:
    """The ROS domain every command uses: ``override`` (--domain-id), else $ROS_DOMAIN_ID, else ROS's default 0."""
    if override is not None:
        return integer("--domain-id", override, 0, MAX_DOMAIN_ID, ConfigError)
    raw = env.get("ROS_DOMAIN_ID", "").strip()
    if not raw:
        return DEFAULT_DOMAIN_ID
    try:
        value = int(raw)
    except ValueError:
        raise ConfigError(f"ROS_DOMAIN_ID must be a whole number in 0..{MAX_DOMAIN_ID}, got {raw!r}") from None
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise ConfigError(f"ROS_DOMAIN_ID must be a whole number in 0..{MAX_DOMAIN_ID}, got {raw!r}")
    return value


@dataclass(frozen=True)
class GraphEnvironment:
    """The environment the graph's processes get, and what the user should be told about it."""

    env: dict[str, str]
    domain: int
    discovery: str
    warnings: tuple[str, ...]


def graph_environment(base: Mapping[str, str], override: int | None = None) -> GraphEnvironment:
    """The children's environment: the resolved domain, discovery on localhost unless the user set it narrower.

    Any wider or unset range becomes LOCALHOST. ``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` is refused (ConfigError): under
    it no process discovers another, not even through ``ROS_STATIC_PEERS`` (measured with Fast DDS here: a publisher
    and a subscriber in two processes never matched, with and without 127.0.0.1 as a static peer), so the graph's
    own nodes could not hear each other. Static peers are kept, as the user set them, and named in a warning: they
    make the graph discoverable from those hosts.
    """
    dom = domain_id(base, override)
    env = dict(base)
    env["ROS_DOMAIN_ID"] = str(dom)
    requested = base.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").strip().upper()
    if requested == "OFF":
        raise ConfigError("ROS_AUTOMATIC_DISCOVERY_RANGE=OFF: with discovery off the graph's own nodes cannot discover "
                          "each other (ROS_STATIC_PEERS does not change that); unset it or set LOCALHOST")
    discovery = "LOCALHOST"
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery
    warnings = []
    if requested and requested not in DISCOVERY_RANGES:
        warnings.append(f"ROS_AUTOMATIC_DISCOVERY_RANGE={requested!r} is not one of {', '.join(DISCOVERY_RANGES)}; using LOCALHOST")
    elif requested in ("SUBNET", "SYSTEM_DEFAULT"):
        warnings.append(f"ROS_AUTOMATIC_DISCOVERY_RANGE={requested} narrowed to LOCALHOST for the graph")
    if not base.get(COMMAND_KEY_ENV, "").strip():
        env[COMMAND_KEY_ENV] = secrets.token_hex(16)  # this run's: only the controller's commands reach the plant
    peers = base.get("ROS_STATIC_PEERS", "").strip()
    if peers:
        warnings.append(f"ROS_STATIC_PEERS={peers} is set: the graph is also discoverable from those peers")
    return GraphEnvironment(env, dom, discovery, tuple(warnings))


def client_environment() -> int:
    """Point this process's rclpy at the graph's domain (for set-speed, status, record); returns the domain.

    The same rule as ``fliptail up``: $ROS_DOMAIN_ID, else ROS's default; discovery as the user set it,
    on localhost when unset.
    """
    dom = domain_id(os.environ)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return dom
