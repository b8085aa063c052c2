"""``fliptail design`` and ``fliptail paper``: the natural oscillation of a target speed, and the paper's tables and figures."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from fliptail_control.app import output
from fliptail_control.commands.common import (
    add_body_arguments,
    add_design_arguments,
    body_from_args,
    design_from_args,
    format_design,
)
from fliptail_sim.validation import ConfigError, in_range


def cmd_design(a: argparse.Namespace) -> int:
    """``fliptail design``: the natural oscillation for a target speed (a Table I row), optionally its Floquet multipliers."""
    d = design_from_args(a)
    s: dict[str, Any] = dict(d.summary())
    if a.floquet:
        s["floquet"] = floquet_of(d, a)
    if a.json:
        output.emit(s)
        return 0
    print(format_design(s))
    for f in s.get("floquet", []):
        rate = "continuous law" if f["control_period_s"] is None else f"law sampled at {1 / f['control_period_s']:g} Hz"
        mags = "  ".join(f"{x:.4f}" for x in f["abs"])
        conv = f"{f['periods_to_1_percent']:.2f} periods to 1 %" if f["periods_to_1_percent"] is not None else "not attracting"
        print(f"  Floquet, {f['body']} body, {rate}: period {f['period_s']:.4f} s; |μ| {mags}")
        print(f"    trivial {f['trivial'][0]:.6f}{f['trivial'][1]:+.1e}j, largest non-trivial {f['largest_nontrivial_abs']:.4f} ({conv})")
    return 0


def floquet_of(d: Any, a: argparse.Namespace) -> list[dict[str, Any]]:
    """The Floquet multipliers of the design's law on the body: the continuous law and, with --floquet-rate, sampled."""
    from fliptail_control.theory.floquet import floquet

    rate = in_range("--floquet-rate", a.floquet_rate, 0.0, 1e4, "Hz (0: the continuous law only)", ConfigError)
    from fliptail_sim.worlds import make_plant

    plant = make_plant(d.body, a.floquet_body)
    step = 1e-3 if a.floquet_body == "bilinear" else 2e-3
    out = []
    for period in (None, *((1.0 / rate,) if rate > 0 else ())):
        res = floquet(d, plant, control_period=period, step=step)
        out.append({"body": a.floquet_body, **res.summary()})
    return out


def cmd_paper(a: argparse.Namespace) -> int:
    """``fliptail paper``: Table I, Fig. 2 and Fig. 7 regenerated beside the paper's values."""
    from fliptail_control.offline.paper import format_fig7, format_table_i, reproduce_paper

    out = Path(a.out)
    res = reproduce_paper(out, body_from_args(a))
    slim = {k: v for k, v in res.items() if k not in ("fig2_curves", "fig7_curves")}  # the curves are in the figures
    (out / "paper.json").write_text(json.dumps(slim, indent=2))
    output.emit(slim)
    print(format_table_i(res["table_i"]))
    print()
    for c in res["fig2"]:
        print(
            f"Fig. 2: v_o = {c['v_o']} m/s, κ = {c['kappa']:g}: α from f̄ = {c['alpha_fbar']:.3f},"
            f" exact α = {c['alpha_exact']:.3f} (difference {c['alpha_fbar'] - c['alpha_exact']:+.3f} rad)"
        )
    print()
    print(format_fig7(res["fig7_curves"]))
    print()
    print("wrote " + ", ".join([*res["files"], str(out / "paper.json")]))
    return 0


def add_parsers(sub: Any, parents: list[argparse.ArgumentParser]) -> None:
    """The parsers of design, paper, each with its handler; ``parents`` carry the shared options."""
    q = sub.add_parser("design", parents=parents, help="natural oscillation for a target speed (a Table I row)")
    add_design_arguments(q)
    q.add_argument("--floquet", action="store_true", help="also the Floquet multipliers of the closed loop's limit cycle "
                                                          "(how fast the gait attracts)")
    q.add_argument("--floquet-body", choices=("bilinear", "nonlinear"), default="bilinear",
                   help="the body the law drives for --floquet (default bilinear)")
    q.add_argument("--floquet-rate", type=float, default=200.0,
                   help="also the law sampled at this rate for --floquet, Hz (default 200; 0: continuous only)")
    q.set_defaults(func=cmd_design)

    q = sub.add_parser("paper", parents=parents, help="regenerate Table I, Fig. 2 and Fig. 7 beside the paper's values")
    q.add_argument("--out", default="paper-out", help="directory for the PNG files (default paper-out)")
    add_body_arguments(q)
    q.set_defaults(func=cmd_paper)
