"""``fliptail compare``: law (12) and the tracking baseline at equal speed over the robustness map's worlds, against
the least-power floor, and both through a world that changes mid-run; its files (compare.csv, compare.png,
report.md, summary.json)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fliptail_control.analysis.energy import body_energy
from fliptail_control.analysis.figures import FigureInfo
from fliptail_control.analysis.steady_state import gait_period_means, settle_time
from fliptail_control.app import output
from fliptail_control.app.executors import SCHEDULER_TIMEOUT, executor_for
from fliptail_control.offline.compare import (
    COLUMNS,
    CompareSettings,
    column_design,
    pairs,
    run_compare,
    summarize_compare,
    twin_for,
)
from fliptail_control.offline.robustness import DEFAULT_RANGES, write_csv
from fliptail_control.theory.least_power import power_floor
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_control.theory.tracking import CONTROLLERS, TrackingRule
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import random_initial_state
from fliptail_sim.validation import ConfigError, DivergenceError
from fliptail_sim.worlds import changed_world, make_plant

#: The mid-run change of the world-aware issue's scenario (config/world_change.yaml): μ_n 0.5 → 0.3 at t = 60 s.
CHANGE_AT, CHANGE = 60.0, {"mu_n": 0.3}
#: The transient whose mean power is reported: the first 30 s after the change.
TRANSIENT = 30.0
LABEL = {"entrainment": "law (12)", "tracking": "tracking", "efficient": "law (12), efficient design"}


def world_change_run(c: CompareSettings, model: str, controller: str) -> dict[str, Any]:
    """One run of ``controller`` (a column of :data:`~fliptail_control.offline.compare.COLUMNS`) through the change
    (speed loop on, 120 s): the speed error and the power before the change and over its transient, and when the speed
    is back within 1 % of the target for good."""
    s = c.map
    nominal = FliptailParameters()
    d = column_design(controller, s.target_speed)
    loop = SpeedLoop.from_design(d, s.target_speed, alpha_max=s.alpha_max, guide=twin_for(controller, nominal, s))
    after = changed_world(nominal, CHANGE)
    tracking = TrackingRule(d.model, c.bandwidth) if controller == "tracking" else None
    from fliptail_control.offline.closed_loop import simulate

    row: dict[str, Any] = {"model": model, "controller": controller}
    try:
        tr = simulate(make_plant(nominal, model), d.law(), random_initial_state(nominal.n, s.seed), 2 * CHANGE_AT,
                      s.control_period, s.control_period, speed_loop=loop, tracking=tracking,
                      worlds=[(CHANGE_AT, make_plant(after, model))])
    except DivergenceError as exc:
        return {**row, "diverged": str(exc)}
    period = loop.design.oscillation.period
    later = tr.t >= CHANGE_AT
    means = gait_period_means(tr.t[later], tr.v[later], period)
    worst = float(np.max(np.abs(means[:, 1] / s.target_speed - 1))) if means.shape[0] else math.nan
    settled = settle_time(tr.t[later], tr.v[later], s.target_speed, period)
    before = body_energy(nominal, tr.t[tr.t <= CHANGE_AT], tr.theta[tr.t <= CHANGE_AT], tr.tau[tr.t <= CHANGE_AT],
                         tr.x[tr.t <= CHANGE_AT], period)
    end = body_energy(after, tr.t, tr.theta, tr.tau, tr.x, period)
    sel = (tr.t >= CHANGE_AT) & (tr.t <= CHANGE_AT + TRANSIENT)
    transient = body_energy(after, tr.t[sel], tr.theta[sel], tr.tau[sel], tr.x[sel], period, int(TRANSIENT // period))
    return {**row, "diverged": "", "settled_after_s": None if math.isnan(settled) else settled, "worst_speed_error_pct": 100 * worst,
            "power_before_mw": 1e3 * before.mean_power_w, "power_transient_mw": 1e3 * transient.mean_power_w,
            "power_end_mw": 1e3 * end.mean_power_w,
            "floor_end_mw": 1e3 * power_floor(after.model(), s.target_speed).power}


def figure(path: Path, rows: list[dict[str, Any]], c: CompareSettings) -> FigureInfo:
    """Per body: cost of transport over μ_n × κ for law (12) and for tracking (one colour scale), and their ratio
    (tracking / law (12), log scale centred on 1); a run not at the target speed is grey with a ×."""
    import matplotlib
    from matplotlib.colors import LogNorm

    from fliptail_control.analysis.figures import cell_edges, new_figure, save

    r = {**DEFAULT_RANGES, **c.map.ranges}
    nx, ny = c.map.grid
    extent = (*cell_edges(*r["mu_n"], nx), *cell_edges(*r["kappa"], ny))
    xs, ys = np.linspace(*r["mu_n"], nx), np.linspace(*r["kappa"], ny)
    fig, axes = new_figure(len(c.models), 3, figsize=(15, 4.2 * len(c.models)))
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.35")
    for row_axes, model in zip(axes, c.models, strict=True):
        grids = {k: np.full((nx, ny), math.nan) for k in CONTROLLERS}
        missed: dict[str, list[tuple[float, float]]] = {k: [] for k in CONTROLLERS}
        for (m, kind, index), p in pairs(rows).items():
            if m != model or kind != "grid":
                continue
            i, j = index // ny, index % ny
            for k in CONTROLLERS:
                if k in p and p[k]["at_speed"]:
                    grids[k][i, j] = p[k]["cost_of_transport"]
                else:
                    missed[k].append((xs[i], ys[j]))
        finite = np.concatenate([g[np.isfinite(g)] for g in grids.values()])
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        for ax, k in zip(row_axes[:2], CONTROLLERS, strict=True):
            im = ax.imshow(grids[k].T, origin="lower", aspect="auto", cmap=cmap, vmin=lo, vmax=hi, extent=extent)
            if missed[k]:
                ax.plot(*zip(*missed[k], strict=True), "x", color="white", linestyle="none", markersize=8,
                        label=f"not at the target speed ({len(missed[k])})")
                ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=8, facecolor="0.6")
            ax.set_title(f"{LABEL[k]}: cost of transport E/(mgd), {model}")
            fig.colorbar(im, ax=ax)
        ratio = grids["tracking"] / grids["entrainment"]
        fin = ratio[np.isfinite(ratio)]
        span = float(np.max(np.abs(np.log(fin)))) if fin.size else 1.0
        span = max(span, 1e-3)
        im = row_axes[2].imshow(ratio.T, origin="lower", aspect="auto", extent=extent,
                                cmap=matplotlib.colormaps["RdBu_r"].with_extremes(bad="0.35"),
                                norm=LogNorm(vmin=math.exp(-span), vmax=math.exp(span)))
        row_axes[2].set_title(f"tracking / law (12), {model} (> 1: law (12) cheaper)")
        bar = fig.colorbar(im, ax=row_axes[2])
        ticks = [x for x in (0.2, 0.25, 0.33, 0.5, 0.67, 0.8, 1.0, 1.25, 1.5, 2.0, 3.0, 4.0, 5.0)
                 if math.exp(-span) <= x <= math.exp(span)]
        bar.set_ticks(ticks, labels=[f"{x:g}" for x in ticks])
        bar.minorticks_off()
        for ax in row_axes:
            ax.set_xlabel("μ_n / nominal")
            ax.set_ylabel("κ / nominal")
    return save(fig, path)


def _cell(q: dict[str, float], fmt: str = ".2f") -> str:
    return f"{q['median']:{fmt}} ({q['p5']:{fmt}}…{q['p95']:{fmt}})" if q["count"] else "–"


def write_report(path: Path, summary: dict[str, Any], changes: list[dict[str, Any]], c: CompareSettings,
                 floor: dict[str, float]) -> None:
    """report.md: the settings, the table per body and controller, the pairwise ratio, the nominal world, the
    world change."""
    s = c.map
    lines = ["# Is the natural oscillation cheaper than tracking?", "",
             f"Every world of the robustness map ({s.grid[0]} × {s.grid[1]} grid over μ_n × κ and {s.samples} Monte Carlo "
             f"worlds, seed {s.seed}) swum for {s.duration:g} s at {1 / s.control_period:g} Hz from the same state by law "
             f"(12) of the nominal design and by the tracking baseline (the same design's natural oscillation as a fixed "
             f"command, computed-torque PD, bandwidth {c.bandwidth:g} × ω), the speed loop on for both (target "
             f"{s.target_speed:g} m/s); the grid's worlds also by law (12) of the efficient design (one stiffness "
             "compensation gain per motor, the natural oscillation of least power at the target, theory/efficient.py; "
             "the speed loop moves its uniform k_c and α, its per-motor gains stay). Energy over the last 10 gait "
             "periods; the floor is the least-power harmonic gait at the speed the run swam, in the bilinear model of "
             "its world (theory/least_power.py). Cells: median "
             "(5th…95th percentile) over the runs at the target speed (entrained, within 1 %).", "",
             f"The floor in the nominal world at {s.target_speed:g} m/s: {1e3 * floor['power']:.2f} mW at ω "
             f"{floor['omega']:.3f} rad/s (cost of transport {floor['cost_of_transport']:.4f}).", "",
             "| body | controller | runs | entrained | diverged | at speed | power mW | cost of transport | × the floor "
             "| worst torque rms mN·m | peak mN·m | gait ω / the world's natural ω |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for model, per in summary.items():
        for k in COLUMNS:
            m = per[k]
            lines.append(f"| {model} | {LABEL[k]} | {m['runs']} | {m['entrained']} | {m['diverged']} | {m['at_speed']} | "
                         f"{_cell(m['mean_power_mw'])} | {_cell(m['cost_of_transport'], '.4f')} | "
                         f"{_cell(m['power_ratio_to_floor'])} | {_cell(m['torque_rms_max_mnm'])} | "
                         f"{_cell(m['torque_peak_max_mnm'])} | {_cell(m['world_natural_frequency_ratio'], '.3f')} |")
    lines += ["", "Pairwise, over the worlds where both controllers swam at the target speed: tracking's power over law "
              "(12)'s.", "", "| body | worlds | median (5th…95th) | min…max | law (12) cheaper in |", "|---|---|---|---|---|"]
    for model, per in summary.items():
        t = per["tracking_over_entrainment"]
        q = t["power_ratio"]
        lines.append(f"| {model} | {t['worlds']} | {_cell(q, '.3f')} | {q['min']:.3f}…{q['max']:.3f} | "
                     f"{t['entrainment_cheaper']} of {t['worlds']} |")
    lines += ["", "Pairwise, over the grid's worlds where both swam at the target speed: the efficient design's power over "
              "the default design's (both law (12)).", "", "| body | worlds | median (5th…95th) | min…max | "
              "efficient cheaper in |", "|---|---|---|---|---|"]
    for model, per in summary.items():
        t = per["efficient_over_entrainment"]
        q = t["power_ratio"]
        lines.append(f"| {model} | {t['worlds']} | {_cell(q, '.3f')} | "
                     + (f"{q['min']:.3f}…{q['max']:.3f}" if q["count"] else "–") + f" | {t['efficient_cheaper']} of {t['worlds']} |")
    lines += ["", "The nominal world (the model itself):", "", "| body | controller | speed m/s | power mW | × the floor | "
              "cost of transport |", "|---|---|---|---|---|---|"]
    for model, per in summary.items():
        for k, r in (per["nominal"] or {}).items():
            lines.append(f"| {model} | {LABEL[k]} | {r['average_speed']:.4f} | {r['mean_power_mw']:.2f} | "
                         f"{r['power_ratio_to_floor']:.2f} | {r['cost_of_transport']:.4f} |")
    lines += ["", f"A world that changes: μ_n {FliptailParameters().mu_n:g} → {CHANGE['mu_n']:g} N·s/m at t = {CHANGE_AT:g} s "
              "(config/world_change.yaml), 120 s, speed loop on.", "",
              "| body | controller | settled within 1 % after | worst speed error after the change | power before mW | "
              "power in the 30 s after mW | power at the end mW | floor at the end mW |", "|---|---|---|---|---|---|---|---|"]
    for ch in changes:
        if ch["diverged"]:
            lines.append(f"| {ch['model']} | {LABEL[ch['controller']]} | diverged: {ch['diverged']} | | | | | |")
            continue
        settled = "not by the end" if ch["settled_after_s"] is None else f"{ch['settled_after_s']:.1f} s"
        lines.append(f"| {ch['model']} | {LABEL[ch['controller']]} | {settled} | {ch['worst_speed_error_pct']:.1f} % | "
                     f"{ch['power_before_mw']:.2f} | {ch['power_transient_mw']:.2f} | {ch['power_end_mw']:.2f} | "
                     f"{ch['floor_end_mw']:.2f} |")
    lines += ["", "Files: compare.csv (every run), compare.png (cost of transport over μ_n × κ and the ratio), summary.json."]
    path.write_text("\n".join(lines) + "\n")


def compare(out: Path, c: CompareSettings, scheduler: str | None = None, workers: int | None = None,
            scheduler_timeout: float = SCHEDULER_TIMEOUT) -> dict[str, Any]:
    """Run the comparison and write its files into ``out``."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; give a directory")
    out.mkdir(parents=True, exist_ok=True)
    with executor_for(scheduler, workers, scheduler_timeout) as ex, output.progress(total=c.loops, desc="compare", unit="loop") as bar:
        rows = run_compare(c, ex, bar.update)
        changes = [ex.submit(world_change_run, c, m, k) for m in c.models for k in COLUMNS]
        change_rows = [f.result() for f in changes]
    summary = summarize_compare(rows)
    nominal = FliptailParameters()
    g = power_floor(nominal.model(), c.map.target_speed)
    floor = {"power": g.power, "omega": g.omega, "cost_of_transport": g.cost_of_transport(nominal.n * nominal.m_o)}
    write_csv(out / "compare.csv", rows)
    figure(out / "compare.png", rows, c)
    write_report(out / "report.md", summary, change_rows, c, floor)
    doc = {"summary": summary, "world_change": change_rows, "floor": floor,
           "files": [str(out / n) for n in ("compare.csv", "compare.png", "report.md", "summary.json")]}
    (out / "summary.json").write_text(json.dumps(doc, indent=2, default=str))
    return doc
