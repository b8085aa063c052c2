"""The ``fliptail`` command line: offline design and paper reproduction, and the ROS graph.

Every subcommand refuses bad input with a one-line reason on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fliptail_sim.fliptail import FliptailParameters


def add_body_arguments(p: argparse.ArgumentParser) -> None:
    """Builder parameters of Section V.A (defaults reproduce Table I)."""
    d = FliptailParameters()
    g = p.add_argument_group("body (Section V.A)")
    g.add_argument("--links", type=int, default=d.n, help=f"links per chain n (default {d.n})")
    g.add_argument("--link-mass", type=float, default=d.m_o, help=f"m_o in kg (default {d.m_o})")
    g.add_argument("--half-length", type=float, default=d.l_o, help=f"l_o in m, half the link length (default {d.l_o})")
    g.add_argument("--mu-n", type=float, default=d.mu_n, help=f"normal drag μ_n in N·s/m (default {d.mu_n}; printed 0.2 is a misprint)")
    g.add_argument("--mu-t", type=float, default=d.mu_t, help=f"tangential drag μ_t in N·s/m (default {d.mu_t})")
    g.add_argument("--kappa", type=float, default=d.kappa, help=f"body stiffness κ, k_o = 2.5e-4 κ N·m/rad (default {d.kappa})")


def body_from_args(a: argparse.Namespace) -> FliptailParameters:
    return FliptailParameters(a.links, a.link_mass, a.half_length, a.mu_n, a.mu_t, a.kappa)


def _design_from_args(a: argparse.Namespace):
    from fliptail_control.design import design_amplitude, design_stiffness

    body = body_from_args(a)
    if a.strategy == "stiffness":
        if a.alpha is None:
            raise ValueError("--strategy stiffness needs --alpha (the fixed amplitude, rad)")
        return design_stiffness(body, a.speed, a.alpha, a.eta, a.method)
    return design_amplitude(body, a.speed, a.eta, a.method, alpha=a.alpha)


def format_design(s: dict[str, object]) -> str:
    ph = "  ".join(f"{x:6.1f}" for x in s["phases_deg"])  # type: ignore[union-attr]
    am = "  ".join(f"{x:6.1f}" for x in s["amplitudes_deg"])  # type: ignore[union-attr]
    ax = s["alpha_exact"]
    af = s["alpha_fbar"]
    lines = [
        f"natural oscillation at v_o = {s['v_o']:.4g} m/s, κ_body = {s['kappa_body']:g}, κ_eff = {s['kappa_eff']:.4g}"
        f" (k_c = {s['k_c']:.4g} N·m/rad), strategy {s['strategy']}",
        f"  period      {s['period_s']:.4f} s   ω = {s['omega']:.4f} rad/s   ρ_o = {s['rho_o']:.4f} 1/s"
        f"   λ_o = {s['lambda_o'][0]:.4f}{s['lambda_o'][1]:+.4f}j",  # type: ignore[index]
        f"  phases      {ph}  deg (φ_1..φ_n)",
        f"  amplitudes  {am}  deg at α = {s['alpha']:.4f} rad",
        f"  α exact     {'—' if ax is None else f'{ax:.4f}'}   α from f̄ {'—' if af is None else f'{af:.4f}'}"
        f"   (design uses {s['method']})",
        f"  f(v_o, α) = {s['predicted_speed']:.4f} m/s   f̄(v_o, α) = {s['predicted_speed_fbar']:.4f} m/s",
    ]
    return "\n".join(lines)


def cmd_design(a: argparse.Namespace) -> int:
    s = _design_from_args(a).summary()
    print(json.dumps(s, indent=2) if a.json else format_design(s))
    return 0


def cmd_paper(a: argparse.Namespace) -> int:
    from fliptail_control.paper import format_fig7, format_table_i, reproduce

    out = Path(a.out)
    res = reproduce(out, body_from_args(a))
    if a.json:
        slim = {k: v for k, v in res.items() if k not in ("fig2_curves", "fig7_curves")}
        (out / "paper.json").write_text(json.dumps(slim, indent=2))
    print(format_table_i(res["table_i"]))  # type: ignore[arg-type]
    print()
    for c in res["fig2"]:  # type: ignore[union-attr]
        print(
            f"Fig. 2: v_o = {c['v_o']} m/s, κ = {c['kappa']:g}: α from f̄ = {c['alpha_fbar']:.3f},"
            f" exact α = {c['alpha_exact']:.3f} (difference {c['alpha_fbar'] - c['alpha_exact']:+.3f} rad)"
        )
    print()
    print(format_fig7(res["fig7_curves"]))  # type: ignore[arg-type]
    print()
    print("wrote " + ", ".join(res["files"] + ([str(out / "paper.json")] if a.json else [])))  # type: ignore[operator]
    return 0


def cmd_simulate(a: argparse.Namespace) -> int:
    """Offline closed loop: design, run law (12) on the bilinear plant, compare with f(v_o, α)."""
    from fliptail_control.analysis import fit_harmonic, last_periods, mean_speed_from_position
    from fliptail_control.closed_loop import random_initial_state, simulate
    from fliptail_sim.plant import BilinearPlant

    if not (a.duration > 0 and math.isfinite(a.duration)):
        raise ValueError(f"--duration must be > 0 s, got {a.duration}")
    d = _design_from_args(a)
    osc = d.oscillation
    plant = BilinearPlant(d.model)
    x0 = random_initial_state(d.body.n, np.random.default_rng(a.seed))
    period = None if a.control_rate == 0 else 1.0 / a.control_rate
    tr = simulate(plant, d.law(), x0, a.duration, period, a.plant_step)
    w = last_periods(tr.t, osc.period, min(10, int(a.duration / osc.period) - 1))
    v_avg = mean_speed_from_position(tr.t, tr.x, w)
    fit = fit_harmonic(tr.t[w], tr.theta[w], osc.omega)
    amp_err = 100 * (fit.amplitudes / osc.amplitudes - 1)
    ph_err = np.degrees(np.angle(np.exp(1j * (fit.phases - osc.phases))))
    res = {
        "design": d.summary(),
        "duration_s": a.duration,
        "control_rate_hz": a.control_rate,
        "average_speed": v_avg,
        "target_speed": d.target_speed,
        "predicted_speed": d.predicted_speed,
        "amplitude_error_pct": amp_err.tolist(),
        "phase_error_deg": ph_err.tolist(),
    }
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    print(format_design(d.summary()))
    rate = "continuous-time law" if period is None else f"law sampled at {a.control_rate:g} Hz"
    print(f"closed loop, {a.duration:g} s from a random state (seed {a.seed}), {rate}:")
    print(
        f"  average speed over the last {round((tr.t[w][-1] - tr.t[w][0]) / osc.period)} periods"
        f" {v_avg:.4f} m/s   target {d.target_speed:.4f} m/s   f(v_o, α) {d.predicted_speed:.4f} m/s"
    )
    print(f"  joint amplitude error {np.array2string(amp_err, precision=2)} %   phase error {np.array2string(ph_err, precision=2)} deg")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fliptail", description="Natural-oscillation control of the fliptail swimmer.")
    sub = p.add_subparsers(dest="command", required=True)

    def design_args(q: argparse.ArgumentParser) -> None:
        q.add_argument("--speed", type=float, default=0.3, help="target average speed v_o in m/s (default 0.3)")
        q.add_argument("--alpha", type=float, default=None, help="amplitude α = ‖z‖ in rad (default: solved from consistency)")
        q.add_argument("--eta", type=float, default=2.0, help="slope η of ε(x) (15) (default 2)")
        q.add_argument("--strategy", choices=("amplitude", "stiffness"), default="amplitude",
                       help="amplitude: solve α at the body's κ; stiffness: fixed --alpha, solve k_c")
        q.add_argument("--method", choices=("exact", "fbar"), default="exact",
                       help="consistency from the exact average (7) or from f̄ (10) (default exact)")
        q.add_argument("--json", action="store_true", help="print one JSON object")
        add_body_arguments(q)

    q = sub.add_parser("design", help="natural oscillation for a target speed (a Table I row)")
    design_args(q)
    q.set_defaults(func=cmd_design)

    q = sub.add_parser("paper", help="regenerate Table I, Fig. 2 and Fig. 7 beside the paper's values")
    q.add_argument("--out", default="paper-out", help="directory for the PNG files (default paper-out)")
    q.add_argument("--json", action="store_true", help="also write paper.json")
    add_body_arguments(q)
    q.set_defaults(func=cmd_paper)

    q = sub.add_parser("simulate", help="offline closed loop of law (12) on the bilinear plant")
    design_args(q)
    q.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    q.add_argument("--control-rate", type=float, default=1000.0, help="law sampling rate in Hz, 0 = continuous (default 1000)")
    q.add_argument("--plant-step", type=float, default=1e-3, help="RK4 step of the plant in s (default 1e-3)")
    q.add_argument("--seed", type=int, default=0, help="seed of the random initial state (default 0)")
    q.set_defaults(func=cmd_simulate)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    try:
        return int(a.func(a))
    except ValueError as exc:  # ModelError, AssumptionViolation, InfeasibleTarget, GainError
        print(f"fliptail {a.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
