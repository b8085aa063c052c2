"""Tests that start the real ROS graph (private ROS_DOMAIN_ID, localhost discovery, all cleaned up)."""

from __future__ import annotations

import json
import math
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from graph_helpers import Procs, fig8_scenario

from fliptail_sim import wire

pytestmark = pytest.mark.graph


def _up(procs: Procs, *args: str, timeout: float = 600) -> dict:
    return procs.run_up(*args, timeout=timeout)[0]


def _nominal(_d: Path) -> list[str]:
    return ["--duration", "30"]


@pytest.mark.up_run(_nominal, wall=22)
def test_lockstep_matches_offline_and_design(up_run):
    rep = up_run.report
    avg, ref = rep["average_speed_last_10_periods"], rep["offline_closed_loop_speed"]
    assert abs(avg / ref - 1) < 0.005, (avg, ref)
    errs = rep["joint_errors"]
    assert max(abs(x) for x in errs["amplitude_error_pct"]) < 2.0, errs
    assert rep["simulator"]["rejected"] == 0 and rep["simulator"]["missing"] == 0


def _efficient(_d: Path) -> list[str]:
    return ["--duration", "30", "--strategy", "efficient", "--speed-loop", "--world", "mu_n=0.4"]


@pytest.mark.up_run(_efficient, wall=24)
def test_the_efficient_strategy_runs_in_the_graph_with_the_speed_loop(up_run):
    """Issue 20, item 4: the designer's efficient strategy (one k_c,i per motor) through the graph, the speed loop on
    in a world with less drag: the controller took the per-motor gains (its diagnostics), the loop moved the uniform
    k_c and kept them, and the run is the offline loop's."""
    from fliptail_control.theory.design import design_efficient
    from fliptail_sim import FliptailParameters

    assert up_run.returncode == 0, up_run.err[-3000:]
    rep = up_run.report
    want = design_efficient(FliptailParameters(), 0.3).k_c_motor  # computed here, beside the graph
    design = rep["design"]
    assert design["k_c_motor"] == pytest.approx(list(want), rel=1e-9, abs=1e-15)
    assert design["speed_loop"]["on_target"], design["speed_loop"]
    avg, ref = rep["average_speed_last_10_periods"], rep["offline_closed_loop_speed"]
    assert abs(avg / ref - 1) < 0.005 and abs(avg / 0.3 - 1) < 0.01, (avg, ref)
    assert rep["simulator"]["rejected"] == 0 and rep["simulator"]["missing"] == 0
    assert "k_c_motor = [-0.00125, -0.00125" in up_run.err  # the controller's log of the gain set it took
    assert "k_c,i -0.00125 -0.00125" in up_run.err  # the designer's words for its design (status, /diagnostics)


def _drain(stream, lines: list[str]) -> threading.Thread:
    t = threading.Thread(target=lambda: lines.extend(iter(stream.readline, "")), daemon=True)
    t.start()
    return t


def _second_terminal(lines: list[str], timeout: float = 60.0) -> list[str]:
    """The lines `up` prints for a second terminal (after its domain line)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = [ln.strip() for ln in lines if "set-speed" in ln or "ros2 param set" in ln]
        if len(got) == 2:
            return got
        time.sleep(0.1)
    raise AssertionError("up printed no second-terminal lines: " + "".join(lines)[-2000:])


def _run_as_printed(line: str, speed: str) -> subprocess.CompletedProcess:
    """Run a printed `ENV=... fliptail set-speed 0.26` line as a fresh terminal would: ROS's own variables not set."""
    words = shlex.split(line)
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    while "=" in words[0]:
        k, v = words.pop(0).split("=", 1)
        env[k] = v
    assert words[:2] == ["fliptail", "set-speed"], line
    cmd = [str(Path(sys.executable).with_name("fliptail")), "set-speed", speed, *words[3:], "--json"]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)


