"""The exact body's wandering gaits: is the speed ``fliptail reach`` gives one a property of the design (issue 18)?

Over α 0.6-3 rad (the letter of issue 18's "α ≤ α_max"), the fastest fixed design of some slow exact worlds is a gait
whose one-period means wander by 5-60 %. Against those the speed loop, which holds periodic gaits only, ends 5-8 %
short. A wandering gait's speed over 10 periods could be a lucky window of one start; if so, the best of ~130 such
cells overstates what the design swims. For each world named (default: the seven of the default exact map that miss
5 % of the best over α 0.6-3), this prints:

1. the loop's end (the default exact map's settings, 60 s, loop on) beside ``reach``'s best and best periodic cell
   over κ_eff 1-10 × α 0.6-3 rad (10 × 13, 40 s runs, as the issue's check);
2. reach's four fastest cells, each swum ``--long`` s from four random starts: the mean and spread of its 10-period
   means after 40 s (a design property if the spread is small);
3. the fastest cell swum 80 s from the state the loop holds at 60 s: its 10-period means, in order (whether the
   world reaches that speed from where the loop is).

Run: .venv/bin/python benchmarks/bench_wandering.py [--worlds grid:8,monte_carlo:23,...] [--long 240]
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from fliptail_control.analysis.steady_state import window_means
from fliptail_control.offline import robustness
from fliptail_control.offline.batch import simulate_batch
from fliptail_control.offline.reach import REACH_PERIODS, ReachSettings, reach_map
from fliptail_control.theory.design import design_at_stiffness
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import random_initial_state
from fliptail_sim.worlds import make_plant

MISSES = "grid:8,monte_carlo:23,monte_carlo:49,monte_carlo:220,monte_carlo:85,monte_carlo:150,monte_carlo:353"
SETTLE = 40.0  # s of each run left out before its 10-period windows


def windows(t: np.ndarray, v: np.ndarray, period: float, start: float) -> list[float]:
    """The means of v over consecutive REACH_PERIODS-period windows ending at the record's end, back to ``start``."""
    span = REACH_PERIODS * period
    return [float(m) for m in window_means(t, v, span, int((t[-1] - start) / span))]


def loop_end(case: robustness.Case, s: robustness.MapSettings) -> tuple[dict[str, Any], np.ndarray]:
    """The map's loop-on row for ``case`` and the state its run ends in."""
    captured: dict[str, Any] = {}
    batch = robustness.simulate_batch

    def keep(*args: Any, **kwargs: Any) -> Any:
        captured["res"] = res = batch(*args, **kwargs)
        return res

    robustness.simulate_batch = keep
    try:
        rows = robustness.run_chunk([case], s)
    finally:
        robustness.simulate_batch = batch
    return rows[1], captured["res"].trajectories[1].state[-1].copy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default=MISSES, help="kind:index,... of the default exact map")
    ap.add_argument("--long", type=float, default=240.0, help="s of each run from four starts")
    a = ap.parse_args()
    s = robustness.MapSettings(model="nonlinear")
    cases = {(c.kind, c.index): c for c in robustness.make_cases(s)}
    nominal = FliptailParameters()
    for item in a.worlds.split(","):
        kind, idx = item.split(":")
        case = cases[(kind, int(idx))]
        body = robustness.world_of(nominal, case.factors)
        row, held_state = loop_end(case, s)
        held = float(row["average_speed"])
        rmap = reach_map(nominal, body, ReachSettings(model="nonlinear", alpha_range=(0.6, 3.0), grid=(10, 13)))
        best, periodic = rmap.best, rmap.best_periodic
        assert best is not None and periodic is not None
        print(f"\n{kind} {idx}: the loop ends at {held:.4f} m/s (out of reach: {row['out_of_reach']}); reach's best "
              f"{best.speed:.4f} (κ_eff {best.kappa_eff:.3g}, α {best.alpha:.3g}, wander {100 * best.wander:.0f} %): "
              f"{held / best.speed:.3f} ×; best periodic {periodic.speed:.4f}: {held / periodic.speed:.3f} ×", flush=True)
        plant = make_plant(body, "nonlinear")
        top = sorted((c for c in rmap.cells if math.isfinite(c.speed)), key=lambda c: -c.speed)[:4]
        for cell in top:
            d = design_at_stiffness(nominal, cell.kappa_eff, cell.alpha, 2.0)
            x0s = [random_initial_state(nominal.n, seed) for seed in range(4)]
            res = simulate_batch([plant] * 4, [d.law() for _ in x0s], x0s, a.long, 0.005, 0.005)
            means = [m for tr, left in zip(res.trajectories, res.diverged_at, strict=True) if left is None
                     for m in windows(tr.t, tr.v, d.oscillation.period, SETTLE)]
            print(f"  κ_eff {cell.kappa_eff:.3g}, α {cell.alpha:.3g}: reach {cell.speed:.4f} (wander "
                  f"{100 * cell.wander:.0f} %); 10-period means from 4 starts: mean {np.mean(means):.4f}, sd "
                  f"{np.std(means):.4f}, {len(means)} windows; the loop's end {held / np.mean(means):.3f} × their mean",
                  flush=True)
        d = design_at_stiffness(nominal, best.kappa_eff, best.alpha, 2.0)
        res = simulate_batch([plant], [d.law()], [held_state], 80.0, 0.005, 0.005)
        if res.diverged_at[0] is not None:
            print(f"  from the loop's held state: left the envelope at {res.diverged_at[0]:.2f} s")
        else:
            tr = res.trajectories[0]
            print("  from the loop's held state, reach's best, 10-period means in order: "
                  + " ".join(f"{m:.4f}" for m in windows(tr.t, tr.v, d.oscillation.period, 0.0)), flush=True)


if __name__ == "__main__":
    main()
