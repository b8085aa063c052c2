"""The recorder as a process: round trip, SIGTERM and SIGKILL mid-run, a recorded lockstep run."""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from fliptail_sim import wire

pytestmark = pytest.mark.graph
TS = get_typestore(Stores.ROS2_JAZZY)

#: A test publisher's start: a node publishing /test/js, a second after its first reader matched (``profile``: with
#: the stack's Fast DDS timing).
MATCHED = """
import sys, time, rclpy, numpy as np
from sensor_msgs.msg import JointState
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros.running import use_fastdds_profile
if 'profile' in sys.argv:
    use_fastdds_profile()
rclpy.init()
n = rclpy.create_node('test_publisher')
pub = n.create_publisher(JointState, '/test/js', rc.STREAM_QOS)
while pub.get_subscription_count() == 0:
    rclpy.spin_once(n, timeout_sec=0.05)
time.sleep(1.0)
"""

PUBLISHER = MATCHED + """
count, rate = int(sys.argv[1]), float(sys.argv[2])
print('publishing', flush=True)
rng = np.random.default_rng(11)
for k in range(count):
    m = JointState()
    m.header.frame_id = str(k)
    m.header.stamp = rc.stamp_from_ns(time.time_ns())
    m.name = ['a', 'b']
    m.position = rng.normal(size=2).tolist()
    pub.publish(m)
    time.sleep(1.0 / rate)
pub.wait_for_all_acked()
print('published', count, flush=True)
time.sleep(float(sys.argv[3]) if len(sys.argv) > 3 else 0.0)
"""


def _read(path):
    with Reader(path) as r:
        return [TS.deserialize_cdr(raw, c.msgtype) for c, _, raw in r.messages()]


def _record(procs, bag, storage="mcap"):
    return procs.start("rec", [sys.executable, "-m", "fliptail_control.cli", "record", str(bag), "--topics", "/test/js",
                               "--storage", storage, "--clock", "wall"])


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorded_messages_read_back_intact(procs, tmp_path, storage):
    bag = tmp_path / "bag"
    rec = _record(procs, bag, storage)
    pub = procs.start("pub", [sys.executable, "-c", PUBLISHER, "400", "200"])
    assert pub.wait(timeout=120) == 0, pub.stderr.read()
    time.sleep(1.0)
    rec.send_signal(signal.SIGINT)
    assert rec.wait(timeout=30) == 0, rec.stderr.read()
    msgs = _read(bag)
    rng = np.random.default_rng(11)
    assert len(msgs) == 400
    for k, m in enumerate(msgs):  # order and content exactly as published
        assert m.header.frame_id == str(k)
        assert list(m.name) == ["a", "b"]
        np.testing.assert_array_equal(m.position, rng.normal(size=2))