def _describe_every_parameter(domain: int, nodes: list[str]) -> list[str]:
    """Every declared parameter of every node, with what its descriptor lacks (empty: nothing)."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters
    from ros_client import Client

    ros_own = {"use_sim_time", "start_type_description_service"}  # declared by rclpy itself
    numbers = {ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_DOUBLE}
    client = Client(domain)
    problems, seen = [], 0
    try:
        for node in nodes:
            names = [n for n in client.declared(node) if n not in ros_own]
            res = client.call(node, DescribeParameters, "describe_parameters", DescribeParameters.Request(names=names))
            for d in res.descriptors:
                seen += 1
                if not d.description.strip():
                    problems.append(f"{node} {d.name}: no description")
                if d.type in numbers and not (d.floating_point_range or d.integer_range):
                    problems.append(f"{node} {d.name}: a number without a range")
                if d.name in ENUMERATED and not d.additional_constraints.startswith("one of"):
                    problems.append(f"{node} {d.name}: an enumerated string without its choices")
    finally:
        client.close()
    assert seen > 60, seen
    return problems


#: the enumerated string parameters of the stack's nodes (their descriptors name the allowed values)
ENUMERATED = {"mode", "model", "strategy", "method", "spinner", "storage", "law", "fluid", "head"}


def test_second_terminal_set_speed_recording_and_descriptors(procs, tmp_path):
    """One graph, started as a user would (ROS_DOMAIN_ID from the environment, no --domain-id):
    * the second-terminal line `up` prints is run exactly as printed, from a terminal without ROS variables;
    * an infeasible target is refused with the reason and changes nothing; a NaN one is one line, exit 2;
    * `fliptail record` joining the running graph writes a bag that starts at its first data and carries each
      topic's offered QoS, read back with an independent reader (mcap);
    * every parameter of every node (recorder included) describes itself;
    * /clock is offered with the clock QoS of the ROS client libraries (best effort, depth 1)."""
    from mcap.reader import make_reader

    from fliptail_control.runs.run_analysis import load_run

    # lockstep runs at several times real time (about 6.8 since the streams are CDR bytes): the CLI calls before the
    # set-speed took about 25 s of wall time, in which it swam to t = 170 s; since `fliptail status` leaves the
    # simulation library unimported (0.6 s of CPU against 1.9) they take 15 s, to t = 67 s (22 Dec 2026, alone). Room
    # for them at up to 2.5 times that, and for the new design's settling
    duration = 220.0
    started = time.monotonic()
    up = procs.start("up", [sys.executable, "-m", "fliptail_control.cli", "up", "--json", "--duration", str(duration),
                            "--no-offline"])
    err: list[str] = []
    out_lines: list[str] = []
    # both streams read by their own threads to the end (communicate would read stderr beside the drain and close it
    # under it: "I/O operation on closed file" in the drain thread, and lines lost to either reader)
    drains = (_drain(up.stderr, err), _drain(up.stdout, out_lines))
    cli_line, ros2_line = _second_terminal(err)
    assert f"ROS_DOMAIN_ID={procs.domain} " in cli_line and ros2_line.endswith("ros2 param set /fliptail/designer target_speed 0.26")
    procs.wait_sim_time(10.0)
    bag = tmp_path / "joined"
    rec = procs.start("rec", [sys.executable, "-m", "fliptail_control.cli", "record", str(bag)])
    refused = procs.cli("set-speed", "0.8", "--json")
    assert refused.returncode == 1
    why = json.loads(refused.stdout)["reason"]
    assert "not reachable" in why and "at most" in why
    assert procs.status()["design"]["target_speed"] == pytest.approx(0.3)  # the old target stays in force
    bad = procs.cli("set-speed", "nan")
    assert bad.returncode == 2 and "speed" in bad.stderr and "Traceback" not in bad.stderr
    # /diagnostics (DiagnosticArray, about 1 Hz) from the three nodes, as fliptail status reads it: the designer's entry
    # says WARN after the refused request; every entry names its node and carries the process's instance
    end = time.monotonic() + 30
    while True:
        diag = procs.status().get("diagnostics") or {}
        des = diag.get("fliptail: designer") or {}
        if (des.get("level") == "WARN" and {"fliptail: simulator", "fliptail: controller"} <= set(diag)) or time.monotonic() > end:
            break
        time.sleep(0.5)
    assert {"fliptail: simulator", "fliptail: controller", "fliptail: designer"} <= set(diag), diag.keys()
    assert des["level"] == "WARN" and "requests refused" in des["message"], des
    assert diag["fliptail: simulator"]["level"] == "OK", diag["fliptail: simulator"]
    assert all(e["values"].get("instance") for e in diag.values()), diag
    assert diag["fliptail: controller"]["values"]["v_o"] == pytest.approx(0.3)
    _status_ignores_a_foreign_publisher(procs)
    ok = _run_as_printed(cli_line, "0.2")
    assert ok.returncode == 0, ok.stderr
    design = json.loads(ok.stdout)["design"]
    assert design["target_speed"] == pytest.approx(0.2)
    t_set = float(procs.sim()["sim_time"])
    assert t_set < duration - 30 * design["period_s"], f"set-speed took effect at t = {t_set} s, too late to judge the new design"
    print(f"\n  second terminal: set-speed took effect at t = {t_set:.1f} s of {duration:g}, "
          f"{time.monotonic() - started:.1f} s of wall time after up started")
    problems = _describe_every_parameter(procs.domain, [wire.SIMULATOR_NODE, wire.CONTROLLER_NODE, wire.DESIGNER_NODE,
                                                        wire.RECORDER_NODE])
    assert problems == [], problems
    clock = _offered(procs.domain, wire.CLOCK)  # discovery carries the policies, not the history depth
    assert clock == [("BEST_EFFORT", "VOLATILE")], clock
    rec.send_signal(signal.SIGINT)
    assert rec.wait(timeout=60) == 0, rec.stderr.read()[-2000:]
    up.wait(timeout=600)
    for drain in drains:
        drain.join(timeout=30)
    out = "".join(out_lines)
    assert up.returncode == 0, "".join(err)[-3000:]
    rep = json.loads(out)
    assert rep["target_speed"] == pytest.approx(0.2)
    assert rep["average_speed_last_10_periods"] == pytest.approx(design["predicted_speed"], abs=0.004)
    # the joined bag, read by the mcap library: it starts at its first data (not at the latched design's t = 0)
    run = load_run(bag)
    first_state = float(run.t[0])
    assert first_state > 9.0
    qos: dict[str, list[dict]] = {}
    starts = []
    for f in sorted(bag.glob("*.mcap")):
        with f.open("rb") as fh:
            summary = make_reader(fh).get_summary()
            starts.append(summary.statistics.message_start_time)
            for ch in summary.channels.values():
                qos[ch.topic] = yaml.safe_load(ch.metadata.get("offered_qos_profiles", "")) or []
    start = min(starts) * 1e-9
    # log times are the recorder's clock when a message came (after its stamp); what arrived before the recorder's
    # first /clock is written at that first instant: the bag starts with its first state, not at t = 0 (nor at the
    # run's end). How long after its first state a joining recorder's clock learns the time is discovery, not our
    # code: a loaded 2-core CI box has shown 2.0 s and 3.2 s of simulated time (0.2-0.5 s of wall time at lockstep's
    # 7-9 times real time); the bound allows 10 s, about a second of wall time
    assert first_state - 0.06 <= start <= first_state + 10.0, (start, first_state)
    policies = {t: {(q["reliability"], q["durability"]) for q in qs} for t, qs in qos.items()}
    for topic in (wire.DESIGN, wire.SIM_STATUS):
        assert policies[topic] == {("reliable", "transient_local")}, (topic, qos[topic])
    for topic in (wire.JOINT_STATES, wire.HEAD_VELOCITY, wire.TORQUE_COMMAND):
        assert policies[topic] == {("reliable", "volatile")}, (topic, qos[topic])
    assert policies[wire.CLOCK] == {("best_effort", "volatile")}, qos[wire.CLOCK]


def _status_ignores_a_foreign_publisher(procs) -> None:
    """Issue 22, item 5: a foreign latched publisher on the simulator's status (and a forged /diagnostics entry) never
    shows in ``fliptail status``, which names the publisher it ignored."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from ros_client import Client

    from fliptail_sim.ros import plumbing as rc

    client = Client(procs.domain)
    try:
        fake = DiagnosticStatus(name="fliptail/simulator", message="running")
        fake.values = [KeyValue(key=k, value=v) for k, v in wire.encode_values({"speed": 9.99, "sim_time": 12345.0,
                                                                                 "average_speed": 9.99})]
        pub = client.node.create_publisher(DiagnosticStatus, wire.SIM_STATUS, rc.LATCHED_QOS)
        pub.publish(fake)
        forged = DiagnosticStatus(name="fliptail: simulator", message="forged", level=DiagnosticStatus.OK)
        diag_pub = client.node.create_publisher(DiagnosticArray, wire.DIAGNOSTICS, wire.DIAGNOSTICS_QOS.profile())
        named = False
        for _ in range(4):
            diag_pub.publish(DiagnosticArray(status=[forged]))
            # discovery on two loaded cores can take more than status's default 0.6 s to list a new participant's
            # publisher (a fresh-clone CI run named none in four calls): listen longer, as a user there would
            p = procs.cli("status", "--json", "--timeout", "10", "--settle", "2")
            assert p.returncode == 0, p.stderr
            st = json.loads(p.stdout)
            assert st["verified"] is True
            assert st["simulator"]["sim_time"] < 12345.0 and st["simulator"]["speed"] != pytest.approx(9.99), st["simulator"]
            assert st["diagnostics"].get("fliptail: simulator", {}).get("message") != "forged"
            lines = [line for line in st["ignored"] if wire.SIM_STATUS in line]
            assert all(wire.DESIGN not in line for line in st["ignored"]), st["ignored"]  # no foreign designer here
            if any("/fuzz" in line for line in lines):
                assert "ignored" in p.stderr and "/fuzz" in p.stderr
                named = True
                break
        assert named, "fliptail status never named the foreign publisher: the check did not run"
    finally:
        client.close()


