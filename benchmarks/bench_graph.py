"""Benchmark of the ROS graph. Prints figures measured in one run.

1. Spinners: lockstep closed-loop steps per second with each spinner the nodes can use
   (``spinner`` parameter: rclpy's EventsExecutor, rclpy's SingleThreadedExecutor), for the simulator
   and controller alone and for `fliptail up` (all nodes
   and the monitor), each against the mean of a bare rclpy two-process echo of the same messages
   (JointState + TwistStamped out, JointState back, RELIABLE, spun by ``rclpy.spin_once``) measured
   just before and just after it (the machine drifts). Target for `fliptail up`: ≥ 0.9.
2. Realtime at 200 Hz (60 s), 500 Hz and 1 kHz (20 s each): `fliptail up --mode realtime` beside a bare rclpy timer
   echo at the same rate in the same run (a timer on rclpy's SingleThreadedExecutor publishes the same JointState
   and TwistStamped objects, a second process answers each state with a JointState, as the controller does). For
   each: the share of steps without a command (the echo's: ticks whose state was not answered within one period),
   p50/p99 state-to-command latency, and the rate kept. Targets: share ≤ the echo's, p99 ≤ 1.2 × the echo's, the
   rate ≥ 99.5 %. Each row also says how much of the machine's CPU the hypervisor gave to other guests meanwhile
   (steal, /proc/stat): a realtime figure of a contended hour is not one of a quiet hour. With ``--thread-priority N``
   (default 20; 0: not; left out where the system refuses SCHED_FIFO) each rate is run again with both processes of
   the echo and `up`'s simulator and controller under SCHED_FIFO at N (as a robot runs its control loop), each
   against the echo at the same priority.
3. The control period's effect on the limit cycle (offline loop = lockstep, bit for bit):
   average speed and amplitude error against the continuous-time design at 1 kHz, 200 Hz, 100 Hz.
5. The MuJoCo world (issue 19): lockstep `fliptail up` steps/s on ``model=mujoco`` (rft, ellipsoid, and ellipsoid with
   the planar head, which simulates both chains) against the same run on the bilinear world, interleaved,
   ``--repeats`` pairs. Target ≥ 0.9 × bilinear.
4. Flood containment (issue 10): the lockstep loop's steps/s in the 2 s before and the 2 s during 10,000 NaN
   torque commands published from another process (serialized beforehand), per round. Target: ≥ 0.8.

Run: .venv/bin/python benchmarks/bench_graph.py [--lockstep-seconds 30] [--repeats 2] [--realtime-seconds 60]
     [--flood-rounds 3] [--thread-priority 20] [--only lockstep|realtime|period|mujoco|flood]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml
from timing import Steal

from fliptail_control.app.processes import node_command, stop_processes
from fliptail_sim.ros.spinning import SPINNERS

PARAMS = Path(__file__).resolve().parents[1] / "config" / "fliptail.yaml"

ECHO = r"""
import sys, time, rclpy
from sensor_msgs.msg import JointState
from geometry_msgs.msg import TwistStamped
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
role, count = sys.argv[1], int(sys.argv[2])
rclpy.init()
node = rclpy.create_node('echo_' + role)
spin_once = lambda: rclpy.spin_once(node, timeout_sec=1.0)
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
        rclpy.spin(node)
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


