"""``fliptail study`` (Table II), ``fliptail robustness`` (the robustness map) and ``fliptail reach`` (how fast a world swims)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from fliptail_control.app import output
from fliptail_sim.mujoco_options import MujocoOptions
from fliptail_sim.validation import ConfigError, in_range
from fliptail_sim.worlds import MODELS


def cmd_study(a: argparse.Namespace) -> int:
    """``fliptail study``: Table II, designs for several α applied to the nonlinear body."""
    from fliptail_control.offline.study import large_amplitude_study, write_study

    alphas = tuple(in_range("--alphas", x, 0.0, 10.0, "rad", ConfigError, lo_open=True) for x in a.alphas)
    eta = in_range("--eta", a.eta, 0.0, 100.0, "s", ConfigError)
    duration = in_range("--duration", a.duration, 0.0, 1e5, "s", ConfigError, lo_open=True)
    step = in_range("--plant-step", a.plant_step, 0.0, 0.1, "s", ConfigError, lo_open=True)
    kappa = in_range("--kappa", a.kappa, 0.0, 1e4, "", ConfigError, lo_open=True)
    with output.progress(total=len(alphas) * (2 if a.speed_loop else 1), desc="study", unit="case") as bar:
        def done(what: str) -> None:
            bar.update(1)
            bar.set_postfix_str(what)

        rows = large_amplitude_study(alphas, eta, duration, step, kappa, a.speed_loop, progress=done)
    res = write_study(Path(a.out), rows)
    output.emit({"files": res["files"], "study": json.loads((Path(a.out) / "study.json").read_text())})
    print(res["table"])
    print("wrote " + ", ".join(res["files"]))
    return 0


def cmd_robustness(a: argparse.Namespace) -> int:
    """``fliptail robustness``: the robustness map of the nominal design over mismatched worlds."""
    from fliptail_control.app.robustness import robustness
    from fliptail_control.offline.robustness import MapSettings

    rate = in_range("--control-rate", a.control_rate, 10.0, 1e4, "Hz", ConfigError)
    ranges = {name: tuple(getattr(a, name)) for name in ("mu_n", "mu_t", "kappa", "m_o")}
    s = MapSettings(target_speed=a.speed, duration=a.duration, control_period=1.0 / rate, grid=tuple(a.grid),
                      samples=a.samples, seed=a.seed, ranges=ranges, tolerance=a.tolerance, chunk=a.chunk, model=a.model,
                      alpha_max=a.alpha_max, identify=a.identify, identify_priority=a.identify_priority,
                      twin=not a.no_twin, mujoco=_mujoco_world(a))
    doc = robustness(Path(a.out), s, a.scheduler, a.workers, floquet=not a.no_floquet,
                     scheduler_timeout=a.scheduler_timeout)
    output.emit(doc)
    print(Path(a.out, "report.md").read_text())
    print("wrote " + ", ".join(doc["files"]))
    return 0


def _mujoco_world(a: argparse.Namespace) -> dict[str, Any] | None:
    """``--mujoco-world``: a MuJoCo world's options (with ``--model mujoco``), validated; None without either."""
    from fliptail_control.app.config import mujoco_options, parse_world

    spec = parse_world(a.mujoco_world) if a.mujoco_world else {}
    extra = sorted(set(spec) - set(MujocoOptions.NAMES))
    if extra:
        raise ConfigError(f"--mujoco-world sets {', '.join(extra)}; it sets a MuJoCo world's {', '.join(MujocoOptions.NAMES)}")
    if a.model != "mujoco":
        if spec:
            raise ConfigError("--mujoco-world needs --model mujoco")
        return None
    return mujoco_options(spec, "mujoco")


def cmd_reach(a: argparse.Namespace) -> int:
    """``fliptail reach``: the steady speed of fixed designs over κ_eff × α in a world, its best design, a heatmap."""
    from fliptail_control.app.config import mujoco_options, parse_world, world_body
    from fliptail_control.offline.reach import ReachSettings, reach_map, write_reach
    from fliptail_sim.fliptail import FliptailParameters

    model = FliptailParameters()
    world = parse_world(a.world) if a.world else {}
    kind = str(world.pop("model", a.model))
    rate = in_range("--control-rate", a.control_rate, 10.0, 1e4, "Hz", ConfigError)
    s = ReachSettings(tuple(a.kappa_range), tuple(a.alpha_range), tuple(a.grid), a.duration, 1.0 / rate, model=kind,
                      options=mujoco_options(world, kind))
    simulated = world_body({k: getattr(model, k) for k in model.FIELDS}, world)
    with output.progress(total=1, desc="reach", unit="map") as bar:
        rmap = reach_map(model, simulated, s)
        bar.update(1)
    doc = write_reach(Path(a.out), rmap)
    output.emit(doc)
    best = rmap.best
    print(f"{doc['swimming']} of {doc['cells']} fixed designs swim in this world ({kind} body), "
          f"{doc['left_the_envelope']} leave the envelope")
    print("no design swims here" if best is None else
          f"this world swims at most {best.speed:.4f} m/s: κ_eff {best.kappa_eff:.3g}, α {best.alpha:.3g} rad "
          f"(designed for {best.v_design:.4f} m/s on the model)")
    periodic = rmap.best_periodic
    if best is not None and not best.periodic:  # the speed loop holds periodic gaits only
        print(f"  its one-period means wander by up to {100 * best.wander:.1f} %; "
              + ("no gait here is periodic" if periodic is None else
                 f"the fastest periodic gait: {periodic.speed:.4f} m/s at κ_eff {periodic.kappa_eff:.3g}, "
                 f"α {periodic.alpha:.3g} rad"))
    print("wrote " + ", ".join(doc["files"].values()))
    return 0


