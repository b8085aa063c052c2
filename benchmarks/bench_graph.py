"""Benchmark of the ROS graph (issue 3). Prints figures measured in one run.

1. Lockstep closed-loop steps per second against a bare rclpy two-process echo of the same
   messages (JointState + TwistStamped out, JointState back, RELIABLE, spun by rclpy's executor):
   ratio, target ≥ 0.8; for `fliptail up` (all nodes and the monitor) and for the simulator and
   controller alone. For reference, the same echo spun on the fast lane the nodes use
   (``ros_common.FastLane``): how much of the loop's speed is that technique's.
2. Realtime mode at the default rate for 60 s: p50/p99 state-to-command latency, share of late
   or missing commands.
3. The control period's effect on the limit cycle (offline loop = lockstep, bit for bit):
   average speed and amplitude error against the continuous-time design at 1 kHz, 200 Hz, 100 Hz.

Run: .venv/bin/python benchmarks/bench_graph.py [--lockstep-seconds 60] [--realtime-seconds 60]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

from fliptail_control.app.processes import stop_processes

ECHO = r"""
import sys, time, rclpy
from sensor_msgs.msg import JointState
from geometry_msgs.msg import TwistStamped
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros import spinning
role, count, lane = sys.argv[1], int(sys.argv[2]), sys.argv[3] == 'lane'
rclpy.init()
node = rclpy.create_node('echo_' + role)
topics = ('/bench/cmd',) if role == 'a' else ('/bench/vel', '/bench/state')
fast = spinning.FastLane(node, topics) if lane else None
spin_once = (lambda: fast.spin_once(1.0)) if lane else (lambda: rclpy.spin_once(node, timeout_sec=1.0))
if role == 'b':
    pub = node.create_publisher(JointState, '/bench/cmd', rc.STREAM_QOS)
    vel = {}
    def on_vel(m): vel[m.header.stamp.nanosec] = m
    def on_state(m):
        out = JointState(); out.header.stamp = m.header.stamp; out.name = m.name; out.effort = list(m.position)
        pub.publish(out)
    node.create_subscription(TwistStamped, '/bench/vel', on_vel, rc.STREAM_QOS)
    node.create_subscription(JointState, '/bench/state', on_state, rc.STREAM_QOS)
    try:
        fast.spin_until() if lane else rclpy.spin(node)
    except Exception:
        pass
else:
    ps = node.create_publisher(JointState, '/bench/state', rc.STREAM_QOS)
    pv = node.create_publisher(TwistStamped, '/bench/vel', rc.STREAM_QOS)
    answered = [-1]
    def on_cmd(m): answered[0] = max(answered[0], m.header.stamp.nanosec)
    node.create_subscription(JointState, '/bench/cmd', on_cmd, rc.STREAM_QOS)
    while ps.get_subscription_count() == 0 or node.count_publishers('/bench/cmd') == 0:
        spin_once()
    time.sleep(1.0)
    names = wire.joint_names(5)
    def send(k):
        v = TwistStamped(); v.header.stamp = rc.stamp_from_ns(k); pv.publish(v)
        s = JointState(); s.header.stamp = v.header.stamp; s.name = names; s.position = [0.1] * 5; s.velocity = [0.2] * 5
        s.effort = [0.0] * 5
        ps.publish(s)
    t0 = time.monotonic()
    for k in range(count):
        send(k)
        sent = time.monotonic()
        while answered[0] < k:
            spin_once()
            if time.monotonic() - sent > 1.0:  # sent before the reader matched: again (as the simulator re-sends)
                send(k)
                sent = time.monotonic()
    print(count / (time.monotonic() - t0))