def _offered(domain: int, topic: str) -> list[tuple[str, str]]:
    """(reliability, durability) of every publisher of ``topic``, from graph discovery."""
    from ros_client import Client

    client = Client(domain)
    try:
        end = time.monotonic() + 10
        while True:
            pubs = client.node.get_publishers_info_by_topic(topic)
            if pubs or time.monotonic() > end:
                return [(p.qos_profile.reliability.name, p.qos_profile.durability.name) for p in pubs]
            time.sleep(0.2)
    finally:
        client.close()


def test_malformed_command_rejected_and_controller_restart(procs):
    procs.node("designer", "fliptail_control.ros.designer_node")
    procs.node("controller", "fliptail_control.ros.controller_node")
    procs.node("simulator", "fliptail_sim.ros.simulator_node", "duration:=0.0", "lockstep_command_timeout:=0.3")
    s = procs.wait_sim_time(15.0)
    assert s["fallback"] is False
    # malformed commands from a foreign publisher: wrong length, NaN, wrong names
    pub = procs.start("pub", [sys.executable, "-c", _BAD_PUBLISHER])
    assert pub.wait(timeout=60) == 0, pub.stderr.read()
    s = procs.sim(fresh=True)
    assert s["rejected"] >= 3, s
    t_before = s["sim_time"]
    time.sleep(1.0)
    assert procs.sim(fresh=True)["sim_time"] > t_before  # the run continues
    # kill the controller: zero torque after the timeout
    procs.procs["controller"].send_signal(signal.SIGKILL)
    procs.procs["controller"].wait(timeout=10)
    time.sleep(4.0)
    s = procs.sim(fresh=True)
    assert s["fallback"] is True and s["timeouts"] >= 1 and s["missing"] > 0, s
    # restart: it re-entrains
    procs.node("controller2", "fliptail_control.ros.controller_node")
    t0 = procs.wait_sim_time(0.0)["sim_time"]
    s = procs.wait_sim_time(t0 + 35.0, timeout=600)
    assert s["fallback"] is False, s
    assert s["average_speed"] == pytest.approx(0.3, abs=0.01), s


