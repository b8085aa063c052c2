"""``fliptail compare``: law (12) beside the tracking baseline at equal speed, against the least-power floor; ``fliptail
floor``: the floor itself, beside the body's natural oscillation and the efficient one."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from fliptail_control.app import output
from fliptail_sim.validation import ConfigError, in_range


def cmd_compare(a: argparse.Namespace) -> int:
    """``fliptail compare``: both controllers over the robustness map's worlds and through a world change."""
    from fliptail_control.app.compare import compare
    from fliptail_control.offline.compare import CompareSettings
    from fliptail_control.offline.robustness import MapSettings

    rate = in_range("--control-rate", a.control_rate, 10.0, 1e4, "Hz", ConfigError)
    s = MapSettings(target_speed=a.speed, duration=a.duration, control_period=1.0 / rate, grid=tuple(a.grid),
                    samples=a.samples, seed=a.seed, chunk=a.chunk, alpha_max=a.alpha_max)
    doc = compare(Path(a.out), CompareSettings(s, tuple(a.models), a.tracking_bandwidth), a.scheduler, a.workers,
                  a.scheduler_timeout)
    output.emit(doc)
    print(Path(a.out, "report.md").read_text())
    print("wrote " + ", ".join(doc["files"]))
    return 0


def cmd_floor(a: argparse.Namespace) -> int:
    """``fliptail floor``: the least-power gait for a speed beside the body's natural oscillation and the efficient one."""
    import numpy as np

    from fliptail_control.commands.common import body_from_args
    from fliptail_control.theory.efficient import efficient_oscillation

    body = body_from_args(a)
    speed = in_range("--speed", a.speed, 0.0, 10.0, "m/s", ConfigError, lo_open=True)
    e = efficient_oscillation(body, speed)
    doc = e.summary()
    mass = body.n * body.m_o
    doc["floor_cost_of_transport"] = e.floor.cost_of_transport(mass)
    doc["floor_amplitudes_deg"], doc["floor_phases_deg"] = e.floor.amplitudes_deg.tolist(), e.floor.phases_deg.tolist()
    output.emit(doc)
    f = e.floor

    def degrees(x: Any) -> str:
        return " ".join(f"{v:6.1f}" for v in np.asarray(x))

    print(f"least-power harmonic gait at {speed:g} m/s (the floor): {1e3 * f.power:.3f} mW, ω {f.omega:.3f} rad/s, cost of "
          f"transport {doc['floor_cost_of_transport']:.4f}\n  amplitudes {degrees(f.amplitudes_deg)} deg\n  phases     "
          f"{degrees(f.phases_deg)} deg")
    print(f"the body's own natural oscillation (κ {body.kappa:g}): {1e3 * e.uncompensated_power:.3f} mW, "
          f"{e.uncompensated_power / f.power:.2f} × the floor")
    o = e.oscillation
    print(f"the efficient natural oscillation (per-motor compensation, joint stiffness × {degrees(e.stiffness_factors)}): "
          f"{1e3 * e.power:.3f} mW, {e.over_floor:.2f} × the floor, α {o.alpha:.3f} rad, ω {o.omega:.3f} rad/s\n"
          f"  amplitudes {degrees(np.degrees(o.amplitudes))} deg\n  phases     {degrees(np.degrees(o.phases))} deg\n"
          f"  per-motor k_c,i {' '.join(f'{k:.4g}' for k in e.k_c)} N·m/rad: the designer's strategy efficient "
          f"(fliptail up --strategy efficient, fliptail set-speed {speed:g} --strategy efficient)")
    return 0


def add_parsers(sub: Any, parents: list[argparse.ArgumentParser]) -> None:
    """The parser of compare, with its handler; ``parents`` carry the shared options."""
    q = sub.add_parser("compare", parents=parents,
                       help="law (12) and the tracking baseline at equal speed over the robustness map's worlds")
    q.add_argument("--out", default="compare-out", help="directory for compare.csv, compare.png, report.md, summary.json")
    q.add_argument("--speed", type=float, default=0.3, help="target speed of the nominal design, m/s (default 0.3)")
    q.add_argument("--duration", type=float, default=60.0, help="simulated seconds per closed loop (default 60)")
    q.add_argument("--control-rate", type=float, default=200.0, help="law sampling rate, Hz (default 200, as the graph)")
    q.add_argument("--grid", type=int, nargs=2, default=[9, 9], metavar=("NMU", "NKAPPA"),
                   help="grid points over μ_n × κ (default 9 9, the robustness map's)")
    q.add_argument("--samples", type=int, default=419, help="Monte Carlo worlds (default 419, the robustness map's)")
    q.add_argument("--seed", type=int, default=0, help="seed of the draw and of the initial states (default 0)")
    q.add_argument("--models", nargs="+", default=["bilinear", "nonlinear"], metavar="MODEL",
                   help="the worlds' bodies: bilinear and/or nonlinear (default both)")
    q.add_argument("--tracking-bandwidth", type=float, default=4.0, metavar="B",
                   help="the tracking law's error bandwidth ω_c = B × the gait frequency (default 4)")
    q.add_argument("--alpha-max", type=float, default=3.0, help="largest amplitude α (rad) the speed loop may command")
    from fliptail_control.commands.common import add_body_arguments, add_executor_arguments

    add_executor_arguments(q, "worlds")
    q.set_defaults(func=cmd_compare)

    q = sub.add_parser("floor", parents=parents,
                       help="the least-power gait for a speed, beside the body's natural oscillation and the efficient one")
    q.add_argument("--speed", type=float, default=0.3, help="average speed, m/s (default 0.3)")
    add_body_arguments(q)
    q.set_defaults(func=cmd_floor)
