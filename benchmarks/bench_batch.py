"""Benchmark of the offline closed loop (issue 13): µs per 1 ms RK4 step with law (12) evaluated every step, on the
bilinear body, measured in one run:

1. ``simulate`` (numpy law, compiled plant step): the baseline;
2. ``simulate_fast`` (law and plant fused in one compiled loop), one member;
3. ``simulate_batch`` with N members (one thread per member, per member-step);
4. the nonlinear body under ``simulate`` (compiled plant step, numpy law), against the bilinear baseline.

The issue's reference for MuJoCo's C step on the equivalent 5-hinge chain with fluid forces is 12 µs per RK4 step
(19 µs with a Python control callback), measured by the issue's author on this machine; MuJoCo is not a
dependency, so it is quoted, not re-measured. Every figure is also printed as a ratio to the baseline measured
in the same run.

Run: .venv/bin/python benchmarks/bench_batch.py [--seconds 20] [--members 64]
"""

from __future__ import annotations

import argparse
import time

from fliptail_control.offline.batch import simulate_batch, simulate_fast
from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_amplitude
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import random_initial_state

MUJOCO_US = 12.0


def per_step(run, steps: int, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return best / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run (default 20)")
    ap.add_argument("--members", type=int, default=64, help="batch size (default 64)")
    a = ap.parse_args()
    d = design_amplitude(FliptailParameters(), 0.3)
    plant, law, x0 = BilinearPlant(d.model), d.law(), random_initial_state(5, 0)
    steps = round(a.seconds / 1e-3)
    simulate_fast(plant, law, x0, 1.0, 1e-3, 1e-3)  # compile (or load the cache) outside the timing
    base = per_step(lambda: simulate(plant, law, x0, a.seconds, 1e-3, 1e-3), steps)
    fast = per_step(lambda: simulate_fast(plant, law, x0, a.seconds, 1e-3, 1e-3), steps)
    worlds = [BilinearPlant(FliptailParameters(mu_n=0.5 * (0.5 + k / a.members)).model()) for k in range(a.members)]
    x0s = [random_initial_state(5, k) for k in range(a.members)]
    batch = per_step(lambda: simulate_batch(worlds, [law] * a.members, x0s, a.seconds, 1e-3, 1e-3), steps * a.members, 1)
    nl_plant = NonlinearFliptail(d.body)
    simulate(nl_plant, law, x0, 0.1, 1e-3, 1e-3)  # compile (or load the cache) outside the timing
    nonlinear = per_step(lambda: simulate(nl_plant, law, x0, a.seconds, 1e-3, 1e-3), steps)
    print(f"offline closed loop, bilinear body, law every 1 ms RK4 step, {a.seconds:g} s:")
    print(f"  simulate (numpy law)        {base:7.2f} µs/step   1.00 × baseline   {base / MUJOCO_US:5.2f} × MuJoCo's 12 µs")
    print(f"  simulate_fast (fused)       {fast:7.2f} µs/step   {fast / base:.3f} × baseline   {fast / MUJOCO_US:5.2f} × MuJoCo's")
    print(f"  simulate_batch, {a.members} members  {batch:7.2f} µs/member-step   {batch / base:.3f} × baseline   "
          f"{batch / MUJOCO_US:5.2f} × MuJoCo's")
    print(f"  nonlinear body, simulate    {nonlinear:7.2f} µs/step   {nonlinear / base:.2f} × the bilinear simulate "
          f"(target ≤ 3 ×), {nonlinear / fast:.1f} × the fused bilinear loop (the batch kernel is bilinear only)")


if __name__ == "__main__":
    main()