_BAD_PUBLISHER = """
import math, time, rclpy
from sensor_msgs.msg import JointState
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
rclpy.init()
n = rclpy.create_node('bad_publisher')
pub = n.create_publisher(JointState, wire.TORQUE_COMMAND, rc.STREAM_QOS)
end = time.monotonic() + 10
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.1)
for effort, names in (([0.0] * 3, []), ([math.nan] * 5, []), ([0.0] * 5, ['a', 'b', 'c', 'd', 'e'])):
    m = JointState(); m.effort = effort; m.name = names
    pub.publish(m)
    rclpy.spin_once(n, timeout_sec=0.2)
time.sleep(1.0)
n.destroy_node(); rclpy.shutdown()
"""


def _fig8(d: Path) -> list[str]:
    return ["--scenario", str(fig8_scenario(d)), "--control-rate", "100", "--no-offline"]


@pytest.mark.up_run(_fig8, wall=28)
def test_fig8_scenario_speeds(up_run):
    rep = up_run.report
    segs = rep["segments"]
    assert [round(s["kappa_eff"], 6) for s in segs] == [3.0, 5.0, 1.0]
    for seg, fig7 in zip(segs, (0.26, 0.30, 0.16), strict=True):
        assert seg["average_speed_last_10_periods"] == pytest.approx(fig7, abs=0.01), segs
        assert not math.isnan(seg["average_speed_last_10_periods"])


