"""The world-aware speed loop's targets (issue 18), measured in one run and printed beside what they are held to.

1. The robustness maps (``fliptail robustness``'s worlds and settings): bilinear worlds with the loop off, on, and on
   with identification (``--identify``); exact-body worlds with the loop off, on without the twin (``--no-twin``: the
   measured search alone) and on (the twin's guess first). Per map: entrained, diverged,
   speed error median / p95 / max, runs reported out of reach, the worst joint's shape error p95 against the design
   in force (over all runs, and over the runs designed for the identified world). The exact-body map's runs last
   ``--exact-duration`` s.
2. The world's best, checked on ``--worlds`` of the bilinear map's and each exact-body map's out-of-reach runs: the
   loop's final speed against the fastest fixed design ``fliptail reach`` finds in the same world (no loop; target:
   within 5 %).
3. The changing world (μ_n × 0.6 at t = 60 s, bilinear, loop and identification on): periods until the one-period
   average is back within 1 % of the target (target ≤ 15), seconds until the estimate is within 3 % of the new μ_n
   (target ≤ 20).

The maps take minutes each on the 2-core machine; ``--samples`` and ``--grid`` shrink them.

Run: .venv/bin/python benchmarks/bench_world_loop.py [--samples 419] [--grid 9 9] [--worlds 20] [--out DIR]

``--cases DIR/cases.csv`` checks only item 2, over every out-of-reach run of a map ``fliptail robustness [--model
nonlinear]`` made (its own model, duration and seed).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from fliptail_control.offline.closed_loop import random_initial_state, simulate
from fliptail_control.offline.reach import ReachSettings, reach_map
from fliptail_control.offline.robustness import FACTORS, MapSettings, error_stats, run_map, summarize, world_of
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.identification import WorldEstimator
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_control.theory.world_design import IDENTIFY_HORIZON
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.worlds import changed_world, make_plant


def _p95(values: list[float]) -> float:
    return error_stats(values)["p95_abs"]


def map_rows(s: MapSettings, workers: int) -> tuple[list[dict], float]:
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers) as ex:
        rows = run_map(s, ex)
    return rows, time.perf_counter() - t0


def print_map(name: str, rows: list[dict], seconds: float, loop_on: bool) -> None:
    sel = [r for r in rows if r["speed_loop"] == loop_on]
    m = summarize(rows)["loop_on" if loop_on else "loop_off"]
    se = m["speed_error_pct"]
    out = m.get("out_of_reach", 0)  # loop on only: a run with the loop off is never out of reach
    within = sum(1 for r in sel if math.isfinite(r["speed_error_pct"]) and abs(r["speed_error_pct"]) < 1.0)
    ident = [r for r in sel if r.get("designed_for") == "identified"]
    shape = f"{_p95([r['worst_amplitude_error_pct'] for r in sel]):.1f} % / {_p95([r['worst_phase_error_deg'] for r in sel]):.1f}°"
    shape_id = (f"{_p95([r['worst_amplitude_error_pct'] for r in ident]):.2f} % / "
                f"{_p95([r['worst_phase_error_deg'] for r in ident]):.2f}° over {len(ident)}") if ident else "none"
    print(f"| {name} | {m['runs']} | {m['entrained']} | {m['diverged']} | {se['median_abs']:.3f} / {se['p95_abs']:.3f} / "
          f"{se['max_abs']:.3f} | {within} | {out} | {shape} | {shape_id} | {seconds:.0f} s |")


def world_best(factors: dict[str, float], control_period: float, model: str = "nonlinear",
               alpha_range: tuple[float, float] | None = None) -> tuple[float, float]:
    """The speeds of the fastest fixed design ``fliptail reach`` finds in the world of ``factors`` on ``model`` (the
    exact body, or the bilinear one; NaN: none) and of the fastest periodic one (``ReachMap.best_periodic``), over
    ``reach``'s own grid or over α in ``alpha_range`` (its α points 0.2 rad apart, as in ``reach``'s grid)."""
    s = ReachSettings(model=model, control_period=control_period)
    if alpha_range is not None:
        s = replace(s, alpha_range=alpha_range, grid=(s.grid[0], 1 + round((alpha_range[1] - alpha_range[0]) / 0.2)))
    rmap = reach_map(FliptailParameters(), world_of(FliptailParameters(), factors), s)
    best, periodic = rmap.best, rmap.best_periodic
    return (best.speed if best is not None else math.nan, periodic.speed if periodic is not None else math.nan)


def worlds_best(rows: list[dict], count: int | None, s: MapSettings, which: str, workers: int = 1,
                alpha_range: tuple[float, float] | None = None) -> None:
    """A map's out-of-reach runs (the first ``count``, None: all) against ``fliptail reach`` in the same worlds, on the
    map's model, ``workers`` worlds at a time."""
    picked = [r for r in rows if r["speed_loop"] and r.get("out_of_reach") and r["diverged_at_s"] is None][:count]
    body = "exact-body" if s.model == "nonlinear" else f"{s.model}"
    over = f"α {alpha_range[0]:g}-{alpha_range[1]:g} rad" if alpha_range else "its own grid"
    print(f"\n{which}: {len(picked)} out-of-reach runs of the {body} map against the world's best fixed design (fliptail reach "
          f"over {over}, no loop; target: the run ends within 5 % of it)\n")
    print("| μ_n | μ_t | κ | m_o | loop ends at m/s | world's best m/s | ratio | fastest periodic gait m/s | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    ratios, to_periodic = [], []
    worlds = [{k: r[f"{k}_factor"] for k in FACTORS} for r in picked]
    with ProcessPoolExecutor(max(1, workers)) as ex:
        bests = list(ex.map(world_best, worlds, [s.control_period] * len(worlds), [s.model] * len(worlds),
                            [alpha_range] * len(worlds), chunksize=4))
    for r, factors, (b, bp) in zip(picked, worlds, bests, strict=True):
        ratios.append(r["average_speed"] / b)
        to_periodic.append(r["average_speed"] / bp)
        print(f"| {factors['mu_n']:.3f} | {factors['mu_t']:.3f} | {factors['kappa']:.3f} | {factors['m_o']:.3f} | "
              f"{r['average_speed']:.4f} | {b:.4f} | {ratios[-1]:.3f} | {bp:.4f} | {to_periodic[-1]:.3f} |")
    for what, values in (("the world's best", ratios), ("the fastest periodic gait (one-period means within 2 %)", to_periodic)):
        a = np.array(values)
        if a.size:
            print(f"\nwithin 5 % of {what}: {int(np.sum(a >= 0.95))} of {a.size} (worst ratio {np.nanmin(a):.3f}, "
                  f"median {np.nanmedian(a):.3f})")


def changing_world() -> None:
    body = FliptailParameters()
    d = design_amplitude(body, 0.3)
    new = changed_world(body, {"mu_n": 0.6 * body.mu_n})
    loop = SpeedLoop.from_design(d, 0.3, estimator=WorldEstimator(body, horizon=IDENTIFY_HORIZON))
    seen: list[tuple[float, float]] = []
    original = loop.estimator.estimate  # type: ignore[union-attr]

    def watched():
        e = original()
        if e is not None:
            seen.append((loop.last_t, e.values["mu_n"]))
        return e

    loop.estimator.estimate = watched  # type: ignore[union-attr,method-assign]
    tr = simulate(make_plant(body), d.law(), random_initial_state(5, 0), 120.0, 0.005, 0.005, speed_loop=loop,
                  worlds=[(60.0, make_plant(new))])
    back = next((e.t for e in tr.loop if e.t > 60.0 and abs(e.measured / 0.3 - 1) < 0.01), math.inf)
    est = next((t for t, mu in seen if t > 60.0 and abs(mu / new.mu_n - 1) <= 0.03), math.inf)
    print(f"\nchanging world (μ_n 0.5 → 0.3 at t = 60 s, bilinear, loop and identification on): back within 1 % after "
          f"{(back - 60.0) / loop.period:.1f} periods (target ≤ 15), estimate within 3 % after {est - 60.0:.1f} s "
          f"(target ≤ 20); final {loop.state()['message']}")


def read_cases(path: Path) -> list[dict]:
    """A robustness map's cases.csv, with the columns :func:`worlds_best` reads typed."""
    rows = []
    with path.open() as fh:
        for r in csv.DictReader(fh):
            rows.append({**r, "speed_loop": r["speed_loop"] == "True", "out_of_reach": r["out_of_reach"] == "True",
                         "diverged_at_s": float(r["diverged_at_s"]) if r["diverged_at_s"] else None,
                         "average_speed": float(r["average_speed"]) if r["average_speed"] else math.nan,
                         **{f"{k}_factor": float(r[f"{k}_factor"]) for k in FACTORS}})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=419)
    ap.add_argument("--grid", type=int, nargs=2, default=(9, 9))
    ap.add_argument("--worlds", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--exact-duration", type=float, default=150.0,
                    help="s per run of the exact-body map (default 150: the search for the world's best takes up to a "
                         "minute after the loop finds the peak)")
    ap.add_argument("--out", default=None, help="write each map's rows as CSV here")
    ap.add_argument("--cases", default=None, metavar="CSV",
                    help="only check a map made by fliptail robustness (its cases.csv; the model from the summary.json "
                         "beside it): every out-of-reach run against fliptail reach in its world")
    ap.add_argument("--reach-alpha", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                    help="the world's best over these amplitudes (rad; e.g. 0.6 3 for every α up to the designer's "
                         "alpha_max), not fliptail reach's own 0.6-1.8")
    a = ap.parse_args()
    ra = tuple(a.reach_alpha) if a.reach_alpha else None
    if a.cases:
        rows = read_cases(Path(a.cases))
        summary = Path(a.cases).with_name("summary.json")
        settings = json.loads(summary.read_text())["settings"] if summary.exists() else {}
        s = MapSettings(model=settings.get("model", "nonlinear"), control_period=settings.get("control_period", MapSettings.control_period))
        worlds_best(rows, None, s, f"{a.cases}", a.workers, ra)
        return 0
    out = Path(a.out or tempfile.mkdtemp(prefix="bench_world_loop-"))
    out.mkdir(parents=True, exist_ok=True)
    print("| map, speed loop | runs | entrained | diverged | speed error % median / p95 / max | within 1 % | out of reach "
          "| shape p95 (all) | shape p95 (designed for the identified world) | wall |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    maps = {}
    for name, model, identify, twin in (("bilinear", "bilinear", False, True), ("bilinear, identify", "bilinear", True, True),
                                        ("exact, no twin", "nonlinear", False, False), ("exact", "nonlinear", False, True)):
        s = MapSettings(grid=tuple(a.grid), samples=a.samples, model=model, identify=identify, twin=twin,
                        duration=a.exact_duration if model == "nonlinear" else 60.0)
        rows, seconds = map_rows(s, a.workers)
        maps[name] = (rows, s)
        with (out / f"{name.replace(', ', '-')}.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
            w.writeheader()
            w.writerows(rows)
        if not identify and twin:
            print_map(f"{name}, off", rows, seconds, False)
        print_map(f"{name}, on", rows, seconds, True)
    worlds_best(maps["bilinear"][0], a.worlds, maps["bilinear"][1], "the bilinear loop", a.workers, ra)
    worlds_best(maps["exact, no twin"][0], a.worlds, maps["exact, no twin"][1], "the loop without the twin", a.workers, ra)
    worlds_best(maps["exact"][0], a.worlds, maps["exact"][1], "the loop with the twin", a.workers, ra)
    changing_world()
    print(f"\nrows: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
