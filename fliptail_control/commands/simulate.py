"""``fliptail simulate``: the offline closed loop (its work is :mod:`fliptail_control.app.simulate`'s)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from fliptail_control.app import output
from fliptail_control.commands.common import (
    add_controller_options,
    add_design_arguments,
    add_priority_argument,
    design_from_args,
    format_design,
)
from fliptail_control.theory.describe import loop_text, world_text
from fliptail_sim.validation import ConfigError, in_range
from fliptail_sim.worlds import MODELS


def parse_world_change(text: str) -> tuple[float, dict[str, float]]:
    """``--world-at T:SPEC``: the time and the world parameters it sets (ConfigError naming what is wrong)."""
    from fliptail_control.app.config import parse_world
    from fliptail_sim.worlds import WORLD_PARAMETERS

    head, sep, spec = text.partition(":")
    try:
        t = float(head)
    except ValueError:
        t = float("nan")
    if not sep or not spec or not math.isfinite(t) or t < 0.0:
        raise ConfigError(f"--world-at takes T:SPEC with T a sim time ≥ 0 s (e.g. 60:mu_n=0.3), got {text!r}")
    values = parse_world(spec)
    if set(values) - set(WORLD_PARAMETERS):
        raise ConfigError(f"--world-at {text}: during a run a world may change {', '.join(WORLD_PARAMETERS)}")
    return t, {k: float(v) for k, v in values.items()}


def cmd_simulate(a: argparse.Namespace) -> int:
    """``fliptail simulate``: design on the model, run law (12) on the world (by default the model itself), report."""
    from fliptail_control.analysis.energy import energy_lines
    from fliptail_control.app.simulate import simulate_design

    d = design_from_args(a)
    with output.progress(total=float(a.duration), desc="simulate", unit="sim s") as bar:
        run = simulate_design(d, a.world, a.model, a.duration, a.control_rate, a.plant_step, a.seed, a.speed_loop,
                              progress=lambda t: bar.update(t - bar.n), identify=a.identify, twin=not a.no_twin,
                              world_changes=[parse_world_change(x) for x in a.world_at],
                              controller=a.controller or "entrainment", tracking_bandwidth=a.tracking_bandwidth,
                              identify_priority=a.identify_priority)
    res = run.result
    if a.json:
        output.emit(res)
        return 0
    final, simulated = run.final, run.world
    print(format_design(final.summary()))
    rate = "continuous-time law" if a.control_rate == 0 else f"law sampled at {a.control_rate:g} Hz"
    if res["controller"]["law"] == "tracking":
        rate += (f", tracking the design's natural oscillation (PD bandwidth {res['controller']['tracking_bandwidth']:g} "
                 "× the gait frequency), not law (12)")
    differs = [f"{k} {getattr(simulated, k):g} (model {getattr(d.body, k):g})" for k in d.body.FIELDS
               if getattr(simulated, k) != getattr(d.body, k)]
    print(f"closed loop on the {res['model']} body, {res['duration_s']:g} s from a random state (seed {a.seed}), {rate}"
          + (f"; the world differs from the model: {', '.join(differs)}" if differs else "") + ":")
    if res["mujoco"] is not None:
        o = res["mujoco"]
        water = ("the paper's resistive forces" if o["fluid"] == "rft" else
                 f"MuJoCo's ellipsoid fluid model (density {o['fluid_density']:g} kg/m³, viscosity "
                 f"{o['fluid_viscosity']:g} Pa·s, links {o['link_thickness']:g} m thick, {o['link_width']:g} m wide)")
        print(f"  MuJoCo world: {water}, head {o['head']}")
    for change in res["world_changes"]:
        print(f"  the world changed at t = {change['t']:g} s: " + ", ".join(f"{k} {v:g}" for k, v in change.items() if k != "t"))
    print(f"  average speed over the last {run.periods} periods {res['average_speed']:.4f} m/s   target "
          f"{d.target_speed:.4f} m/s   f(v_o, α) of the design in force {final.predicted_speed:.4f} m/s")
    if run.loop is not None:
        print("  " + loop_text(run.loop.state()))
        if res["world_identified"] is not None:
            print("  designed for the " + world_text(res["world_identified"]))
        elif (est := res.get("world_estimate")) is not None:
            seen = world_text(est["estimate"]) if est["estimate"] is not None else "world not identified"
            print(f"  {seen}; not designed for: {est['why_not']}")
    print(f"  joint amplitude error {np.array2string(np.array(res['amplitude_error_pct']), precision=2)} %   phase error "
          f"{np.array2string(np.array(res['phase_error_deg']), precision=2)} deg   frequency "
          f"{res['frequency_shift_pct']:+.2f} %")
    for line in energy_lines(res["energy"]):
        print("  " + line)
    if "head" in res:
        h = res["head"]
        print(f"  head: lateral drift {h['lateral_drift_m_per_period'] * 1e3:.4g} mm and heading change "
              f"{h['heading_change_deg_per_period']:.4g}° per period over the last {run.periods} periods; at the end "
              f"y {h['pose_at_end']['y'] * 1e3:.4g} mm, yaw {h['pose_at_end']['yaw_deg']:.4g}°, the chains' hinge "
              f"angles {h['chain_asymmetry_rad']:.3g} rad apart")
    return 0


def cmd_mjcf(a: argparse.Namespace) -> int:
    """``fliptail mjcf``: write the MuJoCo model of the body (and of a world's water and head) to a file."""
    from fliptail_control.app.config import mujoco_options, parse_world, world_body
    from fliptail_sim.mujoco_options import MujocoOptions
    from fliptail_sim.mujoco_world import mjcf

    d = design_from_args(a)
    world = parse_world(a.world) if a.world else {}
    if str(world.pop("model", "mujoco")) != "mujoco":
        raise ConfigError("fliptail mjcf writes a MuJoCo world: --world may not set another model")
    options = MujocoOptions.from_mapping(mujoco_options(world, "mujoco") or {})
    body = world_body({k: getattr(d.body, k) for k in d.body.FIELDS}, world)
    step = in_range("--timestep", a.timestep, 1e-6, 0.1, "s", ConfigError)
    if a.out.exists() and not a.overwrite:
        raise ConfigError(f"{a.out} exists; refusing to overwrite it (pass --overwrite)")
    a.out.write_text(mjcf(body, options, step) + "\n")
    print(f"wrote {a.out}: the {body.n}-link fliptail (both chains), fluid {options.fluid}, head {options.head}; "
          f"open it with python -m mujoco.viewer --mjcf={a.out}"
          + ("" if options.fluid == "ellipsoid" else " (the viewer has no rft water: the forces are this stack's callback)"))
    return 0


def add_parsers(sub: Any, parents: list[argparse.ArgumentParser]) -> None:
    """The parsers of simulate, each with its handler; ``parents`` carry the shared options."""
    q = sub.add_parser("simulate", parents=parents, help="offline closed loop of law (12) on the bilinear plant")
    add_design_arguments(q)
    q.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    q.add_argument("--control-rate", type=float, default=1000.0, help="law sampling rate in Hz, 0 = continuous (default 1000)")
    q.add_argument("--plant-step", type=float, default=1e-3, help="RK4 step of the plant in s (default 1e-3)")
    q.add_argument("--seed", type=int, default=0, help="seed of the random initial state (default 0)")
    q.add_argument("--model", choices=MODELS, default="bilinear",
                   help="the body to drive (default bilinear; mujoco: its water and head are --world options)")
    q.add_argument("--world", default=None, metavar="SPEC",
                   help="a world apart from the model (key=value pairs or a YAML file; see fliptail up --help)")
    q.add_argument("--speed-loop", action="store_true", help="close the outer speed loop (needs --control-rate > 0)")
    add_controller_options(q)
    q.add_argument("--world-at", action="append", default=[], metavar="T:SPEC",
                   help="the world changes at sim time T s (repeatable): SPEC sets m_o, mu_n, mu_t or kappa as --world "
                        "does, e.g. 60:mu_n=0.3 (a scenario's world: step, offline)")
    q.add_argument("--identify", action="store_true",
                   help="the speed loop identifies the world online and designs for it once the estimate allows")
    add_priority_argument(q)
    q.add_argument("--no-twin", action="store_true",
                   help="the speed loop's search for a world's fastest gait measures without the twin's guess (the exact "
                        "body identified online and simulated, offline/twin.py)")
    q.set_defaults(func=cmd_simulate)
    q = sub.add_parser("mjcf", parents=parents, help="write the body as a MuJoCo model (MJCF) for MuJoCo's viewer")
    add_design_arguments(q)
    q.add_argument("--out", type=Path, required=True, help="the MJCF file to write")
    q.add_argument("--world", default=None, metavar="SPEC",
                   help="the body and its MuJoCo world: key=value pairs, e.g. fluid=ellipsoid,head=planar,mu_n=0.6")
    q.add_argument("--timestep", type=float, default=1e-3, help="MuJoCo's RK4 step in s (default 1e-3)")
    q.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    q.set_defaults(func=cmd_mjcf)
