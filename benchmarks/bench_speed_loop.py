"""The speed loop's targets (issue 12), loop off against loop on, measured in one run.

Offline closed loop (the same objects as the graph, 200 Hz unless stated):
1. the nonlinear body, Table II setup (μ_t = 0, κ = 5, η = 2, α = 0.27, 0.53, 1.07, 1.6; target = the bilinear
   design speed): within 0.5 %, settled (every gait-period mean within 1 %) ≤ 20 periods after the loop starts;
2. mismatched worlds on the bilinear body (design at the defaults, target 0.3 m/s): within 0.5 %, or refused
   as unreachable with the reachable speed;
3. the zero-order hold at 200 Hz and 100 Hz: within 0.1 %;
4. target steps 0.30 → 0.20 → 0.34 m/s: settled ≤ 20 periods after each step, overshoot ≤ 2 %.
With ``--graph``, through the lockstep graph (``fliptail up``): the μ_t × 3 world, the nonlinear body at α = 1.6,
and Fig. 8 with the loop (each segment within 0.5 % of its target).

Averages are over whole ripple cycles of the last 10 gait periods (README, "The speed loop").

Run: .venv/bin/python benchmarks/bench_speed_loop.py [--duration 80] [--graph]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from fliptail_control.analysis.steady_state import overshoot_pct, settle_time, whole_cycle_mean
from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_amplitude, design_at_stiffness
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import make_state, random_initial_state

ROOT = Path(__file__).resolve().parents[1]
WORLDS = [("mu_n", 0.5), ("mu_n", 0.7), ("mu_n", 1.3), ("mu_n", 1.5), ("mu_t", 0.0), ("mu_t", 3.0),
          ("kappa", 0.7), ("kappa", 1.3), ("m_o", 0.7), ("m_o", 1.3)]


def loop_for(body, d, target):
    return SpeedLoop.from_design(d, target)


def pct(x, target):
    return 100 * (x / target - 1)


def run_pair(plant, d, body, target, x0, duration, rate):
    """(speed off, speed on, settle periods, loop) for one case."""
    T = d.oscillation.period
    off = simulate(plant, d.law(), x0, duration, 1 / rate, 1 / rate)
    loop = loop_for(body, d, target)
    on = simulate(plant, d.law(), x0, duration, 1 / rate, 1 / rate, speed_loop=loop)
    Tf = loop.design.oscillation.period
    return (whole_cycle_mean(off.t, off.v, T, 10), whole_cycle_mean(on.t, on.v, Tf, 10),
            settle_time(on.t, on.v, target, Tf) / Tf, loop)


def offline(duration: float) -> None:
    print("| case | target m/s | loop off m/s (error) | loop on m/s (error) | settled after periods | κ_eff, α reached | target met |")
    print("|---|---|---|---|---|---|---|")
    body0 = FliptailParameters(mu_t=0.0)
    for alpha in (0.27, 0.53, 1.07, 1.6):
        d = design_at_stiffness(body0, 5.0, alpha)
        osc = d.oscillation
        target = osc.v_o
        x0 = make_state(osc.profile(0.0), np.real(1j * osc.omega * osc.z), target)  # on the designed orbit: the loop starts at 0
        off, on, settle, loop = run_pair(NonlinearFliptail(body0), d, body0, target, x0, duration, 200.0)
        ok = abs(pct(on, target)) < 0.5 and settle <= 20
        print(f"| nonlinear, Table II, α {alpha} | {target:.4f} | {off:.4f} ({pct(off, target):+.2f} %) | {on:.4f} "
              f"({pct(on, target):+.3f} %) | {settle:.1f} | {loop.design.kappa_eff:.2f}, {loop.design.alpha:.3f} | "
              f"{'yes' if ok else 'NO'} |", flush=True)
    base = FliptailParameters()
    d = design_amplitude(base, 0.3)
    x0 = random_initial_state(5, 0)
    for name, factor in WORLDS:
        world = replace(base, **{name: getattr(base, name) * factor})
        off, on, settle, loop = run_pair(BilinearPlant(world.model()), d, base, 0.3, x0, duration, 200.0)
        st = loop.state()
        ok = abs(pct(on, 0.3)) < 0.5 or bool(st["saturated"])
        note = f" (unreachable: {st['reachable_speed']:.4f})" if st["saturated"] and not st["on_target"] else ""
        print(f"| world {name} × {factor:g} | 0.3000 | {off:.4f} ({pct(off, 0.3):+.2f} %) | {on:.4f} ({pct(on, 0.3):+.3f} %){note} | "
              f"{settle:.1f} | {loop.design.kappa_eff:.2f}, {loop.design.alpha:.3f} | {'yes' if ok else 'NO'} |", flush=True)
    for rate in (200.0, 100.0):
        off, on, settle, loop = run_pair(BilinearPlant(base.model()), d, base, 0.3, x0, duration, rate)
        ok = abs(pct(on, 0.3)) < 0.1
        print(f"| zero-order hold {rate:g} Hz | 0.3000 | {off:.4f} ({pct(off, 0.3):+.2f} %) | {on:.4f} ({pct(on, 0.3):+.3f} %) | "
              f"{settle:.1f} | {loop.design.kappa_eff:.2f}, {loop.design.alpha:.3f} | {'yes' if ok else 'NO'} |", flush=True)
    loop = loop_for(base, d, 0.3)
    tr = simulate(BilinearPlant(base.model()), d.law(), x0, 150.0, 0.005, 0.005, speed_loop=loop, targets=[(50.0, 0.2), (100.0, 0.34)])
    print("\n| target step | settled after periods | overshoot of the gait-period mean % | final m/s | target met |")
    print("|---|---|---|---|---|")
    for t0, t1, target, previous in ((50.0, 100.0, 0.2, 0.3), (100.0, 150.0, 0.34, 0.2)):
        sel = (tr.t >= t0) & (tr.t <= t1)
        T = design_amplitude(base, target).oscillation.period
        settle = settle_time(tr.t[sel], tr.v[sel], target, T) / T
        over = overshoot_pct(tr.t[sel], tr.v[sel], target, previous, T)
        final = whole_cycle_mean(tr.t[sel], tr.v[sel], T, 10)
        print(f"| {previous:.2f} → {target:.2f} m/s at {t0:g} s | {settle:.1f} | {over:.2f} | {final:.4f} | "
              f"{'yes' if settle <= 20 and over <= 2 else 'NO'} |", flush=True)


def up(domain: int, *args: str) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "up", "--domain-id", str(domain), "--quiet", "--json", *args],
                       capture_output=True, text=True, timeout=3600, env=env, check=True)
    return json.loads(p.stdout)


def graph(domain: int) -> None:
    print("\nthrough the lockstep graph (fliptail up):")
    t0 = time.monotonic()
    rep = up(domain, "--world", str(ROOT / "config" / "world_mu_t_x3.yaml"), "--duration", "70")
    off = rep["average_speed_whole_cycles"]
    rep = up(domain, "--world", str(ROOT / "config" / "world_mu_t_x3.yaml"), "--duration", "70", "--speed-loop")
    on = rep["average_speed_whole_cycles"]
    print(f"  world μ_t × 3, target 0.3: loop off {off:.4f} m/s ({pct(off, 0.3):+.2f} %), loop on {on:.4f} m/s ({pct(on, 0.3):+.3f} %), "
          f"lockstep = offline: {rep['offline_whole_cycles'] == on} [{time.monotonic() - t0:.0f} s]", flush=True)
    body0 = FliptailParameters(mu_t=0.0)
    target = design_at_stiffness(body0, 5.0, 1.6).oscillation.v_o
    params = yaml.safe_load((ROOT / "config" / "fliptail.yaml").read_text())
    params["/**"]["ros__parameters"].update(mu_t=0.0, strategy="stiffness", alpha=1.6, target_speed=target)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "table_ii.yaml"
        path.write_text(yaml.safe_dump(params))
        t0 = time.monotonic()
        rep = up(domain, "--params", str(path), "--model", "nonlinear", "--speed-loop", "--duration", "60", "--no-offline")
    on = rep["average_speed_whole_cycles"]
    print(f"  nonlinear, Table II, α 1.6, target {target:.4f}: loop on {on:.4f} m/s ({pct(on, target):+.3f} %), κ_eff "
          f"{rep['speed_loop']['kappa_eff']:.2f} [{time.monotonic() - t0:.0f} s]", flush=True)
    t0 = time.monotonic()
    rep = up(domain, "--scenario", str(ROOT / "config" / "fig8.yaml"), "--control-rate", "100", "--speed-loop")
    for seg in rep["segments"]:
        avg, target = seg["average_speed_last_10_periods"], seg["target_speed"]
        print(f"  Fig. 8 with the loop, κ_eff {seg['kappa_eff']:g}: target {target:.4f}, average {avg:.4f} m/s ({pct(avg, target):+.3f} %)")
    print(f"  [{time.monotonic() - t0:.0f} s]")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=80.0, help="simulated s per offline case")
    ap.add_argument("--graph", action="store_true", help="also through the lockstep graph")
    ap.add_argument("--domain-id", type=int, default=177)
    a = ap.parse_args()
    t0 = time.monotonic()
    offline(a.duration)
    print(f"\noffline: {time.monotonic() - t0:.0f} s")
    if a.graph:
        graph(a.domain_id)


if __name__ == "__main__":
    main()
