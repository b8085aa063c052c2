"""Bags: the split writer, analysis of a synthetic bag with known answers, plots."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from fliptail_control.runs.bag_writer import BagExistsError, SplitBagWriter
from fliptail_control.runs.run_analysis import analyze, format_reports, load_run
from fliptail_sim import wire

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types


def _time(t: float):
    ns = round(t * 1e9)
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(t: float):
    return T["std_msgs/msg/Header"](stamp=_time(t), frame_id="world")


def _joint_state(t, pos, vel, eff):
    return T["sensor_msgs/msg/JointState"](header=_header(t), name=[f"joint_{i + 1}" for i in range(len(pos))],
                                          position=np.asarray(pos, float), velocity=np.asarray(vel, float),
                                          effort=np.asarray(eff, float))


def _twist(t, v):
    V = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/TwistStamped"](header=_header(t), twist=T["geometry_msgs/msg/Twist"](linear=V(x=v, y=0.0, z=0.0),
                                                                                                      angular=V(x=0.0, y=0.0, z=0.0)))


def _design(values: dict):
    KV = T["diagnostic_msgs/msg/KeyValue"]
    return T["diagnostic_msgs/msg/DiagnosticStatus"](level=0, name="fliptail/natural_oscillation", message="", hardware_id="x",
                                                     values=[KV(key=k, value=json.dumps(v)) for k, v in values.items()])


# A synthetic run with known content: θ_i = A_i cos(ωt + φ_i); v = v̄ + r cos(2ωt) after t_s, 2v̄ before;
# τ_i = c_i constant; each command logged `lag` after its state.
OMEGA, AMPS, PHASES = 2 * math.pi * 0.8, np.radians([2.0, 8.0, 20.0]), np.radians([200.0, 100.0, 0.0])
VBAR, RIPPLE, T_S, LAG, TAU = 0.25, 0.01, 6.0, 0.004, np.array([0.01, -0.02, 0.005])
DT, DURATION = 0.005, 40.0


def write_synthetic(path, storage, drop_every: int = 0):
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        cj = w.add_connection(wire.JOINT_STATES, "sensor_msgs/msg/JointState", typestore=TS)
        cv = w.add_connection(wire.HEAD_VELOCITY, "geometry_msgs/msg/TwistStamped", typestore=TS)
        cc = w.add_connection(wire.TORQUE_COMMAND, "sensor_msgs/msg/JointState", typestore=TS)
        cd = w.add_connection(wire.DESIGN, "diagnostic_msgs/msg/DiagnosticStatus", typestore=TS)
        design = {"omega": OMEGA, "target_speed": 0.3, "predicted_speed": 0.3, "amplitudes_deg": np.degrees(AMPS).tolist(),
                  "phases_deg": np.degrees(PHASES).tolist(), "period_s": 2 * math.pi / OMEGA}
        w.write(cd, 0, TS.serialize_cdr(_design(design), "diagnostic_msgs/msg/DiagnosticStatus"))
        for k in range(int(DURATION / DT) + 1):
            t = k * DT
            th = AMPS * np.cos(OMEGA * t + PHASES)
            dth = -OMEGA * AMPS * np.sin(OMEGA * t + PHASES)
            v = VBAR + RIPPLE * math.cos(2 * OMEGA * t) if t >= T_S else 2 * VBAR
            ns = round(t * 1e9)
            w.write(cj, ns, TS.serialize_cdr(_joint_state(t, th, dth, TAU), "sensor_msgs/msg/JointState"))
            w.write(cv, ns, TS.serialize_cdr(_twist(t, v), "geometry_msgs/msg/TwistStamped"))
            if not drop_every or k % drop_every:
                w.write(cc, ns + round(LAG * 1e9), TS.serialize_cdr(_joint_state(t, [], [], TAU), "sensor_msgs/msg/JointState"))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_synthetic_bag_analyses_to_known_answers(tmp_path, storage):
    write_synthetic(tmp_path / "bag", storage)
    (r,) = analyze(load_run(tmp_path / "bag"))
    period = 2 * math.pi / OMEGA
    assert r.target_speed == 0.3
    assert r.average_speed == pytest.approx(VBAR, abs=1e-6)  # whole periods of a 2ω ripple average out
    assert r.speed_ripple_pp == pytest.approx(2 * RIPPLE, rel=1e-3)
    assert r.speed_ripple_std == pytest.approx(RIPPLE / math.sqrt(2), rel=1e-2)
    assert r.frequency_hz == pytest.approx(0.8, rel=1e-4)
    np.testing.assert_allclose(r.amplitudes_deg, np.degrees(AMPS), rtol=1e-4)
    np.testing.assert_allclose(r.amplitude_error_pct, 0.0, atol=1e-2)
    np.testing.assert_allclose(r.phase_error_deg, 0.0, atol=1e-2)
    # Settling is judged on gait-period means between upward crossings of v through its centred one-period mean.
    # From t_s + T/2 on that local mean is exactly v̄, so the crossings are those of cos 2ωt, at 2ωt = 3π/2 mod 2π,
    # and every gait-period mean starting at one of them is exactly v̄; a mean that reaches back before t_s holds
    # some 2v̄ and is more than 1 % off. So it settles no sooner than one period after t_s, and no later than one
    # period after the first exact crossing.
    first_exact = math.ceil(((T_S + period / 2) * 2 * OMEGA - 1.5 * math.pi) / (2 * math.pi)) * 2 * math.pi / (2 * OMEGA) \
        + 1.5 * math.pi / (2 * OMEGA)
    assert T_S + 0.98 * period <= r.settle_time_s <= first_exact + period + 2 * DT
    np.testing.assert_allclose(r.torque_rms, np.abs(TAU), rtol=1e-9)
    np.testing.assert_allclose(r.torque_peak, np.abs(TAU), rtol=1e-9)
    assert (r.states, r.unanswered) == (int(DURATION / DT) + 1, 0)
    assert r.latency_wall_p50_ms is None  # no simulator status in this bag
    assert r.window_s == pytest.approx(10 * period)


def test_states_without_their_command_are_counted(tmp_path):
    write_synthetic(tmp_path / "bag", "mcap", drop_every=10)  # k = 0, 10, 20, ... unanswered
    (r,) = analyze(load_run(tmp_path / "bag"))
    states = int(DURATION / DT) + 1
    assert (r.states, r.unanswered) == (states, len(range(0, states, 10)))
    assert f"{r.unanswered} of the states unanswered ({states} states)" in format_reports([r])


def test_split_writer_reads_back_and_refuses_overwrite(tmp_path):
    path = tmp_path / "bag"
    w = SplitBagWriter(path, "sqlite3", split_seconds=1e-9)  # a split per message
    w.add_topic("/v", "geometry_msgs/msg/TwistStamped")
    for k in range(20):
        w.write("/v", k * 1000, TS.serialize_cdr(_twist(k * 1e-6, float(k)), "geometry_msgs/msg/TwistStamped"))
    w.close()
    with Reader(path) as r:
        xs = [TS.deserialize_cdr(raw, c.msgtype).twist.linear.x for c, _, raw in r.messages()]
        assert r.message_count == 20
    assert len(list(path.glob("*.db3"))) == 20  # one closed split file per message, all listed
    assert not (path / ".inprogress").exists()
    assert xs == [float(k) for k in range(20)]
    with pytest.raises(BagExistsError, match="refusing to overwrite"):
        SplitBagWriter(path)
    with pytest.raises(ValueError, match="not added"):
        SplitBagWriter(tmp_path / "b2").write("/x", 0, b"")


def test_plots_from_a_bag(tmp_path):
    from PIL import Image

    from fliptail_control.runs import plots

    write_synthetic(tmp_path / "bag", "mcap")
    run = load_run(tmp_path / "bag")
    reps = analyze(run)
    made = {
        "fig4": plots.fig4_joint_angles(run, reps[0], tmp_path / "fig4.png"),
        "fig5": plots.fig5_speed([("synthetic", run, reps)], tmp_path / "fig5.png"),
        "fig6": plots.fig6_convergence([("a", run), ("b", run)], tmp_path / "fig6.png"),
        "fig8": plots.fig8_tracking(run, reps, tmp_path / "fig8.png"),
        "fig3": plots.fig3_snapshots(run, reps[0], 0.05, tmp_path / "fig3.png"),
    }
    for info in made.values():
        img = np.asarray(Image.open(info["path"]).convert("L"), dtype=float)
        assert img.shape[0] > 200 and img.shape[1] > 400 and img.std() > 5  # not blank
    ax = made["fig5"]["axes"][0]
    assert ax["xlabel"] == "time [s]" and ax["ylabel"] == "head speed v [m/s]"
    assert ax["covered_points"] == 0  # Fig. 5's legend sits beside the axes (issue 21, item 6): it hides no speed
    assert made["fig4"]["axes"][0]["ylabel"] == "joint angle θ_i [deg]"
    assert made["fig4"]["axes"][0]["covered_points"] == 0  # the legend hides none of the joint angles (θ_5's trough)
    assert len(made["fig3"]["axes"]) == 4


def test_analysis_refuses_a_bag_without_the_stack(tmp_path):
    with Writer(tmp_path / "other", version=9) as w:
        c = w.add_connection("/chatter", "geometry_msgs/msg/TwistStamped", typestore=TS)
        w.write(c, 1, TS.serialize_cdr(_twist(0.0, 1.0), "geometry_msgs/msg/TwistStamped"))
    with pytest.raises(ValueError, match="not a fliptail run"):
        load_run(tmp_path / "other")