# with the stack's writers' heartbeat ("profile"): a reader that missed samples asks for them within 50 ms
BURST = MATCHED + """
count = int(sys.argv[1])
print('ready', flush=True)
sys.stdin.readline()
for k in range(count):
    m = JointState()
    m.header.frame_id = str(k)
    m.name = ['a']
    m.position = [float(k)]
    pub.publish(m)
print('sent', flush=True)
pub.wait_for_all_acked()
time.sleep(30.0)
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stopped_recorder_first_writes_what_had_arrived(procs, tmp_path, sig):
    """What the recorder's subscription holds but its Python side has not written yet is in the bag after Ctrl-C or
    SIGTERM (a CI run on a loaded machine lost the last 0.94 s of a 25 s lockstep run so: the simulator's states were
    acknowledged, the recorder was stopped before it wrote them). A backlog made on purpose: the recorder is frozen
    (SIGSTOP) while a burst is sent, and the stop comes the moment it resumes."""
    import subprocess

    bag = tmp_path / "bag"
    rec = _record(procs, bag)
    count = 1500
    pub = procs.start("pub", [sys.executable, "-c", BURST, str(count), "profile"], stdin=subprocess.PIPE)
    assert pub.stdout.readline().strip() == "ready", pub.stderr.read()
    rec.send_signal(signal.SIGSTOP)
    try:
        pub.stdin.write("go\n")
        pub.stdin.flush()
        assert pub.stdout.readline().strip() == "sent", pub.stderr.read()
    finally:
        rec.send_signal(signal.SIGCONT)
    rec.send_signal(sig)
    assert rec.wait(timeout=30) == 0, rec.stderr.read()
    pub.kill()
    seq = [int(m.header.frame_id) for m in _read(bag)]
    assert seq == list(range(count))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_killed_recorder_leaves_a_readable_bag(procs, tmp_path, sig):
    bag = tmp_path / "bag"
    rec = _record(procs, bag)
    pub = procs.start("pub", [sys.executable, "-c", PUBLISHER, "1500", "100"])
    # from the first message on (on a loaded machine the two interpreters' start and discovery took 6 s): 3 s of it
    assert pub.stdout.readline().strip() == "publishing", pub.stderr.read()
    time.sleep(3.0)
    killed_at = time.time()
    rec.send_signal(sig)
    rec.wait(timeout=30)
    msgs = _read(bag)  # readable
    seq = [int(m.header.frame_id) for m in msgs]
    assert seq == list(range(len(seq)))  # a gap-free prefix of what was published
    last = msgs[-1].header.stamp.sec + msgs[-1].header.stamp.nanosec * 1e-9
    if sig == signal.SIGTERM:
        assert killed_at - last < 0.5  # closed properly: everything up to the signal
    else:
        assert killed_at - last < 2.5  # everything up to the last closed 1 s split
    assert len(seq) > 100
    pub.kill()


def _recorded(d: Path) -> list[str]:
    return ["--duration", "25", "--no-offline", "--record", str(d / "run"), "--identify"]


@pytest.mark.up_run(_recorded, wall=26)
def test_recorded_lockstep_run_agrees_with_offline(up_run):
    from fliptail_control.offline.closed_loop import simulate
    from fliptail_control.runs.run_analysis import analyze, load_run
    from fliptail_control.theory.design import design_amplitude
    from fliptail_sim import BilinearPlant, FliptailParameters
    from fliptail_sim.geometry import chain_points
    from fliptail_sim.plant import random_initial_state

    bag = up_run.directory / "run"
    rep_up = up_run.report
    run = load_run(bag)
    # nothing lost (a re-sent initial state may be answered twice: count stamps)
    assert run.t.size == 5001 and run.tv.size == 5001 and np.unique(run.cmd_stamp).size == 5001
    # no step without its answer (the zero-torque fallback would part the run from the offline loop)
    assert rep_up["simulator"]["missing"] == 0 and rep_up["simulator"]["timeouts"] == 0, rep_up["simulator"]
    (rep,) = analyze(run)
    d = design_amplitude(FliptailParameters(), 0.3)
    tr = simulate(BilinearPlant(d.model), d.law(), random_initial_state(5, 0), 25.0, 5e-3, 5e-3)
    np.testing.assert_array_equal(run.theta, tr.theta)  # the same numbers, bit for bit
    # energy (issue 20, item 1): analyze from the bag and up's report from its monitor give the offline run's work
    # (the same held torques and angles); the distance is the bag's trapezoid of v at 5 ms, within 1e-4
    from fliptail_control.analysis.energy import body_energy

    ref = body_energy(FliptailParameters(), tr.t, tr.theta, tr.tau, tr.x, d.oscillation.period)
    for e in (rep.energy, rep_up["energy"]):
        assert e is not None
        assert e["work_per_period_j"] == pytest.approx(ref.work_per_period_j, rel=1e-9)
        assert e["positive_work_per_period_j"] == pytest.approx(ref.positive_work_per_period_j, rel=1e-9)
        assert e["torque_rms"] == pytest.approx(ref.torque_rms, rel=1e-9)
        assert e["cost_of_transport"] == pytest.approx(ref.cost_of_transport, rel=1e-4)
    # the world identified from the bag (issue 18, item 1): the run's world is the model, each parameter within 3 %
    w = rep.world_identified
    assert w is not None and w["windows"] >= 40, w
    truth = FliptailParameters()
    for k in ("m_o", "mu_n", "kappa"):
        assert w["values"][k] == pytest.approx(getattr(truth, k), rel=0.03), (k, w)
    assert abs(w["values"]["mu_t"] - truth.mu_t) <= 0.003, w
    # and online, by the designer through the graph (up --identify): the same world, in its message and the report
    online = rep_up["design"]["world_identified"]
    assert isinstance(online, dict), online
    for k in ("m_o", "mu_n", "kappa"):
        assert online["values"][k] == pytest.approx(getattr(truth, k), rel=0.03), (k, online)
    # analyze averages over whole ripple cycles of the last 10 gait periods; independently: the upward crossings of v
    # through its mean over the last 12 periods (steady: the mean is constant), and the exact displacement of x_o
    # (integrated with v) between the 21st-last and the last crossing
    last = tr.t >= 25.0 - 12 * d.oscillation.period
    t_w, v_w = tr.t[last], tr.v[last]
    y = v_w - v_w.mean()
    up = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    tc = t_w[up] - y[up] * (t_w[up + 1] - t_w[up]) / (y[up + 1] - y[up])
    x_at = np.interp(tc[[-21, -1]], tr.t, tr.x)
    # the bag has v at 5 ms only: its trapezoid is within h²/12 max|v''| of the exact mean, v'' ≈ ripple (0.031 m/s)
    # × (2ω)², i.e. 2.3e-5 of the speed
    v_ripple = 0.5 * np.ptp(v_w)
    bound = (5e-3) ** 2 / 12 * v_ripple * (2 * d.oscillation.omega) ** 2
    assert rep.average_speed == pytest.approx((x_at[1] - x_at[0]) / (tc[-1] - tc[-21]), abs=bound)
    # `up` reports the simulator's average: displacement of x_o over its window (the window it states)
    wx = tr.t >= 25.0 - float(rep_up["simulator"]["average_window"]) - 1e-9
    assert rep_up["average_speed_last_10_periods"] == pytest.approx(
        (tr.x[wx][-1] - tr.x[wx][0]) / (tr.t[wx][-1] - tr.t[wx][0]), abs=1e-9)
    # `up`'s whole-cycle average (its monitor reads the head speed, best effort) is analyze's; the window of 10 design
    # periods is not 20 whole ripple cycles, and differs by at most the ripple over half a cycle in 20
    assert rep.average_speed == pytest.approx(rep_up["average_speed_whole_cycles"], rel=1e-4)
    assert rep.average_speed == pytest.approx(rep_up["average_speed_last_10_periods"], abs=v_ripple / 20)
    # Fig. 4 of this run: the legend sits beside the axes and hides none of the joint angles (inside, as it was, it
    # covered 56 points of θ_5's trough on this run)
    from fliptail_control.runs import plots

    assert plots.fig4_joint_angles(run, rep, up_run.directory / "fig4.png")["axes"][0]["covered_points"] == 0
    # the live body picture: markers follow the recorded joints
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == wire.MARKERS]
        markers = [TS.deserialize_cdr(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)]
    # the run's end clears the viewer: the last message is a DELETEALL
    assert [mk.action for mk in markers[-1].markers] == [3]  # visualization_msgs/Marker DELETEALL
    markers = markers[:-1]
    # one frame per 0.05 sim s; a reader that falls behind skips frames (wire.MARKER_QOS keeps the last 10, the
    # viewer's policy: a loaded machine running two graphs at once measured 481, 444, 418 and 360 of 500 in fresh-clone
    # CI runs), never the streams (their counts are exact, above); 60 % still rules out a period of 0.1 s (250 at most)
    assert 0.6 * 25.0 / 0.05 <= len(markers) <= 25.0 / 0.05 + 2
    m = markers[-1]
    t = m.markers[0].header.stamp.sec + m.markers[0].header.stamp.nanosec * 1e-9
    k = int(np.argmin(np.abs(tr.t - t)))
    # markers_follow_head (the default): frame fliptail_follow, the head at its origin; the grid stays in the water
    assert {mk.header.frame_id for mk in m.markers} == {wire.FOLLOW_FRAME}
    pts = chain_points(tr.theta[k], tr.x[k], 0.05) - [tr.x[k], 0.0]
    got = np.array([[q.x, q.y] for q in m.markers[0].points])
    np.testing.assert_allclose(got, pts, atol=1e-12)
    assert m.markers[2].pose.position.x == 0.0
    grid_world_x = np.array([q.x for q in m.markers[3].points[::2]]) + tr.x[k]  # back in world x: multiples of 0.1 m
    np.testing.assert_allclose(grid_world_x, np.round(grid_world_x / 0.1) * 0.1, atol=1e-9)
    assert grid_world_x.min() <= tr.x[k] - 0.9 and grid_world_x.max() >= tr.x[k] + 0.9
