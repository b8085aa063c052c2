"""``fliptail compare``: law (12) beside the tracking baseline at equal speed, against the least-power floor."""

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
    doc = compare(Path(a.out), CompareSettings(s, tuple(a.models), a.tracking_bandwidth), a.scheduler, a.workers)
    output.emit(doc)
    print(Path(a.out, "report.md").read_text())
    print("wrote " + ", ".join(doc["files"]))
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
    q.add_argument("--chunk", type=int, default=20, help="worlds per task handed to the executor (default 20)")
    q.add_argument("--workers", type=int, default=None, help="local worker processes (default: the CPU count)")
    q.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the chunks on this Dask distributed scheduler instead (pip install distributed)")
    q.set_defaults(func=cmd_compare)
