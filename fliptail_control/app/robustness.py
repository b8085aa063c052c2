"""``fliptail robustness``: the robustness map on an executor (local processes, or a Dask distributed cluster),
with a progress bar, and its files (cases.csv, heatmap.png, report.md, summary.json)."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from fliptail_control.app import output
from fliptail_control.offline.robustness import MapSettings, heatmap, run_map, settings_dict, summarize, write_csv, write_report
from fliptail_sim.validation import ConfigError, in_range, integer

#: Wall seconds a Dask client tries to reach its scheduler before the command is refused (--scheduler-timeout).
SCHEDULER_TIMEOUT = 20.0


@contextmanager
def executor_for(scheduler: str | None, workers: int | None,
                 scheduler_timeout: float = SCHEDULER_TIMEOUT) -> Iterator[Executor]:
    """Local processes by default; with ``scheduler`` (``tcp://HOST:PORT``) a Dask distributed client's executor,
    refused if the scheduler does not answer within ``scheduler_timeout`` wall seconds."""
    if scheduler:
        wait = in_range("--scheduler-timeout", scheduler_timeout, 0.1, 3600.0, "s", ConfigError)
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs Dask distributed: pip install 'distributed'") from None
        try:
            client = Client(scheduler, timeout=f"{wait}s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"no Dask scheduler answers at {scheduler}: {exc}") from None
        try:
            yield client.get_executor()
        finally:
            client.close()
        return
    count = integer("--workers", workers if workers is not None else (os.cpu_count() or 1), 1, 1024, ConfigError)
    with ProcessPoolExecutor(max_workers=count) as ex:
        yield ex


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
