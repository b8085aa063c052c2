"""``fliptail up``: start the simulator, controller and designer as separate processes.

A plain Python entry script, since launch is not pip-installable. It gives the children a
private discovery range (localhost) and a chosen ROS_DOMAIN_ID, runs a scenario of timed
designer changes, prints a live line, and stops every child cleanly on Ctrl-C or SIGTERM. A
child that dies stops the rest, and the script exits non-zero naming it.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

NODES = (
    ("designer", "fliptail_control.ros.designer_node"),
    ("controller", "fliptail_control.ros.controller_node"),
    ("simulator", "fliptail_sim.ros.simulator_node"),
)


def config_dir() -> Path:
    """config/ of the source tree, or share/fliptail/config of an install."""
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("fliptail")) / "config"
    except Exception:
        return Path(sys.prefix) / "share" / "fliptail" / "config"


def load_parameters(path: Path, node: str) -> dict[str, object]:
    """The parameters a node gets from a ROS parameter file (``/**`` then the node's own key)."""
    data = yaml.safe_load(path.read_text()) or {}
    out: dict[str, object] = {}
    for key in ("/**", node, node.lstrip("/")):
        out.update((data.get(key) or {}).get("ros__parameters", {}))
    return out


@dataclass
class Scenario:
    duration: float | None
    steps: list[dict[str, object]] = field(default_factory=list)


def load_scenario(path: Path) -> Scenario:
    data = yaml.safe_load(path.read_text()) or {}
    steps = sorted((dict(s) for s in data.get("steps", [])), key=lambda s: float(s["t"]))
    for s in steps:
        t = float(s["t"])
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"scenario step time must be ≥ 0 s, got {s['t']!r}")
    dur = data.get("duration")
    return Scenario(None if dur is None else float(dur), steps)


def resolve_step(step: dict[str, object], settings: dict[str, object]) -> dict[str, object]:
    """Designer parameters for a scenario step; ``kappa_eff`` becomes Fig. 7's speed at that κ."""
    values = {k: v for k, v in step.items() if k not in ("t", "kappa_eff")}
    if "kappa_eff" in step:
        from fliptail_control.theory.design import design_at_stiffness
        from fliptail_sim.fliptail import FliptailParameters

        body = FliptailParameters.from_mapping(settings)
        alpha = float(values.get("alpha", settings["alpha"]))  # type: ignore[arg-type]
        d = design_at_stiffness(body, float(step["kappa_eff"]), alpha, method=str(settings.get("method", "exact")))  # type: ignore[arg-type]
        values["target_speed"] = d.oscillation.v_o
        values.setdefault("strategy", "stiffness")
    for k, v in values.items():
        if isinstance(v, int) and not isinstance(v, bool) and k != "n":
            values[k] = float(v)
    return values


class Children:
    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, module: str, args: list[str]) -> None:
        cmd = [sys.executable, "-m", module, "--ros-args", *args]
        self.procs[name] = subprocess.Popen(cmd, env=self.env, start_new_session=True)

    def dead(self) -> tuple[str, int] | None:
        for name, p in self.procs.items():
            rc = p.poll()
            if rc is not None:
                return name, rc
        return None

    def stop(self, grace: float = 5.0, order: tuple[str, ...] = ()) -> None:
        """SIGINT, then SIGTERM, then SIGKILL to every live child; children named in ``order`` go in that order."""
        for name in order:
            p = self.procs.get(name)
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
                try:
                    p.wait(timeout=grace)
                except subprocess.TimeoutExpired:
                    pass
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in self.procs.values() if p.poll() is None]
            if not alive:
                return
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + grace
            while time.monotonic() < end and any(p.poll() is None for p in alive):
                time.sleep(0.05)


class Monitor:
    """A small node in the entry script: follows the simulator's status and the design.

    It reads no high-rate topic for most of the run (a third reader of every state would slow the
    lockstep loop by about a fifth): speeds and averages come from the simulator's ``~/status``, whose
    averaging window the monitor keeps at 10 periods of the current design. Only for the final
    10 periods does it subscribe to the joint states, to compare the joints with the design.
    """

    def __init__(self) -> None:
        import rclpy
        from rclpy.node import Node

        from fliptail_control.ros.graph_client import DESIGN_TOPIC, SIM_STATUS, Latest
        from fliptail_sim.ros import plumbing as rc

        self.node = Node("up_monitor", namespace=rc.NS)
        # the joints (final window only) on a fast lane; ``rclpy.spin_once(node)`` elsewhere shares its executor
        self.lane = rc.FastLane(self.node, (rc.JOINT_STATES,), executor=rclpy.get_global_executor())
        self.design = Latest(self.node, DESIGN_TOPIC)
        self.status = Latest(self.node, SIM_STATUS)
        self.joints: deque[tuple[float, list[float]]] = deque(maxlen=200_000)
        self.joint_sub = None
        self._decoded: tuple[int, dict[str, object]] = (0, {})

    def values(self) -> dict[str, object]:
        """The last status, decoded once per message."""
        from fliptail_control.ros.graph_client import decode_status

        if self._decoded[0] != self.status.count:
            self._decoded = (self.status.count, decode_status(self.status.msg))  # type: ignore[arg-type]
        return self._decoded[1]

    def _num(self, key: str) -> float:
        try:
            return float(self.values().get(key, "nan"))  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return float("nan")

    @property
    def t(self) -> float:
        t = self._num("sim_time")
        return 0.0 if math.isnan(t) else t

    @property
    def v(self) -> float:
        return self._num("speed")

    @property
    def average(self) -> float:
        """The simulator's average speed over its window (x_o difference over the window: exact mean of v)."""
        return self._num("average_speed")

    @property
    def held(self) -> bool:
        return self.values().get("held") == "True"

    def watch_joints(self) -> None:
        from sensor_msgs.msg import JointState

        from fliptail_sim.ros import plumbing as rc

        if self.joint_sub is None:
            self.joint_sub = rc.subscription(self.node, JointState, rc.JOINT_STATES, self._on_joints, rc.STREAM_QOS)

    def _on_joints(self, msg) -> None:
        self.joints.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, list(msg.position)))

    def joint_errors(self, design: dict[str, object]) -> dict[str, list[float]] | None:
        """Amplitude (%) and phase (deg) error of each joint over the last 10 periods against the design.

        None when the received joint states do not cover the last 10 periods.
        """
        from fliptail_control.analysis.steady_state import dominant_frequency, fit_harmonic, last_periods, profile_errors

        if len(self.joints) < 10:
            return None
        t = np.array([j[0] for j in self.joints])
        th = np.array([j[1] for j in self.joints])
        omega = float(design["omega"])  # type: ignore[arg-type]
        try:
            w = last_periods(t, 2 * math.pi / omega, 10)
        except ValueError:
            return None
        fit = fit_harmonic(t[w], th[w], dominant_frequency(t[w], th[w, -1], omega))  # at the measured frequency
        amp, ph = profile_errors(fit, np.radians(design["amplitudes_deg"]), np.radians(design["phases_deg"]))
        return {"amplitude_error_pct": amp.tolist(), "phase_error_deg": ph.tolist()}

    def design_values(self) -> dict[str, object] | None:
        from fliptail_control.ros.graph_client import decode_design

        return None if self.design.msg is None else decode_design(self.design.msg)

    def period(self) -> float:
        dv = self.design_values() or {}
        return float(dv.get("period_s", float("nan")))  # type: ignore[arg-type]


class Holds:
    """Where a lockstep run pauses (the simulator's ``hold_at``): at each scenario step, so that it takes
    effect at exactly its time, and one period before the final 10, where the monitor starts reading
    the joints. Also keeps the simulator's averaging window at 10 periods of the current design."""

    def __init__(self, duration: float, lockstep: bool, pending: list[dict[str, object]]) -> None:
        self.duration = duration
        self.lockstep = lockstep
        self.pending = pending  # the scenario steps still to come (the caller pops them)
        self.period = float("nan")
        self.joint_time = 0.0
        self.handled = -1.0  # sim time of the last hold dealt with
        self.sent: dict[str, float] | None = None

    def design_changed(self, mon: Monitor) -> None:
        self.period = mon.period()
        self.joint_time = self.duration - 11 * self.period

    def next_hold(self, mon: Monitor) -> float:
        if not self.lockstep:
            return 0.0
        times = [float(self.pending[0]["__t"])] if self.pending else []  # type: ignore[arg-type]
        if mon.joint_sub is None and self.joint_time > 0.0:
            times.append(self.joint_time)
        times = [t for t in times if t > self.handled + 1e-9]
        return min(times) if times else 0.0

    def sim_parameters(self, mon: Monitor) -> dict[str, float]:
        return {"average_window": 10 * self.period, "hold_at": self.next_hold(mon)}

    def sync(self, mon: Monitor) -> None:
        from fliptail_control.ros.graph_client import SIMULATOR, set_node_parameters

        vals = self.sim_parameters(mon)
        if vals != self.sent:
            ok, why = set_node_parameters(mon.node, SIMULATOR, vals, timeout=30.0)
            if not ok:
                raise RuntimeError(f"could not set the simulator's {vals}: {why}")
            self.sent = vals


def offline_reference(settings: dict[str, object], sim: dict[str, object], duration: float) -> float:
    """The offline closed loop's average speed over the last 10 periods, same settings and seed."""
    from fliptail_control.analysis.steady_state import window_mean
    from fliptail_control.offline.closed_loop import simulate
    from fliptail_control.ros.settings import SETTINGS
    from fliptail_control.ros.settings import design_from_values as dfv
    from fliptail_sim.fliptail import FliptailParameters
    from fliptail_sim.plant import BilinearPlant, random_initial_state

    body = FliptailParameters.from_mapping(settings)
    d = dfv(body, {k: settings[k] for k in SETTINGS})
    x0 = random_initial_state(body.n, int(sim.get("seed", 0)))  # type: ignore[arg-type]
    tr = simulate(BilinearPlant(body.model()), d.law(), x0, duration, float(sim["control_period"]), float(sim["plant_step"]))  # type: ignore[arg-type]
    return window_mean(tr.t, tr.v, tr.t[-1], 10 * d.oscillation.period)


def up(args) -> int:
    """Run the stack; see ``fliptail up --help``."""
    import rclpy
    import rclpy.signals

    from fliptail_control.ros.graph_client import set_designer_parameters, spin_until
    from fliptail_control.theory.design import DEFAULT_KAPPA_RANGE

    params_file = Path(args.params) if args.params else config_dir() / "fliptail.yaml"
    if not params_file.is_file():
        raise ValueError(f"parameter file {params_file} does not exist")
    scenario = load_scenario(Path(args.scenario)) if args.scenario else Scenario(None)
    duration = args.duration if args.duration is not None else (scenario.duration or 60.0)
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"--duration must be > 0 simulated seconds, got {duration}")
    if not 0 <= args.domain_id <= 232:
        raise ValueError(f"--domain-id must be in 0..232, got {args.domain_id}")
    settings = load_parameters(params_file, "/fliptail/designer")
    settings.setdefault("kappa_min", DEFAULT_KAPPA_RANGE[0])
    settings.setdefault("kappa_max", DEFAULT_KAPPA_RANGE[1])
    sim = load_parameters(params_file, "/fliptail/simulator")
    sim_over = {"duration": float(duration)}
    if args.mode:
        sim_over["mode"] = args.mode
    if args.control_rate:
        sim_over["control_period"] = 1.0 / args.control_rate
    if args.seed is not None:
        sim_over["seed"] = args.seed
    if getattr(args, "model", None):
        sim_over["model"] = args.model
    sim.update(sim_over)
    pending = [resolve_step(s, settings) | {"__t": float(s["t"])} for s in scenario.steps]

    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"], ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    children = Children(env)
    common = ["--params-file", str(params_file)]
    # Python's own Ctrl-C handling (KeyboardInterrupt), so the children are stopped in order
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stopping = {"sig": None}

    def on_term(signum, _frame) -> None:
        stopping["sig"] = signum
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, on_term)
    tty = sys.stdout.isatty() and not args.quiet
    code = 0
    mon = None
    tmp: str | None = None
    segments: list[tuple[float, dict[str, object]]] = []
    seg_averages: list[float] = []
    record = getattr(args, "record", None)
    if record and Path(record).exists() and not args.overwrite:
        raise ValueError(f"{record} exists; refusing to overwrite it (pass --overwrite)")
    try:
        mon = Monitor()
        for name, module in NODES[:2]:
            # with a recorder the controller's commands have two readers: open only when both are matched
            children.start(name, module, [*common, "-p", f"wait_for_command_readers:={2 if record else 1}"]
                           if name == "controller" else common)
        readers = 1  # the controller (this monitor reads the joints only for the final window)
        if record:
            children.start("recorder", "fliptail_control.ros.recorder_node",
                           ["-p", f"bag:={record}", "-p", "use_sim_time:=true", "-p", f"overwrite:={str(args.overwrite).lower()}"])
            readers += 1
        sim_over["wait_for_subscribers"] = readers  # lockstep starts when every reader is matched: nothing is lost
        # scenario steps at t = 0 go in before the first step of the simulation
        while pending and pending[0]["__t"] <= 0.0:
            step = pending.pop(0)
            ok, why = set_designer_parameters(mon.node, {k: v for k, v in step.items() if k != "__t"}, timeout=60.0)
            if not ok:
                raise ValueError(f"scenario step at t = 0 refused: {why}")
            segments.append((0.0, {k: v for k, v in step.items() if k != "__t"}))
        if not spin_until(mon.node, lambda: mon.design.msg is not None, 60.0):
            raise RuntimeError("the designer published no design within 60 s")
        lockstep = sim.get("mode", "lockstep") == "lockstep"
        runs = Holds(duration, lockstep, pending)
        runs.design_changed(mon)
        if runs.joint_time <= 0.0:
            mon.watch_joints()  # a run shorter than the final window: read the joints throughout
        runs.sent = runs.sim_parameters(mon)
        sim_over.update(status_period=0.2, **runs.sent)
        # Node-specific entries of the file outrank a wildcard ``-p``: overrides go in a second file under the node's name.
        tmp = tempfile.mkdtemp(prefix="fliptail-up-")
        override = Path(tmp) / "overrides.yaml"
        override.write_text(yaml.safe_dump({"/fliptail/simulator": {"ros__parameters": sim_over}}))
        children.start("simulator", NODES[2][1], [*common, "--params-file", str(override)])
        last_print = 0.0
        seen_design = mon.design.count

        def follow_design() -> None:
            """Take up a new design (a scenario step or a set-speed call): window and holds follow it."""
            nonlocal seen_design
            if mon.design.count != seen_design:
                seen_design = mon.design.count
                runs.design_changed(mon)
                runs.sync(mon)

        while True:
            mon.lane.spin_once(0.05)
            dead = children.dead()
            if dead is not None:
                name, rc = dead
                if name == "simulator" and rc == 0:
                    break
                print(f"\nfliptail up: the {name} exited with status {rc}; stopping the others", file=sys.stderr)
                code = 1
                break
            follow_design()
            t = mon.t
            if not lockstep or (mon.held and t != runs.handled):  # lockstep acts only at a hold, at exactly its time
                acted = False
                if mon.joint_sub is None and t >= runs.joint_time - (0.0 if lockstep else 1.0):
                    mon.watch_joints()
                    spin_until(mon.node, lambda: mon.joint_sub.get_publisher_count() > 0, 10.0)
                    acted = True
                if pending and t >= pending[0]["__t"] - 1e-9:
                    step = pending.pop(0)
                    t0 = step.pop("__t")
                    seg_average = mon.average  # the ending segment's last 10 periods
                    count = mon.design.count
                    ok, why = set_designer_parameters(mon.node, step)
                    print(("\n" if tty else "") + f"[t = {t:7.2f} s] scenario step at {t0:g} s: {step} "
                          + ("accepted" if ok else f"REFUSED: {why}"))
                    if ok:
                        segments.append((t, dict(step)))
                        seg_averages.append(seg_average)
                        spin_until(mon.node, lambda c=count: mon.design.count > c, 10.0)
                        follow_design()
                    acted = True
                if lockstep:
                    runs.handled = t
                    runs.sync(mon)  # release the hold
                elif acted:
                    runs.sync(mon)
            now = time.monotonic()
            if not args.quiet and now - last_print > (0.5 if tty else 5.0):
                last_print = now
                dv = mon.design_values() or {}
                line = (f"t = {mon.t:7.2f} s   v = {mon.v:+.4f} m/s   average over 10 periods {mon.average:.4f} m/s   "
                        f"target {float(dv.get('target_speed', float('nan'))):.4f} m/s")  # type: ignore[arg-type]
                print("\r" + line, end="", flush=True) if tty else print(line, flush=True)
        if tty:
            print()
        if code == 0:
            spin_until(mon.node, lambda: mon.values().get("sim_time") is not None and mon.t >= duration - 1e-9, 5.0)
            spin_end = time.monotonic() + 0.5
            while time.monotonic() < spin_end:
                rclpy.spin_once(mon.node, timeout_sec=0.05)
            report = final_report(mon, settings, sim, duration, bool(scenario.steps), segments, seg_averages, args)
            if args.json:
                print(json.dumps(report, indent=2))
    except KeyboardInterrupt:
        if stopping["sig"] is None:
            print("\nfliptail up: interrupted; stopping every node", file=sys.stderr)
        code = 130 if stopping["sig"] is None else 143
    finally:
        children.stop(order=("simulator", "controller", "designer", "recorder"))
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        signal.signal(signal.SIGTERM, old)
        if mon is not None:
            mon.lane.close()
            mon.node.destroy_node()
        rclpy.try_shutdown()
    return code


def final_report(mon: Monitor, settings, sim, duration, has_scenario, segments, seg_averages, args) -> dict[str, object]:
    dv = mon.design_values() or {}
    avg = mon.average
    status = mon.values()
    errs = mon.joint_errors(dv) if dv else None
    report: dict[str, object] = {
        "sim_time": mon.t, "average_speed_last_10_periods": avg, "target_speed": dv.get("target_speed"),
        "design": dv, "simulator": status, "joint_errors": errs,
    }
    print(f"after {mon.t:.1f} simulated seconds: average speed over the last 10 periods {avg:.4f} m/s, "
          f"target {float(dv.get('target_speed', float('nan'))):.4f} m/s")
    if errs is not None:
        print("  joint amplitude error " + " ".join(f"{x:+.2f}" for x in errs["amplitude_error_pct"]) + " %, phase error "
              + " ".join(f"{x:+.2f}" for x in errs["phase_error_deg"]) + " deg (last 10 periods, against the design)")
    if not has_scenario and not args.no_offline:
        ref = offline_reference(settings, sim, duration)
        report["offline_closed_loop_speed"] = ref
        print(f"  offline closed loop, same control period {float(sim['control_period']) * 1e3:g} ms and seed: {ref:.4f} m/s"
              f" (difference {100 * (avg / ref - 1):+.3f} %)")
    if segments:
        from fliptail_control.ros.settings import SETTINGS, design_from_values
        from fliptail_sim.fliptail import FliptailParameters

        body = FliptailParameters.from_mapping(settings)
        vals = {k: settings[k] for k in SETTINGS}
        rows = []
        ends = [t for t, _ in segments[1:]] + [mon.t]
        for (t0, step), t1, seg_avg in zip(segments, ends, [*seg_averages, avg], strict=True):
            vals.update(step)
            d = design_from_values(body, vals)
            rows.append({"start": t0, "end": t1, "target_speed": d.target_speed, "kappa_eff": d.kappa_eff,
                         "average_speed_last_10_periods": seg_avg})
            print(f"  segment {t0:7.2f}..{t1:7.2f} s: κ_eff {d.kappa_eff:.3g}, target {d.target_speed:.4f} m/s, "
                  f"average over its last 10 periods {seg_avg:.4f} m/s")
        report["segments"] = rows
    if status:
        print(f"  simulator: {int(status.get('steps', 0))} steps, {int(status.get('rejected', 0))} rejected commands, "
              f"{int(status.get('missing', 0))} missing, {int(status.get('saturated', 0))} saturated, latency p50 "
              f"{status.get('latency_p50_ms')} ms p99 {status.get('latency_p99_ms')} ms")
    return report