TIMER_ECHO = r"""
import sys, time, rclpy
import numpy as np
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from geometry_msgs.msg import TwistStamped
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
rate, seconds = float(sys.argv[1]), float(sys.argv[2])
rclpy.init()
node = rclpy.create_node('timer_echo_a')
ex = SingleThreadedExecutor(); ex.add_node(node)
ps = node.create_publisher(JointState, '/bench/state', rc.STREAM_QOS)
pv = node.create_publisher(TwistStamped, '/bench/vel', rc.STREAM_QOS)
sent, answered, latency = {}, set(), []
def on_cmd(m):
    k = m.header.stamp.nanosec
    if k in sent and k not in answered:
        answered.add(k); latency.append(time.monotonic() - sent[k])
node.create_subscription(JointState, '/bench/cmd', on_cmd, rc.STREAM_QOS)
while ps.get_subscription_count() == 0 or node.count_publishers('/bench/cmd') == 0:
    ex.spin_once(timeout_sec=0.05)
end = time.monotonic() + 1.0
while time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
names = wire.joint_names(5)
st = {'k': 0, 'late': 0}
def tick():
    k = st['k']
    if k > 0 and k - 1 not in answered:
        st['late'] += 1  # the previous state was not answered within its period
    v = TwistStamped(); v.header.stamp = rc.stamp_from_ns(k); pv.publish(v)
    s = JointState(); s.header.stamp = v.header.stamp; s.name = names; s.position = [0.1] * 5; s.velocity = [0.2] * 5
    s.effort = [0.0] * 5
    ps.publish(s)
    sent[k] = time.monotonic()
    st['k'] = k + 1
t0 = time.monotonic()
node.create_timer(1.0 / rate, tick)
while time.monotonic() - t0 < seconds:
    ex.spin_once(timeout_sec=0.1)
ticks = st['k']
lat = np.array(latency) * 1e3
print(ticks / (time.monotonic() - t0), st['late'] / max(1, ticks - 1), np.percentile(lat, 50), np.percentile(lat, 99))
"""


FLOOD = r"""
import math, sys, threading, time, rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
rounds = int(sys.argv[1])
rclpy.init()
node = rclpy.create_node('flood')
seen = []
node.create_subscription(DiagnosticStatus, wire.SIM_STATUS,
                         lambda m: seen.append((time.monotonic(), wire.decode_values(m.values)['steps'])), rc.LATCHED_QOS)
pub = node.create_publisher(JointState, wire.TORQUE_COMMAND, rc.STREAM_QOS)
from rclpy.executors import SingleThreadedExecutor
ex = SingleThreadedExecutor(); ex.add_node(node); done = threading.Event()
def spin():
    while not done.is_set():
        ex.spin_once(timeout_sec=0.05)
spinner = threading.Thread(target=spin); spinner.start()
while len(seen) < 3 or pub.get_subscription_count() == 0:
    time.sleep(0.05)
time.sleep(3.0)
def rate(t0, t1):  # steps/s between the first status at or after t0 and the last at or before t1
    w = [x for x in seen if t0 <= x[0] <= t1]
    return (w[-1][1] - w[0][1]) / (w[-1][0] - w[0][0])
msg = JointState(); msg.effort = [math.nan] * 5
burst = []
for k in range(10_000):
    msg.header.stamp = rc.stamp_from_ns(k)
    burst.append(serialize_message(msg))
for r in range(rounds):
    t0 = time.monotonic(); time.sleep(2.0); t1 = time.monotonic()
    for k, raw in enumerate(burst):  # 10,000 in 2 s
        pub.publish(raw)
        if k % 500 == 499:
            time.sleep(max(0.0, t1 + 0.1 * (k + 1) / 500 - time.monotonic()))
    t2 = time.monotonic()
    print(rate(t0, t1), rate(t1, t2), t2 - t1, flush=True)
    time.sleep(1.0)
done.set(); spinner.join(); ex.shutdown(); node.destroy_node(); rclpy.shutdown()
"""


def env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def stop(p: subprocess.Popen) -> None:
    """SIGTERM, and SIGKILL if it has not gone within 10 s."""
    stop_processes([p], grace=10.0, signals=(signal.SIGTERM, signal.SIGKILL))


def echo_rate(count: int, domain: int) -> float:
    """Round trips/s of the bare two-process echo (plain ``rclpy.spin_once``): the baseline."""
    b = subprocess.Popen([sys.executable, "-c", ECHO, "b", "0"], env=env(domain), start_new_session=True)
    try:
        out = subprocess.run([sys.executable, "-c", ECHO, "a", str(count)], env=env(domain), capture_output=True, text=True,
                             timeout=600, check=True)
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        stop(b)


def fifo(priority: int) -> Callable[[], None] | None:
    """A ``preexec_fn`` that puts the child (and every thread it starts) under SCHED_FIFO at ``priority`` (0: none)."""
    if not priority:
        return None
    return lambda: os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))


