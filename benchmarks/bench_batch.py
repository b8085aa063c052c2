"""Benchmark of the offline closed loop (issue 13), every figure measured in one run and printed as a ratio.

Single run (n = 5, 1 ms RK4 step, law (12) evaluated every step, 20 s simulated by default):

1. ``simulate(..., reference=True)``: the Python loop (``law.torque`` and ``plant.advance`` once per step), the
   baseline;
2. ``simulate``: the same loop on the compiled kernel (bit for bit the same numbers), bilinear and nonlinear body;
3. MuJoCo's step on the equivalent chain, when ``mujoco`` is installed (``pip install mujoco``; an optional
   benchmark dependency): the script builds the MJCF itself (a head on a slide joint, 5 hinged links with joint
   stiffness k_o = 2.5e-4 κ N·m/rad, motors on the hinges, MuJoCo's ellipsoid fluid model in water, RK4 at
   1 ms), and times ``mj_step`` in C (``nstep``) and with a Python control callback computing law (12) each step.

Batched (``simulate_batch``, bilinear body, worlds spread over μ_n, trajectories kept every 10 ms): body-steps per
second for N = 1, 10, 100, 1000 members (target ≥ 2 million per second on 2 cores), and with ``--full`` the issue's
case itself: 1,000 loops of 60 s at 1 kHz (target ≤ 30 s).

Run: .venv/bin/python benchmarks/bench_batch.py [--seconds 20] [--batch-seconds 5] [--sizes 1,10,100,1000] [--full]
"""

from __future__ import annotations

import argparse
import importlib

from timing import best_of

from fliptail_control.offline.batch import simulate_batch
from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.law import EntrainmentLaw
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import random_initial_state


def mjcf(p: FliptailParameters) -> str:
    """The fliptail as MuJoCo sees it: a head sliding along x, n capsule links of length 2 l_o and mass m_o hinged
    about z with stiffness k_o, a motor per hinge, water (density 1000, viscosity 1e-3) through the ellipsoid fluid
    model, no gravity (the swimmer moves in the horizontal plane), RK4 at 1 ms."""
    L = 2 * p.l_o
    links = ""
    for i in range(p.n):
        links += (f'<body name="link{i + 1}" pos="{0.0 if i == 0 else -L} 0 0">'
                  f'<joint name="j{i + 1}" type="hinge" axis="0 0 1" stiffness="{p.k_o}" damping="1e-5"/>'
                  f'<geom type="capsule" fromto="0 0 0 {-L} 0 0" size="0.005" mass="{p.m_o}" fluidshape="ellipsoid"/>')
    links += "</body>" * p.n
    motors = "".join(f'<motor joint="j{i + 1}" ctrllimited="true" ctrlrange="-0.5 0.5"/>' for i in range(p.n))
    return (f'<mujoco><option timestep="0.001" integrator="RK4" density="1000" viscosity="1e-3" gravity="0 0 0"/>'
            f'<worldbody><body name="head"><joint name="x_o" type="slide" axis="1 0 0"/>'
            f'<geom type="sphere" size="0.01" mass="{p.m_o}" fluidshape="ellipsoid"/>{links}</body></worldbody>'
            f'<actuator>{motors}</actuator></mujoco>')


