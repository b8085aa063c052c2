"""Benchmark of the theory library (issue 2). Prints ratios measured in one run.

1. f(v_o, α) by the harmonic solve of (7) against the naive evaluation: simulate (2) along ϑ
   with scipy's RK45 until the transient has died out, then average one period. Both are
   checked against a reference and the naive tolerance is tightened until it is at least as
   accurate as ours ("equal accuracy").
2. A full design (natural oscillation plus exact α) and the whole Fig. 7 family, in ms.

Run: .venv/bin/python benchmarks/bench_theory.py
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from timing import best_of

from fliptail_control.offline.paper import fig7_curves
from fliptail_control.theory.consistency import average_speed, periodic_mean, rectifier_harmonics
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim import FliptailParameters


def naive_average(model, osc, rtol: float) -> float:
    z, w, T = osc.z, osc.omega, osc.period

    def rhs(t, v):
        e = np.exp(1j * w * t)
        th, dth = np.real(z * e), np.real(1j * w * z * e)
        return [-(model.c + th @ model.C @ th) * v[0] - (dth @ model.S @ dth - w * w * th @ model.S @ th + dth @ model.Q @ th)]

    k = int(np.ceil(-np.log(rtol) / (model.c * T))) + 1
    sol = solve_ivp(rhs, [0, k * T], [0.0], rtol=rtol, atol=rtol * 1e-2, dense_output=True)
    tt = np.linspace((k - 1) * T, k * T, 2001)
    return float(np.trapezoid(sol.sol(tt)[0], tt) / T)


def main() -> None:
    body = FliptailParameters()
    model = body.model()
    osc = natural_oscillation(model, 0.3, 1.25)
    ref = periodic_mean(rectifier_harmonics(model, osc), rtol=1e-15)
    ours = average_speed(model, 0.3, 1.25, osc)
    err_ours = abs(ours - ref)
    target = max(err_ours, 1e-9)  # the naive method cannot go much below ~1e-9 with RK45
    rtol = 1e-6
    while True:
        naive = naive_average(model, osc, rtol)
        if abs(naive - ref) <= target or rtol < 1e-13:
            break
        rtol /= 10
    err_naive = abs(naive - ref)
    t_ours = best_of(lambda: average_speed(model, 0.3, 1.25, osc), 50)
    t_naive = best_of(lambda: naive_average(model, osc, rtol), 3)
    print("f(v_o = 0.3, α = 1.25), κ = 5")
    print(f"  harmonic solve of (7): {1e3 * t_ours:8.3f} ms   error {err_ours:.1e}")
    print(f"  naive RK45 (rtol {rtol:.0e}): {1e3 * t_naive:8.3f} ms   error {err_naive:.1e}")
    print(f"  speed-up ratio naive/ours: {t_naive / t_ours:.0f}x (target ≥ 50x)")
    t_design = best_of(lambda: design_amplitude(body, 0.3), 5)
    t_fig7 = best_of(lambda: fig7_curves(body), 2)
    print(f"full design (natural oscillation + exact and f̄ α): {1e3 * t_design:.1f} ms")
    print(f"Fig. 7 family (5 curves × 60 points + 10 intersections): {1e3 * t_fig7:.0f} ms")


if __name__ == "__main__":
    main()
