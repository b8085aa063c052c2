"""The final report of ``fliptail up``: what the run reached, beside the design and the offline loop.

:func:`build_report` computes it (a typed structure, written whole by ``--report FILE`` and
``--json``); :func:`report_lines` turns it into the human lines.
"""

from __future__ import annotations

import math
from typing import Any, TypedDict

from fliptail_control.app.config import ScenarioStep
from fliptail_control.theory.describe import loop_text, world_text


class JointErrors(TypedDict):
    """Amplitude (%) and phase (deg) error of each joint against the design."""
    amplitude_error_pct: list[float]
    phase_error_deg: list[float]


class Segment(TypedDict):
    """One segment of a scenario run: its time span, target and measured average speed."""
    start: float
    end: float
    target_speed: float
    kappa_eff: float
    average_speed_last_10_periods: float
    world_changes: dict[str, float]  # the world parameters the scenario has changed, as they are in this segment


class UpReport(TypedDict, total=False):
    """What ``fliptail up`` reports at the end of a run (its ``--json`` document)."""
    sim_time: float
    duration: float
    average_speed_last_10_periods: float  # the simulator's: x_o over the window of 10 design periods
    average_speed_whole_cycles: float  # the monitor's: whole ripple cycles of the last 10 gait periods
    target_speed: float | None
    design: dict[str, Any]
    simulator: dict[str, Any]
    joint_errors: JointErrors | None
    offline_closed_loop_speed: float
    offline_whole_cycles: float
    offline_failure: str  # the offline closed loop left the envelope (where the graph's run may not have): why
    segments: list[Segment]
    domain_id: int
    model: dict[str, Any] | None  # the body the designer and the controller assume
    world: dict[str, Any] | None  # the body the simulator integrates
    speed_loop: dict[str, Any] | None
    energy: dict[str, Any] | None  # analysis.energy.EnergyReport over the last 10 periods (None: states lost)
    controller: dict[str, Any]  # the controller's law (entrainment or tracking) and tracking bandwidth


def segments_of(settings: dict[str, Any], steps: list[tuple[float, ScenarioStep]], averages: list[float],
                end: float) -> list[Segment]:
    """Each applied scenario step as a segment: (applied at, step) pairs, each segment's final average."""
    # the designs, imported here: the graph's clients (``fliptail status``) format reports without the design library
    from fliptail_control.policy.requests import DEFAULTS, SETTINGS, design_from_values, merge_request
    from fliptail_sim.fliptail import FliptailParameters

    body = FliptailParameters.from_mapping(settings)
    vals = {k: {**DEFAULTS, **settings}[k] for k in SETTINGS}
    rows: list[Segment] = []
    ends = [t for t, _ in steps[1:]] + [end]
    world: dict[str, float] = {}
    for (t0, step), t1, avg in zip(steps, ends, averages, strict=True):
        vals = merge_request(vals, {k: v for k, v in step.values.items() if k in SETTINGS})
        world = {**world, **step.world}
        d = design_from_values(body, vals)
        rows.append({"start": t0, "end": t1, "target_speed": d.target_speed, "kappa_eff": d.kappa_eff,
                     "average_speed_last_10_periods": avg, "world_changes": dict(world)})
    return rows


def world_differences(model: dict[str, Any] | None, world: dict[str, Any] | None) -> list[str]:
    """``name world (model value)`` for every body parameter where the simulated world is not the model."""
    if not model or not world:
        return []
    return [f"{k} {world[k]:g} (model {model[k]:g})" for k in model if k in world and world[k] != model[k]]


def ms_text(value: object) -> str:
    """A latency in ms to the µs, like the other figures ("n/a" when there is none)."""
    return f"{float(value):.3f} ms" if isinstance(value, (int, float)) and math.isfinite(value) else "n/a"