def _schedulers(domain: int) -> dict[str, set[tuple[int, int]]]:
    """(policy, priority) of every thread of each node process on ``domain``, by node module, read from the kernel."""
    from graph_helpers import graph_pids

    seen: dict[str, set[tuple[int, int]]] = {}
    for pid in graph_pids(domain, "_node"):
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
        module = next(a.rsplit(".", 1)[-1] for a in argv if a.endswith("_node"))
        for tid in (int(t) for t in os.listdir(f"/proc/{pid}/task")):
            try:
                seen.setdefault(module, set()).add((os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority))
            except ProcessLookupError:
                pass
    return seen


def test_realtime_mode_keeps_wall_clock_pace(procs):
    """Realtime at 200 Hz with the control pair at a real-time priority (issue 21: ``--thread-priority``), as a robot
    runs it: every thread of the simulator and the controller under SCHED_FIFO where the system allows it (else the
    default scheduler, and the run goes on), the designer under the default one; the pace kept."""
    from test_priority import fifo_permitted

    t0 = time.monotonic()
    p = procs.up("--json", "--mode", "realtime", "--duration", "15", "--no-offline", "--thread-priority", "5")
    procs.wait_sim_time(3.0)
    control = {(os.SCHED_FIFO, 5)} if fifo_permitted(5) else {(os.SCHED_OTHER, 0)}
    assert _schedulers(procs.domain) == {"simulator_node": control, "controller_node": control,
                                         "designer_node": {(os.SCHED_OTHER, 0)}}
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err[-3000:]
    rep = json.loads(out)
    wall = time.monotonic() - t0
    s = rep["simulator"]
    assert s["thread_priority"] == (5 if control == {(os.SCHED_FIFO, 5)} else 0), s  # the priority in force
    assert ("--thread-priority 5 was refused" in err) is (s["thread_priority"] == 0), err[-2000:]
    assert s["mode"] == "realtime" and s["steps"] == 3000
    assert wall >= 15.0  # it cannot run faster than real time
    # the final window came as the simulator's trail (up reads no stream): joint errors, energy, whole-cycle mean
    assert rep["joint_errors"] is not None and rep["energy"] is not None, rep
    assert rep["average_speed_whole_cycles"] == pytest.approx(rep["average_speed_last_10_periods"], rel=0.01)
    # every tick either had its answer (commands) or not (missing); answers that came after their
    # tick are counted late or stale, and none is counted that was not sent (how many are on time
    # depends on the machine's load: the benchmark reports it)
    assert s["missing"] + s["commands"] >= s["steps"] - 1, s
    assert s["commands"] + s["late"] + s["stale"] <= s["steps"] + 1, s
    assert s["commands"] > 0, s
    # it keeps pace with the wall clock (a late tick takes the periods it missed) and says how it kept its rate
    assert s["rate_fraction"] >= 0.995 and s["skipped"] <= s["missing"], s
    assert s["missing_share"] == pytest.approx(s["missing"] / s["steps"], abs=1e-6)