def mujoco_us(p: FliptailParameters, law: EntrainmentLaw, steps: int) -> tuple[float, float] | None:
    """µs per MuJoCo RK4 step: in C (``mj_step`` with ``nstep``), and with law (12) computed in Python each step."""
    try:
        mujoco = importlib.import_module("mujoco")  # optional: the comparison is skipped without it
    except ImportError:
        return None
    model = mujoco.MjModel.from_xml_string(mjcf(p))
    data = mujoco.MjData(model)
    n = p.n
    data.qpos[1:] = random_initial_state(n, 0)[:n]

    def in_c() -> None:
        mujoco.mj_step(model, data, nstep=steps)

    def with_law() -> None:
        for _ in range(steps):
            data.ctrl[:] = law.torque(data.qpos[1:], data.qvel[1:], float(data.qvel[0]))
            mujoco.mj_step(model, data)

    return best_of(in_c) / steps * 1e6, best_of(with_law, 1) / steps * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per single run (default 20)")
    ap.add_argument("--batch-seconds", type=float, default=5.0, help="simulated seconds per batched run (default 5)")
    ap.add_argument("--sizes", default="1,10,100,1000", help="batch sizes, comma separated (default 1,10,100,1000)")
    ap.add_argument("--record-every", type=int, default=10, help="keep every k-th control instant (default 10: 10 ms)")
    ap.add_argument("--full", action="store_true", help="also run 1,000 loops of 60 s at 1 kHz and time them")
    a = ap.parse_args()
    p = FliptailParameters()
    d = design_amplitude(p, 0.3)
    law, x0 = d.law(), random_initial_state(5, 0)
    plant, nl_plant = BilinearPlant(d.model), NonlinearFliptail(d.body)
    steps = round(a.seconds / 1e-3)
    for pl in (plant, nl_plant):  # compile (or load the cache) outside the timing
        simulate(pl, law, x0, 1.0, 1e-3, 1e-3)
        simulate_batch([pl], [law], [x0], 1.0, 1e-3, 1e-3)
    base = best_of(lambda: simulate(plant, law, x0, a.seconds, 1e-3, 1e-3, reference=True), 1) / steps * 1e6
    fast = best_of(lambda: simulate(plant, law, x0, a.seconds, 1e-3, 1e-3)) / steps * 1e6
    nonlinear = best_of(lambda: simulate(nl_plant, law, x0, a.seconds, 1e-3, 1e-3)) / steps * 1e6
    mj = mujoco_us(p, law, steps)
    print(f"single closed loop, n = 5, law (12) every 1 ms RK4 step, {a.seconds:g} s simulated (µs per step):")
    print(f"  Python loop (reference=True)   {base:8.2f}   1.000 × baseline")
    print(f"  simulate, bilinear body        {fast:8.2f}   {fast / base:.3f} × baseline")
    print(f"  simulate, nonlinear body       {nonlinear:8.2f}   {nonlinear / base:.3f} × baseline   "
          f"{nonlinear / fast:.2f} × the bilinear (target ≤ 3)")
    if mj is None:
        print("  MuJoCo: not installed (pip install mujoco to compare)")
    else:
        mujoco = importlib.import_module("mujoco")
        c_step, py_step = mj
        print(f"  MuJoCo {mujoco.__version__} mj_step in C      {c_step:8.2f}   {c_step / base:.3f} × baseline   "
              f"simulate bilinear = {fast / c_step:.3f} × MuJoCo's, nonlinear = {nonlinear / c_step:.3f} ×")
        print(f"  MuJoCo + Python law each step  {py_step:8.2f}   {py_step / base:.3f} × baseline")
    bsteps = round(a.batch_seconds / 1e-3)
    print(f"batched closed loops, bilinear body, {a.batch_seconds:g} s each at 1 kHz, kept every {a.record_every} ms "
          f"(body-steps per second):")

    def batch(size: int, seconds: float) -> float:
        worlds = [BilinearPlant(FliptailParameters(mu_n=0.5 * (0.5 + k / size)).model()) for k in range(size)]
        x0s = [random_initial_state(5, k) for k in range(size)]
        return best_of(lambda: simulate_batch(worlds, [law] * size, x0s, seconds, 1e-3, 1e-3,
                                              record_every=a.record_every), 1)

    single_rate = None
    for size in (int(s) for s in a.sizes.split(",")):
        rate = size * bsteps / batch(size, a.batch_seconds)
        single_rate = single_rate or rate
        print(f"  N = {size:5d}   {rate / 1e6:6.2f} million/s   {rate / single_rate:5.2f} × the first N   "
              f"{rate * fast / 1e6:5.2f} × one simulate   (target ≥ 2 million/s)")
    if a.full:
        wall = batch(1000, 60.0)
        print(f"  1,000 loops × 60 s at 1 kHz: {wall:.1f} s, {1000 * 60000 / wall / 1e6:.2f} million/s (target ≤ 30 s)")
    else:
        print(f"  1,000 loops × 60 s at 1 kHz at the last rate: {1000 * 60000 / rate:.1f} s (target ≤ 30 s; --full runs it)")

if __name__ == "__main__":
    main()