def report_lines(rep: UpReport, control_period: float) -> list[str]:
    """The human summary of a report."""
    avg = rep.get("average_speed_last_10_periods", float("nan"))
    cycles = rep.get("average_speed_whole_cycles", float("nan"))
    target = rep.get("target_speed")
    lines = [f"after {rep.get('sim_time', 0.0):.1f} simulated seconds: average speed over the last 10 periods {cycles:.4f} m/s, "
             f"target {float('nan') if target is None else target:.4f} m/s (whole gait periods; over the window of 10 design "
             f"periods {avg:.4f} m/s)"]
    controller = rep.get("controller") or {}
    if controller.get("law") == "tracking":
        lines.append(f"  controller: tracking the design's natural oscillation as a fixed command (PD bandwidth "
                     f"{float(controller['tracking_bandwidth']):g} × the gait frequency), not law (12)")
    diff = world_differences(rep.get("model"), rep.get("world"))
    if diff:
        lines.append("  the simulated world differs from the model: " + ", ".join(diff))
    loop = rep.get("speed_loop") or {}
    if loop.get("enabled"):
        lines.append("  " + loop_text(loop))
    world_id = (rep.get("design") or {}).get("world_identified")
    if world_id is not None:
        lines.append("  " + world_text(world_id))
    errs = rep.get("joint_errors")
    if errs:
        lines.append("  joint amplitude error " + " ".join(f"{x:+.2f}" for x in errs["amplitude_error_pct"]) + " %, phase error "
                     + " ".join(f"{x:+.2f}" for x in errs["phase_error_deg"]) + " deg (last 10 periods, against the design)")
    energy = rep.get("energy")
    if energy:
        from fliptail_control.analysis.energy import energy_lines

        lines.extend("  " + line for line in energy_lines(energy))
    offline = f"  offline closed loop, same control period {control_period * 1e3:g} ms and seed:"
    if "offline_closed_loop_speed" in rep:
        ref, ref_cycles = rep["offline_closed_loop_speed"], rep.get("offline_whole_cycles", float("nan"))
        lines.append(f"{offline} {ref_cycles:.4f} m/s (difference {100 * (cycles / ref_cycles - 1):+.3f} %; over the "
                     f"design window {ref:.4f}, {100 * (avg / ref - 1):+.3f} %)")
    if "offline_failure" in rep:
        lines.append(f"{offline} failed ({rep['offline_failure']}): no reference for this run")
    for seg in rep.get("segments", []):
        lines.append(f"  segment {seg['start']:7.2f}..{seg['end']:7.2f} s: κ_eff {seg['kappa_eff']:.3g}, target "
                     f"{seg['target_speed']:.4f} m/s, average over its last 10 periods {seg['average_speed_last_10_periods']:.4f} m/s"
                     + "".join(f", world {k} {v:g}" for k, v in (seg.get("world_changes") or {}).items()))
    s = rep.get("simulator") or {}
    if s:
        lines.append(f"  simulator: {int(s.get('steps', 0))} steps, {int(s.get('rejected', 0))} rejected commands, "
                     f"{int(s.get('missing', 0))} missing, {int(s.get('saturated', 0))} saturated, latency p50 "
                     f"{ms_text(s.get('latency_p50_ms'))} p99 {ms_text(s.get('latency_p99_ms'))}")
        if s.get("mode") == "realtime":
            lines.append("  " + realtime_text(s, control_period))
    return lines


def realtime_text(s: dict[str, Any], control_period: float) -> str:
    """How a realtime run kept its rate: the pace, the share of steps without a command against the limit, and what
    fell short (the simulator's ``realtime_shortfalls``)."""
    short = s.get("realtime_shortfalls") or []
    share, limit = float(s.get("missing_share", math.nan)), float(s.get("realtime_missing_limit", math.nan))
    prio = int(s.get("thread_priority", 0) or 0)
    sched = f"SCHED_FIFO {prio}" if prio else "the default scheduler"
    head = (f"realtime at {1 / control_period:g} Hz under {sched}: {100 * float(s.get('rate_fraction', math.nan)):.2f} % "
            f"of the rate kept, {100 * share:.2f} % of the steps without a command ({int(s.get('skipped', 0))} skipped to "
            f"keep pace; limit {100 * limit:g} %)")
    return head + (": SHORT of its rate: " + "; ".join(short) if short else ": kept up")
