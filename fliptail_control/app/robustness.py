"""``fliptail robustness``: the robustness map on an executor (local processes, or a Dask distributed cluster),
with a progress bar, and its files (cases.csv, heatmap.png, report.md, summary.json)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fliptail_control.app import output
from fliptail_control.app.executors import SCHEDULER_TIMEOUT, executor_for
from fliptail_control.offline.robustness import MapSettings, heatmap, run_map, settings_dict, summarize, write_csv, write_report
from fliptail_sim.validation import ConfigError


def robustness(out: Path, s: MapSettings, scheduler: str | None = None, workers: int | None = None,
               floquet: bool = True, scheduler_timeout: float = SCHEDULER_TIMEOUT) -> dict[str, Any]:
    """Run the robustness map for ``settings`` and write its CSV, heatmaps and report into ``out``."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; give a directory")
    out.mkdir(parents=True, exist_ok=True)
    with executor_for(scheduler, workers, scheduler_timeout) as ex, \
            output.progress(total=s.loops, desc="robustness", unit="loop") as bar:
        rows = run_map(s, ex, bar.update)
    summary = summarize(rows)
    nominal: dict[str, Any] | None = None
    if floquet and s.model != "mujoco":  # the multipliers need the exact derivative of a plant we wrote
        from fliptail_control.theory.design import design_amplitude
        from fliptail_control.theory.floquet import floquet as floquet_of
        from fliptail_sim.fliptail import FliptailParameters

        d = design_amplitude(FliptailParameters(), s.target_speed)
        from fliptail_sim.worlds import make_plant

        plant = make_plant(d.body, s.model)
        nominal = {"continuous": floquet_of(d, plant).summary(),
                   f"sampled at {1 / s.control_period:g} Hz": floquet_of(d, plant, s.control_period).summary()}
    write_csv(out / "cases.csv", rows)
    heatmap(out / "heatmap.png", rows, s)
    write_report(out / "report.md", summary, s, nominal)
    doc = {"settings": settings_dict(s), "summary": summary, "nominal_floquet": nominal,
           "files": [str(out / n) for n in ("cases.csv", "heatmap.png", "report.md", "summary.json")]}
    (out / "summary.json").write_text(json.dumps(doc, indent=2))
    return doc