def _short_of_its_rate(_d: Path) -> list[str]:
    return ["--mode", "realtime", "--control-rate", "10000", "--duration", "2", "--no-offline", "--strict-realtime"]


@pytest.mark.up_run(_short_of_its_rate, wall=12)
def test_a_realtime_run_short_of_its_rate_exits_4_under_strict_realtime(up_run):
    """A rate no process here can answer (10 kHz; in the batch, beside another graph, it is only further from it):
    short of it, said in the report and on stderr, exit 4 under --strict-realtime."""
    short = json.loads(up_run.out)
    assert up_run.returncode == 4 and short["status"] == 4, up_run.err[-2000:]
    notes = short["simulator"]["realtime_shortfalls"]
    assert any("without a command" in x for x in notes), notes
    assert "SHORT of its rate" in up_run.err and "--strict-realtime" in up_run.err


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_up_stops_every_child_on_sigint_or_sigterm(procs, sig, code):
    """Ctrl-C or SIGTERM mid-run: every child stopped, exit 128 + the signal (a shell's convention), no traceback."""
    from graph_helpers import graph_pids

    up = procs.up("--duration", "1000", "--no-offline")
    procs.wait_sim_time(2.0)
    assert len(graph_pids(procs.domain, "_node")) == 3
    up.send_signal(sig)
    assert up.wait(timeout=30) == code
    assert graph_pids(procs.domain, "_node") == []
    err = up.stderr.read()
    assert "Traceback" not in err, err[-3000:]
    assert ("interrupted; stopping every node" in err) is (sig == signal.SIGINT), err[-3000:]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_nodes_stop_cleanly_on_a_signal_mid_run(procs, sig):
    """A signal while the lockstep loop runs at full speed: every node exits 0, with no traceback."""
    procs.node("controller", "fliptail_control.ros.controller_node")
    procs.node("simulator", "fliptail_sim.ros.simulator_node", "duration:=0.0")
    procs.wait_sim_time(3.0)
    for name in ("simulator", "controller"):
        procs.procs[name].send_signal(sig)
    for name in ("simulator", "controller"):
        assert procs.exit_status(name, 30) == 0, f"{name}: exit {procs.procs[name].returncode}"
        err = procs.log(name, chars=10**9)
        assert "Traceback" not in err, err[-3000:]


def test_up_exits_nonzero_naming_a_dead_child(procs):
    from graph_helpers import graph_pids

    up = procs.up("--duration", "1000", "--no-offline")
    procs.wait_sim_time(2.0)
    (pid,) = graph_pids(procs.domain, "fliptail_control.ros.controller_node")
    import os

    os.kill(pid, signal.SIGKILL)
    assert up.wait(timeout=30) == 1
    assert "the controller exited" in up.stderr.read()
    assert graph_pids(procs.domain, "_node") == []


def _tracking(_d: Path) -> list[str]:
    return ["--controller", "tracking", "--speed-loop", "--world", "mu_t=0.03", "--duration", "40"]


