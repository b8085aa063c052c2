"""Benchmark of the nonlinear body (issue 5). Prints ratios measured in one run.

One RK4 step (four derivative evaluations) of the nonlinear fliptail against one step of the
bilinear plant at the same state and torque, n = 5 (target: at most 3x) and n = 20.

Run: .venv/bin/python benchmarks/bench_nonlinear.py
"""

from __future__ import annotations

import numpy as np
from timing import best_of

from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail


def per_step(plant, state, tau, repeat: int = 2000) -> float:
    def steps() -> None:
        for _ in range(repeat):
            plant.advance(state, tau, 5e-3, 5e-3)

    return best_of(steps, 5) / repeat


def main() -> None:
    for n in (5, 20):
        p = FliptailParameters(n=n)
        rng = np.random.default_rng(0)
        x = np.concatenate([rng.normal(0, 0.3, n), rng.normal(0, 0.5, n), [0.3, 0.0]])
        tau = rng.normal(0, 0.01, n)
        tb = per_step(BilinearPlant(p.model()), x, tau)
        tn = per_step(NonlinearFliptail(p), x, tau)
        print(f"n = {n:2d}: RK4 step bilinear {1e6 * tb:6.1f} µs, nonlinear {1e6 * tn:6.1f} µs, ratio {tn / tb:.2f}"
              + (" (target ≤ 3)" if n == 5 else f"; {1 / tn:,.0f} steps/s"))


if __name__ == "__main__":
    main()
