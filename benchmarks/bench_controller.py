"""The controller's cost per command (issue 21, item 2): its callbacks alone, in-process, with a reader of the commands
matched in another process (so each publish is a real DDS write over shared memory).

For n = 5 (the default body) it feeds pre-serialized head velocities and joint states straight to the node's two
callbacks (``ControllerNode._on_velocity`` and ``_on_state``, what the executor calls with a raw message) and prints
the thread CPU per answered command, p50 and p99, split into its parts:

* ``node callbacks``: the node's own path, state bytes in, signed command bytes published (fliptail_sim.cdr);
* ``law (12) alone``: ``EntrainmentLaw.torque``;
* ``rclpy messages``: the same work with rclpy's message objects (``deserialize_message`` of both halves, the law, a
  JointState built and published typed, signed the same way), as the node did before it read and wrote CDR.

Then the same under load: two busy processes, one per core, beside it. Target: ≤ 100 µs at p99 under load.

Run: .venv/bin/python benchmarks/bench_controller.py [--commands 20000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

READER = r"""
import rclpy, time
from sensor_msgs.msg import JointState
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
rclpy.init()
node = rclpy.create_node('bench_command_reader')
node.create_subscription(JointState, wire.TORQUE_COMMAND, lambda m: None, rc.STREAM_QOS, raw=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""


def percentiles(ns: list[int]) -> tuple[float, float]:
    a = np.array(ns, dtype=float) * 1e-3
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def measure(count: int) -> dict[str, tuple[float, float]]:
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from fliptail_control.ros.controller_node import ControllerNode
    from fliptail_sim import cdr, wire
    from fliptail_sim.ros import plumbing as rc

    node = ControllerNode()
    try:
        while node.pub.get_subscription_count() == 0:
            rclpy.spin_once(node, timeout_sec=0.05)
        n = node.law.n
        names = wire.joint_names(n)
        rng = np.random.default_rng(1)
        period = 5_000_000
        states = [cdr.JointStateWriter(names).serialize(k * period, rng.normal(0, 0.5, n), rng.normal(0, 2, n), np.zeros(n))
                  for k in range(count)]
        vels = [cdr.TwistWriter(wire.WORLD_FRAME).serialize(k * period, 0.3) for k in range(count)]
        out: dict[str, tuple[float, float]] = {}

        before, cpu = node.counts["answered"], []
        for v, s in zip(vels, states, strict=True):
            node._on_velocity(v)
            node._on_state(s)
            cpu.append(node.command_cpu_ns[-1])
        assert node.counts["answered"] - before == count, "every state answered"
        out["node callbacks"] = percentiles(cpu)

        law, parsed = node.law, [cdr.parse_joint_state(s) for s in states]
        cost = []
        for m in parsed:
            th, dth = np.asarray(m.position), np.asarray(m.velocity)
            t0 = time.thread_time_ns()
            law.torque(th, dth, 0.3, m.stamp_ns * 1e-9)
            cost.append(time.thread_time_ns() - t0)
        out["law (12) alone"] = percentiles(cost)

        key = node.command_key or os.urandom(16)
        cost = []
        for v, s in zip(vels, states, strict=True):
            t0 = time.thread_time_ns()
            vm, sm = deserialize_message(v, TwistStamped), deserialize_message(s, JointState)
            ns = wire.ns_from_stamp(sm.header.stamp)
            tau = law.torque(np.asarray(sm.position), np.asarray(sm.velocity), vm.twist.linear.x, ns * 1e-9)
            cmd = JointState()
            cmd.header.stamp = sm.header.stamp
            cmd.name = names
            cmd.effort = effort = tau.tolist()
            cmd.header.frame_id = wire.sign_command(key, ns, effort)
            node.pub.publish(cmd)
            cost.append(time.thread_time_ns() - t0)
        out["rclpy messages"] = percentiles(cost)
        _ = rc  # the plumbing module is the node's: imported here so its import is not in the first measurement
        return out
    finally:
        node.destroy_node()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--commands", type=int, default=20000)
    ap.add_argument("--domain-id", type=int, default=175)
    a = ap.parse_args()
    os.environ.update(ROS_DOMAIN_ID=str(a.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    import rclpy

    reader = subprocess.Popen([sys.executable, "-c", READER], start_new_session=True)
    hogs: list[subprocess.Popen] = []
    rclpy.init()
    try:
        rows = {"alone": measure(a.commands)}
        hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)]
        time.sleep(0.5)
        rows["under load"] = measure(a.commands)
    finally:
        for p in hogs:
            p.kill()
        reader.terminate()
        reader.wait(10)
        rclpy.try_shutdown()
    print(f"controller CPU per command, n = 5, {a.commands} commands (thread CPU, µs; target ≤ 100 at p99 under load)")
    print("| path | alone p50 | alone p99 | under load p50 | under load p99 |\n|---|---|---|---|---|")
    for what in rows["alone"]:
        (a50, a99), (l50, l99) = rows["alone"][what], rows["under load"][what]
        print(f"| {what} | {a50:.1f} | {a99:.1f} | {l50:.1f} | {l99:.1f} |")


if __name__ == "__main__":
    main()