def add_parsers(sub: Any, parents: list[argparse.ArgumentParser]) -> None:
    """The parsers of study, robustness, each with its handler; ``parents`` carry the shared options."""
    q = sub.add_parser("study", parents=parents, help="Table II: designs for several α applied to the nonlinear body (μ_t = 0)")
    q.add_argument("--out", default="study-out", help="directory for table_ii.md, study.json, study.png")
    q.add_argument("--alphas", type=float, nargs="+", default=[0.27, 0.53, 1.07, 1.6], help="amplitudes α in rad")
    q.add_argument("--eta", type=float, default=2.0, help="slope η of ε(x) (15) (default 2)")
    q.add_argument("--kappa", type=float, default=5.0, help="body stiffness κ of the study's body (default 5)")
    q.add_argument("--duration", type=float, default=120.0, help="simulated seconds per case (default 120)")
    q.add_argument("--plant-step", type=float, default=2e-3, help="RK4 step of the loop-off runs (continuous-time law), s")
    q.add_argument("--speed-loop", action="store_true", help="also run every case with the speed loop on (law at 200 Hz)")
    q.set_defaults(func=cmd_study)

    q = sub.add_parser("robustness", parents=parents, help="the robustness map: the nominal design in mismatched worlds, loop off and on")
    q.add_argument("--out", default="robustness-out", help="directory for cases.csv, heatmap.png, report.md, summary.json")
    q.add_argument("--speed", type=float, default=0.3, help="target speed of the nominal design, m/s (default 0.3)")
    q.add_argument("--duration", type=float, default=60.0, help="simulated seconds per closed loop (default 60)")
    q.add_argument("--control-rate", type=float, default=200.0, help="law sampling rate, Hz (default 200, as the graph)")
    q.add_argument("--grid", type=int, nargs=2, default=[9, 9], metavar=("NMU", "NKAPPA"),
                   help="grid points over μ_n × κ for the heatmaps (default 9 9)")
    q.add_argument("--samples", type=int, default=419, help="Monte Carlo worlds (default 419: with the grid, 1,000 loops)")
    q.add_argument("--seed", type=int, default=0, help="seed of the draw and of the initial states (default 0)")
    for name, flag, (lo, hi) in (("mu_n", "--mu-n", (0.5, 1.5)), ("mu_t", "--mu-t", (0.0, 3.0)),
                                 ("kappa", "--kappa", (0.7, 1.3)), ("m_o", "--m-o", (0.7, 1.3))):
        q.add_argument(flag, dest=name, type=float, nargs=2, default=[lo, hi], metavar=("LO", "HI"),
                       help=f"range of the world's {name} as a factor on the model's (default {lo:g} {hi:g})")
    q.add_argument("--tolerance", type=float, default=0.005,
                   help="entrained: cycle-to-cycle change of period and amplitude below this (default 0.005)")
    q.add_argument("--model", choices=MODELS, default="bilinear",
                   help="the worlds' body: the bilinear model (1)-(2), the exact nonlinear fliptail or the fliptail in "
                        "MuJoCo, one closed loop at a time (default bilinear)")
    q.add_argument("--mujoco-world", default=None, metavar="SPEC",
                   help="with --model mujoco: its water and head, e.g. fluid=ellipsoid,head=planar (default rft, slide)")
    q.add_argument("--alpha-max", type=float, default=3.0,
                   help="largest amplitude α (rad) the speed loop may command, as the designer's alpha_max (default 3)")
    q.add_argument("--identify", action="store_true",
                   help="the speed loop identifies each world online and designs for it once the estimate allows")
    from fliptail_control.commands.common import add_priority_argument

    add_priority_argument(q)
    q.add_argument("--no-twin", action="store_true",
                   help="the speed loop's search for a world's fastest gait measures without the identified world's "
                        "twin (offline/twin.py) guessing first")
    from fliptail_control.commands.common import add_executor_arguments

    add_executor_arguments(q, "cases")
    q.add_argument("--no-floquet", action="store_true", help="skip the nominal case's Floquet multipliers")
    q.set_defaults(func=cmd_robustness)

    q = sub.add_parser("reach", parents=parents, help="how fast a world swims: fixed designs over κ_eff × α, the best one")
    q.add_argument("--world", default=None, metavar="SPEC",
                   help="the world (key=value pairs or a YAML file, as fliptail up --world); default: the model itself")
    q.add_argument("--model", choices=MODELS, default="bilinear",
                   help="the world's body (default bilinear; --world model=... says the same)")
    q.add_argument("--out", default="reach-out", help="directory for reach.csv, reach.png, reach.json (default reach-out)")
    q.add_argument("--grid", type=int, nargs=2, default=[10, 7], metavar=("NKAPPA", "NALPHA"),
                   help="grid points over κ_eff and α (default 10 7)")
    q.add_argument("--kappa-range", type=float, nargs=2, default=[1.0, 10.0], metavar=("LO", "HI"),
                   help="κ_eff range of the designs (default 1 10)")
    q.add_argument("--alpha-range", type=float, nargs=2, default=[0.6, 1.8], metavar=("LO", "HI"),
                   help="amplitude range α of the designs, rad (default 0.6 1.8)")
    q.add_argument("--duration", type=float, default=40.0, help="simulated seconds per design (default 40)")
    q.add_argument("--control-rate", type=float, default=200.0, help="law sampling rate, Hz (default 200, as the graph)")
    q.set_defaults(func=cmd_reach)