@pytest.mark.up_run(_tracking, wall=26)
def test_tracking_controller_in_the_graph(up_run):
    """``up --controller tracking --speed-loop`` in a world with three times the tangential drag: the controller node
    runs the tracking baseline, the designer's redesigns reach it at their instants (the barrier) and each new command
    takes up the old one's phase, so the lockstep run is the offline tracking loop's; the gait is the command's."""
    rep = up_run.report
    assert rep["controller"] == {"law": "tracking", "tracking_bandwidth": 4.0, "command_limit": 0.5}
    assert rep["speed_loop"]["on_target"] and rep["speed_loop"]["updates"] > 5
    # whole gait periods of the streams beside the offline loop's (the simulator's window of x_o is computed
    # otherwise: 2e-5 apart for law (12) too)
    avg, ref = rep["average_speed_whole_cycles"], rep["offline_whole_cycles"]
    assert abs(avg / ref - 1) < 1e-9, (avg, ref)
    errs = rep["joint_errors"]
    assert max(abs(x) for x in errs["amplitude_error_pct"]) < 1.0, errs
    assert rep["simulator"]["rejected"] == 0 and rep["simulator"]["missing"] == 0


def _nonlinear(_d: Path) -> list[str]:
    return ["--model", "nonlinear", "--duration", "20", "--no-offline"]


@pytest.mark.up_run(_nonlinear, wall=15)
def test_nonlinear_body_in_the_graph(up_run):
    rep = up_run.report
    s = rep["simulator"]
    assert s["model"] == "nonlinear" and s["steps"] == 4000 and s["rejected"] == 0
    # α = 1.17 on the nonlinear body: slower than designed (the study), but swimming forward
    assert 0.15 < rep["average_speed_last_10_periods"] < 0.3


def test_mujoco_world_in_the_graph(procs):
    """``up --world model=mujoco,fluid=ellipsoid,head=planar --speed-loop``: the simulator node steps MuJoCo's body
    in MuJoCo's own water with a head free in the plane; the lockstep run is the offline loop's, the symmetric gait
    keeps the head on its line, and the speed loop climbs the amplitude knob, saying how far short of the target it is.

    The streams' whole-cycle mean is up's best-effort monitor's: a sample it loses moves the mean by ~1e-8 (seen on
    this world, whose simulator spends ~0.7 ms a step; two runs without the speed loop gave 3e-8 and 1e-8 while
    the simulator stepped the same plant from the same single write), so 1e-6, not the bilinear runs' 1e-9.

    Not in the two-at-a-time batch (graph_batch.py): there, once in about 50 batch runs (a fresh-clone CI run of
    17 December), the controller waited at a redesign barrier for more than the simulator's 3 s command timeout, and
    the simulator stepped 415 steps with zero torque; the cause (the designer late with a redesign beside a second
    graph) is not established."""
    rep, err = procs.run_up("--world", "model=mujoco,fluid=ellipsoid,head=planar", "--speed-loop", "--duration", "20")
    s = rep["simulator"]
    assert s["model"] == "mujoco" and s["mujoco"]["fluid"] == "ellipsoid" and s["mujoco"]["head"] == "planar"
    assert s["steps"] == 4000 and s["rejected"] == 0 and s["missing"] == 0, err[-4000:]
    avg, ref = rep["average_speed_whole_cycles"], rep["offline_whole_cycles"]
    assert abs(avg / ref - 1) < 1e-6, (avg, ref)
    x, y, yaw = s["head_pose"]
    assert x > 1.0 and abs(y) < 1e-4 and abs(yaw) < 1e-4 and s["chain_asymmetry"] < 1e-4
    loop = rep["speed_loop"]
    # MuJoCo's water drags ~15 × harder along a link than the paper's: far short of 0.3 m/s, the loop climbs the
    # amplitude knob (at most MAX_ALPHA_STEP an update: in 20 s not yet to its path's end, where test_mujoco.py's
    # 40 s offline run says "out of reach") and says how far short it is
    assert not loop["on_target"] and loop["measured_speed"] < 0.2 and loop["knob"] == "amplitude"
    assert loop["alpha"] > 1.6 and "converging" in loop["message"], loop  # from the design's α 1.17 rad
