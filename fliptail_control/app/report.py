"""The final report of ``fliptail up``: what the run reached, beside the design and the offline loop.

:func:`build_report` computes it (a typed structure, written whole by ``--report FILE`` and
``--json``); :func:`report_lines` turns it into the human lines.
"""

from __future__ import annotations

from typing import Any, TypedDict

from fliptail_control.analysis.steady_state import window_mean
from fliptail_control.app.config import ScenarioStep
from fliptail_control.offline.closed_loop import simulate
from fliptail_control.ros.settings import SETTINGS, design_from_values
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import BilinearPlant, random_initial_state


class JointErrors(TypedDict):
    amplitude_error_pct: list[float]
    phase_error_deg: list[float]


class Segment(TypedDict):
    start: float
    end: float
    target_speed: float
    kappa_eff: float
    average_speed_last_10_periods: float


class UpReport(TypedDict, total=False):
    sim_time: float
    duration: float
    average_speed_last_10_periods: float
    target_speed: float | None
    design: dict[str, Any]
    simulator: dict[str, Any]
    joint_errors: JointErrors | None
    offline_closed_loop_speed: float
    segments: list[Segment]
    domain_id: int


def offline_reference(settings: dict[str, Any], sim: dict[str, Any], duration: float) -> float:
    """The offline closed loop's average speed over the last 10 periods, same settings and seed."""
    body = FliptailParameters.from_mapping(settings)
    d = design_from_values(body, {k: settings[k] for k in SETTINGS})
    x0 = random_initial_state(body.n, int(sim.get("seed", 0)))
    tr = simulate(BilinearPlant(body.model()), d.law(), x0, duration, float(sim["control_period"]), float(sim["plant_step"]))
    return window_mean(tr.t, tr.v, float(tr.t[-1]), 10 * d.oscillation.period)


def segments_of(settings: dict[str, Any], steps: list[tuple[float, ScenarioStep]], averages: list[float],
                end: float) -> list[Segment]:
    """Each applied scenario step as a segment: (applied at, step) pairs, each segment's final average."""
    body = FliptailParameters.from_mapping(settings)
    vals = {k: settings[k] for k in SETTINGS}
    rows: list[Segment] = []
    ends = [t for t, _ in steps[1:]] + [end]
    for (t0, step), t1, avg in zip(steps, ends, averages, strict=True):
        vals.update(step.values)
        d = design_from_values(body, vals)
        rows.append({"start": t0, "end": t1, "target_speed": d.target_speed, "kappa_eff": d.kappa_eff,
                     "average_speed_last_10_periods": avg})
    return rows


def report_lines(rep: UpReport, control_period: float) -> list[str]:
    """The human summary of a report."""
    avg = rep.get("average_speed_last_10_periods", float("nan"))
    target = rep.get("target_speed")
    lines = [f"after {rep.get('sim_time', 0.0):.1f} simulated seconds: average speed over the last 10 periods {avg:.4f} m/s, "
             f"target {float('nan') if target is None else target:.4f} m/s"]
    errs = rep.get("joint_errors")
    if errs:
        lines.append("  joint amplitude error " + " ".join(f"{x:+.2f}" for x in errs["amplitude_error_pct"]) + " %, phase error "
                     + " ".join(f"{x:+.2f}" for x in errs["phase_error_deg"]) + " deg (last 10 periods, against the design)")
    if "offline_closed_loop_speed" in rep:
        ref = rep["offline_closed_loop_speed"]
        lines.append(f"  offline closed loop, same control period {control_period * 1e3:g} ms and seed: {ref:.4f} m/s"
                     f" (difference {100 * (avg / ref - 1):+.3f} %)")
    for seg in rep.get("segments", []):
        lines.append(f"  segment {seg['start']:7.2f}..{seg['end']:7.2f} s: κ_eff {seg['kappa_eff']:.3g}, target "
                     f"{seg['target_speed']:.4f} m/s, average over its last 10 periods {seg['average_speed_last_10_periods']:.4f} m/s")
    s = rep.get("simulator") or {}
    if s:
        lines.append(f"  simulator: {int(s.get('steps', 0))} steps, {int(s.get('rejected', 0))} rejected commands, "
                     f"{int(s.get('missing', 0))} missing, {int(s.get('saturated', 0))} saturated, latency p50 "
                     f"{s.get('latency_p50_ms')} ms p99 {s.get('latency_p99_ms')} ms")
    return lines