"""


def env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def stop(p: subprocess.Popen) -> None:
    """SIGTERM, and SIGKILL if it has not gone within 10 s."""
    stop_processes([p], grace=10.0, signals=(signal.SIGTERM, signal.SIGKILL))


def echo_rate(count: int, domain: int, spin: str = "executor") -> float:
    """Round trips/s of the two-process echo; ``spin`` = executor (plain rclpy: the baseline) or lane (ros_common.FastLane)."""
    b = subprocess.Popen([sys.executable, "-c", ECHO, "b", "0", spin], env=env(domain), start_new_session=True)
    try:
        out = subprocess.run([sys.executable, "-c", ECHO, "a", str(count), spin], env=env(domain), capture_output=True, text=True,
                             timeout=600, check=True)
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        stop(b)


def closed_loop_rate(seconds: float, domain: int) -> float:
    """Steps/s of the simulator and controller alone (no designer, no monitor): the loop itself."""
    import re
    from pathlib import Path

    params = str(Path(__file__).resolve().parents[1] / "config" / "fliptail.yaml")
    ctl = subprocess.Popen([sys.executable, "-m", "fliptail_control.ros.controller_node", "--ros-args", "--params-file", params],
                           env=env(domain), stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        sim = subprocess.run([sys.executable, "-m", "fliptail_sim.ros.simulator_node", "--ros-args", "--params-file", params,
                              "-p", f"duration:={float(seconds)}"], env=env(domain), capture_output=True, text=True, timeout=1800,
                             check=True)
    finally:
        stop(ctl)
    return float(re.findall(r"\(([0-9.]+) steps/s", sim.stderr)[-1])


def up(domain: int, *args: str) -> dict:
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "up", "--domain-id", str(domain), "--quiet", "--json",
                        "--no-offline", *args], capture_output=True, text=True, timeout=1800, check=True)
    return json.loads(p.stdout)


def control_period_effect() -> list[tuple[str, float, float, float, float]]:
    from fliptail_control.analysis.steady_state import dominant_frequency, fit_harmonic, last_periods, mean_speed_from_position
    from fliptail_control.offline.closed_loop import simulate
    from fliptail_control.theory.design import design_amplitude
    from fliptail_sim import BilinearPlant, FliptailParameters
    from fliptail_sim.plant import random_initial_state

    d = design_amplitude(FliptailParameters(), 0.3)
    plant = BilinearPlant(d.model)
    osc = d.oscillation
    rows = []
    for label, period in (("continuous", None), ("1 kHz", 1e-3), ("200 Hz", 5e-3), ("100 Hz", 1e-2)):
        step = 1e-3 if period is None else min(period, 2.5e-3)
        tr = simulate(plant, d.law(), random_initial_state(5, 0), 60.0, period, step)
        w = last_periods(tr.t, osc.period, 10)
        om = dominant_frequency(tr.t[w], tr.theta[w, -1], osc.omega)
        fit = fit_harmonic(tr.t[w], tr.theta[w], om)
        amp = np.max(np.abs(fit.amplitudes / osc.amplitudes - 1)) * 100
        rows.append((label, mean_speed_from_position(tr.t, tr.x, w), amp, d.predicted_speed, 100 * (om / osc.omega - 1)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lockstep-seconds", type=float, default=60.0)
    ap.add_argument("--realtime-seconds", type=float, default=60.0)
    ap.add_argument("--domain-id", type=int, default=171)
    a = ap.parse_args()
    # each closed-loop figure against the mean of the echoes measured just before and just after it (the machine drifts)
    e1 = echo_rate(4000, a.domain_id + 1)
    lock = float(up(a.domain_id, "--duration", str(a.lockstep_seconds))["simulator"]["steps_per_second"])
    e2 = echo_rate(4000, a.domain_id + 1)
    alone = closed_loop_rate(a.lockstep_seconds, a.domain_id + 3)
    e3 = echo_rate(4000, a.domain_id + 1)
    lane = echo_rate(4000, a.domain_id + 1, "lane")
    e4 = echo_rate(4000, a.domain_id + 1)
    print(f"bare two-process echo of the same messages: {e1:.0f}, {e2:.0f}, {e3:.0f}, {e4:.0f} round trips/s (before, between, after)")
    print(f"lockstep closed loop, fliptail up (all nodes and the monitor): {lock:.0f} steps/s; ratio {2 * lock / (e1 + e2):.2f}"
          " (target ≥ 0.8)")
    print(f"lockstep closed loop, simulator + controller alone: {alone:.0f} steps/s; ratio {2 * alone / (e2 + e3):.2f}")
    print(f"for reference, the same echo spun on fliptail's fast lane (as the nodes are): {lane:.0f} round trips/s,"
          f" {2 * lane / (e3 + e4):.2f} × the plain one; fliptail up against it: {lock / lane:.2f}")
    t0 = time.monotonic()
    rt = up(a.domain_id + 2, "--mode", "realtime", "--duration", str(a.realtime_seconds))
    s = rt["simulator"]
    steps = max(1.0, float(s["steps"]))
    print(f"realtime at 200 Hz for {a.realtime_seconds:g} s (wall {time.monotonic() - t0:.0f} s): latency p50 {s['latency_p50_ms']} ms,"
          f" p99 {s['latency_p99_ms']} ms; late {100 * float(s['late']) / steps:.2f} %, missing {100 * float(s['missing']) / steps:.2f} %")
    print("control period against the continuous-time design (offline loop = lockstep):")
    for label, v, amp, target, dfreq in control_period_effect():
        print(f"  {label:>10}: average speed {v:.4f} m/s (design {target:.4f}, {100 * (v / target - 1):+.2f} %),"
              f" frequency {dfreq:+.2f} %, worst joint amplitude error {amp:.2f} % (fitted at the measured frequency)")


if __name__ == "__main__":
    main()