def fifo_permitted(priority: int) -> bool:
    """Whether a child process here may take SCHED_FIFO at ``priority``."""
    probe = f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({priority}))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def timer_echo(rate: float, seconds: float, domain: int, priority: int = 0) -> dict[str, float]:
    """The bare rclpy timer echo at ``rate`` for ``seconds``: ticks/s, late share, latency p50/p99 (ms); both processes
    under SCHED_FIFO at ``priority`` (0: the default scheduler)."""
    b = subprocess.Popen([sys.executable, "-c", ECHO, "b", "0"], env=env(domain), start_new_session=True,
                         preexec_fn=fifo(priority))
    try:
        out = subprocess.run([sys.executable, "-c", TIMER_ECHO, str(rate), str(seconds)], env=env(domain),
                             capture_output=True, text=True, timeout=600, check=True, preexec_fn=fifo(priority))
    finally:
        stop(b)
    rate_s, late, p50, p99 = (float(x) for x in out.stdout.split())
    return {"rate": rate_s / rate, "missing": late, "p50": p50, "p99": p99}


def realtime_table(seconds_200: float, domain: int, priority: int = 0) -> None:
    """Realtime `fliptail up` at 200 Hz, 500 Hz and 1 kHz, each beside the timer echo at its rate, in this run; with
    ``priority``, then both again with the echo's two processes and `up`'s control pair (``--thread-priority``) under
    SCHED_FIFO at it."""
    print("\nrealtime, each beside a bare rclpy timer echo at the same rate run just before it (targets: missing ≤ the "
          "echo's late share, p99 ≤ 1.2 × the echo's, rate ≥ 99.5 %):", flush=True)
    print("| rate | scheduler | run | s | steps without a command | p50 ms | p99 ms | rate kept | CPU stolen | targets |\n"
          "|---|---|---|---|---|---|---|---|---|---|")
    if priority and not fifo_permitted(priority):
        print(f"(SCHED_FIFO at {priority} is refused on this system, so the rows under it are left out: see the README, "
              f"\"the control pair at a robot's priority\")", flush=True)
        priority = 0
    steal = Steal()
    for rate, seconds in ((200.0, seconds_200), (500.0, 20.0), (1000.0, 20.0)):
        for prio in (0, priority) if priority else (0,):
            sched = f"FIFO {prio}" if prio else "default"
            steal.start()
            echo = timer_echo(rate, seconds, domain + 1, prio)
            echo_stolen = steal.share()
            steal.start()
            s = up(domain, "--mode", "realtime", "--control-rate", f"{rate:g}", "--duration", f"{seconds:g}",
                   *(("--thread-priority", str(prio)) if prio else ()))["simulator"]
            stolen = steal.share()
            miss, p99, kept = float(s["missing_share"]), float(s["latency_p99_ms"]), float(s["rate_fraction"])
            met = [miss <= echo["missing"], p99 <= 1.2 * echo["p99"], kept >= 0.995]
            print(f"| {rate:g} Hz | {sched} | timer echo | {seconds:g} | {100 * echo['missing']:.2f} % (late) | "
                  f"{echo['p50']:.3f} | {echo['p99']:.3f} | {100 * echo['rate']:.2f} % | {100 * echo_stolen:.1f} % | |")
            print(f"| {rate:g} Hz | {sched} | fliptail up | {seconds:g} | {100 * miss:.2f} % ({int(s['skipped'])} skipped) | "
                  f"{float(s['latency_p50_ms']):.3f} | {p99:.3f} | {100 * kept:.2f} % | {100 * stolen:.1f} % | "
                  f"{'/'.join('met' if m else 'NOT met' for m in met)} |", flush=True)


def params_with_spinner(spinner: str, folder: Path) -> Path:
    """config/fliptail.yaml with ``spinner`` set for every node."""
    data = yaml.safe_load(PARAMS.read_text())
    data["/**"]["ros__parameters"]["spinner"] = spinner
    path = folder / f"fliptail.{spinner}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def closed_loop_rate(seconds: float, domain: int, params: Path) -> float:
    """Steps/s of the simulator and controller alone (no designer, no monitor): the loop itself."""
    ctl = subprocess.Popen(node_command("fliptail_control.ros.controller_node", ["--params-file", str(params)]),
                           env=env(domain), stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        sim = subprocess.run(node_command("fliptail_sim.ros.simulator_node", ["--params-file", str(params),
                                                                              "-p", f"duration:={float(seconds)}"]),
                             env=env(domain), capture_output=True, text=True, timeout=1800, check=True)
    finally:
        stop(ctl)
    return float(re.findall(r"\(([0-9.]+) steps/s", sim.stderr)[-1])


def up(domain: int, *args: str) -> dict:
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "up", "--domain-id", str(domain), "--quiet", "--json",
                        "--no-offline", *args], capture_output=True, text=True, timeout=1800, check=True)
    return json.loads(p.stdout)


def spinner_table(seconds: float, repeats: int, domain: int) -> list[tuple[str, str, float, float]]:
    """(spinner, what, steps/s, ratio to the echo around it) for every spinner, ``repeats`` times, interleaved."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        files = {sp: params_with_spinner(sp, Path(tmp)) for sp in SPINNERS}
        echo = echo_rate(4000, domain + 1)
        for _ in range(repeats):
            for sp in SPINNERS:
                alone = closed_loop_rate(seconds, domain + 2, files[sp])
                after = echo_rate(4000, domain + 1)
                rows.append((sp, "simulator + controller", alone, 2 * alone / (echo + after)))
                echo = after
                rate = float(up(domain + 3, "--duration", str(seconds), "--params", str(files[sp]))["simulator"]["steps_per_second"])
                after = echo_rate(4000, domain + 1)
                rows.append((sp, "fliptail up", rate, 2 * rate / (echo + after)))
                echo = after
                print(f"  {sp:>16}: alone {alone:.0f} steps/s ({rows[-2][3]:.2f} × echo), up {rate:.0f} steps/s "
                      f"({rows[-1][3]:.2f} × echo)", flush=True)
    return rows


def control_period_effect() -> list[tuple[str, float, float, float, float]]:
    from fliptail_control.analysis.steady_state import mean_speed_from_position, steady_profile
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
        prof = steady_profile(tr.t, tr.theta, osc.omega, 10, osc.amplitudes, osc.phases)
        assert prof.amplitude_error_pct is not None
        amp = float(np.max(np.abs(prof.amplitude_error_pct)))
        rows.append((label, mean_speed_from_position(tr.t, tr.x, prof.window), amp, d.predicted_speed,
                     100 * (prof.omega / osc.omega - 1)))
    return rows


def flood_rounds(rounds: int, domain: int) -> list[tuple[float, float, float]]:
    """(calm steps/s, flooded steps/s, flood seconds) per round, simulator and controller alone, lockstep."""
    args = ["--params-file", str(PARAMS)]
    ctl = subprocess.Popen(node_command("fliptail_control.ros.controller_node", args), env=env(domain),
                           stderr=subprocess.DEVNULL, start_new_session=True)
    sim = subprocess.Popen(node_command("fliptail_sim.ros.simulator_node", [*args, "-p", "duration:=0.0", "-p",
                                                                            "status_period:=0.1"]),
                           env=env(domain), stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        out = subprocess.run([sys.executable, "-c", FLOOD, str(rounds)], env=env(domain), capture_output=True, text=True,
                             timeout=600, check=True)
    finally:
        stop(sim)
        stop(ctl)
    return [(float(a), float(b), float(c)) for a, b, c in (line.split() for line in out.stdout.strip().splitlines())]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--lockstep-seconds", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--realtime-seconds", type=float, default=60.0)
    ap.add_argument("--domain-id", type=int, default=171)
    ap.add_argument("--flood-rounds", type=int, default=3)
    ap.add_argument("--thread-priority", type=int, default=20, metavar="N",
                    help="realtime: run every rate again with the echo and up's control pair under SCHED_FIFO at N "
                         "(default 20; 0: not; skipped, with a line that says so, where the system refuses it)")
    ap.add_argument("--only", choices=["lockstep", "realtime", "period", "mujoco", "flood"], help="run only this part")
    a = ap.parse_args()
    if a.only in (None, "lockstep"):
        lockstep_table(a)
    if a.only in (None, "realtime"):
        realtime_table(a.realtime_seconds, a.domain_id + 4, a.thread_priority)
    if a.only in (None, "period"):
        period_table()
    if a.only in (None, "mujoco"):
        mujoco_table(a.lockstep_seconds, a.repeats, a.domain_id + 10)
    if a.only in (None, "flood"):
        flood_table(a.flood_rounds, a.domain_id + 8)


def flood_table(count: int, domain: int) -> None:
    print(f"\nflood: 10,000 NaN torque commands in 2 s from another process, {count} rounds (target ≥ 0.8):")
    rounds = flood_rounds(count, domain)
    for calm, flooded, secs in rounds:
        print(f"  calm {calm:.0f} steps/s, flooded {flooded:.0f} steps/s over {secs:.2f} s: {flooded / calm:.2f} × calm")
    ratios = sorted(f / c for c, f, _ in rounds)
    print(f"  all rounds: {sum(f for _, f, _ in rounds) / sum(c for c, _, _ in rounds):.2f} × calm (flooded steps over calm "
          f"steps), median round {ratios[len(ratios) // 2]:.2f}, worst {ratios[0]:.2f}")


def mujoco_table(seconds: float, repeats: int, domain: int) -> None:
    """Lockstep `up` on the MuJoCo worlds beside the same run on the bilinear world, interleaved."""
    print(f"MuJoCo world, lockstep up {seconds:g} s per run, each beside a bilinear run (target ≥ 0.9):", flush=True)
    worlds = ("model=mujoco", "model=mujoco,fluid=ellipsoid", "model=mujoco,fluid=ellipsoid,head=planar")
    pairs: dict[str, list[tuple[float, float]]] = {w: [] for w in worlds}
    def rate(*world: str) -> float:
        return float(up(domain, "--duration", str(seconds), *world)["simulator"]["steps_per_second"])

    for k in range(repeats):
        for w in worlds:
            if k % 2 == 0:  # alternate which run of a pair goes first: the machine's drift cancels over two pairs
                base, mj = rate(), rate("--world", w)
            else:
                mj, base = rate("--world", w), rate()
            pairs[w].append((mj, base))
            print(f"  {w}: {mj:.0f} steps/s, bilinear {base:.0f} steps/s: {mj / base:.2f} × bilinear", flush=True)
    for w, p in pairs.items():
        r = sorted(a / b for a, b in p)
        print(f"  {w}: {sum(a for a, _ in p) / sum(b for _, b in p):.2f} × bilinear pooled over {len(p)} pairs "
              f"(median pair {statistics.median(r):.2f}, pairs {r[0]:.2f} to {r[-1]:.2f})")


def lockstep_table(a: argparse.Namespace) -> None:
    print(f"spinners, lockstep {a.lockstep_seconds:g} s per run, each against the bare echo around it (target for "
          "fliptail up ≥ 0.95):", flush=True)
    rows = spinner_table(a.lockstep_seconds, a.repeats, a.domain_id)
    print("\n| spinner | what | steps/s (runs) | × bare echo (runs) |\n|---|---|---|---|")
    for sp in SPINNERS:
        for what in ("simulator + controller", "fliptail up"):
            sel = [r for r in rows if r[0] == sp and r[1] == what]
            print(f"| {sp} | {what} | {', '.join(f'{r[2]:.0f}' for r in sel)} | {', '.join(f'{r[3]:.2f}' for r in sel)} |")


def period_table() -> None:
    print("\ncontrol period against the continuous-time design (offline loop = lockstep):")
    for label, v, amp, target, dfreq in control_period_effect():
        print(f"  {label:>10}: average speed {v:.4f} m/s (design {target:.4f}, {100 * (v / target - 1):+.2f} %),"
              f" frequency {dfreq:+.2f} %, worst joint amplitude error {amp:.2f} % (fitted at the measured frequency)")


if __name__ == "__main__":
    main()
