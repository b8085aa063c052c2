"""``fliptail up``: start the simulator, controller and designer as separate processes.

A plain Python entry script, since launch is not pip-installable. It gives the children the
graph's ROS_DOMAIN_ID and localhost discovery (:func:`~fliptail_control.app.config.graph_environment`),
runs a scenario of timed designer changes, prints a live line, and stops every child cleanly on
Ctrl-C or SIGTERM. A child that dies stops the rest, and the script exits non-zero naming it.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from fliptail_control.app import output
from fliptail_control.app.config import (
    Scenario,
    ScenarioStep,
    check_steps_fit,
    config_dir,
    graph_environment,
    load_parameters,
    load_scenario,
    parse_world,
    pop_due,
    world_body,
)
from fliptail_control.app.processes import Children, node_command
from fliptail_control.app.report import UpReport, offline_reference, report_lines, segments_of
from fliptail_control.policy.requests import DEFAULTS
from fliptail_sim import wire
from fliptail_sim.validation import ConfigError, FliptailError, in_range, integer

if TYPE_CHECKING:
    from fliptail_control.app.monitor import Monitor

#: The nodes of the graph: name -> module run with ``python -m``.
NODE_MODULES: dict[str, str] = {
    "designer": "fliptail_control.ros.designer_node",
    "controller": "fliptail_control.ros.controller_node",
    "simulator": "fliptail_sim.ros.simulator_node",
    "recorder": "fliptail_control.ros.recorder_node",
}
#: Periods before the final window at which the monitor starts reading the joints and the head speed: discovery takes
#: a while, and the whole-cycle average of the last 10 periods needs the cycles before them (a world's gait may be slower).
EARLY_JOINT_PERIODS = 12.0
#: Children ``--respawn`` may name, and how often each may be restarted in one run.
RESPAWNABLE = ("controller", "designer")
MAX_RESPAWNS = 5
#: The order in which ``up`` stops its children: the clock first, the recorder (closing the bag) last.
STOP_ORDER = ("simulator", "controller", "designer", "recorder")


@dataclass(frozen=True)
class UpOptions:
    """What ``fliptail up`` is asked to do (the command line's options, typed)."""

    params: Path | None = None
    duration: float | None = None
    scenario: Path | None = None
    domain_id: int | None = None
    mode: str | None = None
    control_rate: float | None = None
    seed: int | None = None
    model: str | None = None
    quiet: bool = False
    offline: bool = True
    json: bool = False
    record: Path | None = None
    overwrite: bool = False
    report: Path | None = None
    world: str | None = None  # key=value pairs or a YAML file: the simulated body, where it differs from the model
    speed_loop: bool = False
    respawn: tuple[str, ...] = ()  # children restarted, with the same command line, when they die


class Progress:
    """Whether the simulation still advances: sim time unchanged for ``stall_after`` wall seconds, outside a hold of
    ``up``'s own, is a stall (the simulator's own holds expire after its ``hold_timeout``)."""

    def __init__(self, stall_after: float, start_after: float = 120.0) -> None:
        self.stall_after = stall_after
        self.start_after = start_after  # t = 0 until every reader is matched: start-up takes longer
        self.last_t = 0.0
        self.since = time.monotonic()

    def stalled(self, t: float, held: bool) -> float | None:
        """Seconds of wall time the sim time has not advanced (outside holds), once that passes ``stall_after``; else None."""
        now = time.monotonic()
        if t != self.last_t:
            self.last_t, self.since = t, now
            return None
        waited = now - self.since
        allowed = self.start_after if t == 0.0 else self.stall_after
        return waited if waited > allowed and not held else None


def newer_design(mon: Monitor, count: int) -> bool:
    """Whether a design newer than the ``count``-th has come."""
    return mon.design.count > count


class _Output:
    """Human lines go to stdout, or to stderr when stdout carries the one JSON document."""

    def __init__(self, options: UpOptions) -> None:
        self.stream = sys.stderr if options.json else sys.stdout
        self.live = not options.quiet
        self.tty = self.stream.isatty() and self.live
        self._last = 0.0
        self._mid_line = False  # a live line is on screen without its newline

    def say(self, line: str) -> None:
        self.end_live()
        print(line, file=self.stream, flush=True)

    def live_line(self, make: Callable[[], str | None]) -> None:
        now = time.monotonic()
        if not self.live or now - self._last < (0.5 if self.tty else 5.0):
            return
        line = make()
        if line is None:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r" + line)
            self.stream.flush()
            self._mid_line = True
        else:
            print(line, file=self.stream, flush=True)

    def end_live(self) -> None:
        if self._mid_line:
            self.stream.write("\n")
            self._mid_line = False


#: wall seconds a Ctrl-C or SIGTERM may take to end ``up``: the children's stop (at most ~25 s) and the teardown
STOP_DEADLINE = 40.0


def leave_blocked_stop(code: int) -> None:
    """End the process with ``code`` when the teardown after a Ctrl-C or SIGTERM has not ended in STOP_DEADLINE:
    say so in one line, and write every thread's stack to a file named in it (what blocked is then on record)."""
    import faulthandler
    import tempfile

    path = Path(tempfile.gettempdir()) / f"fliptail-up-teardown-{os.getpid()}.txt"
    try:
        with path.open("w") as fh:
            faulthandler.dump_traceback(file=fh, all_threads=True)
        where = f"; every thread's stack is in {path}"
    except OSError as exc:
        where = f" (the threads' stacks could not be written: {exc})"
    print(f"fliptail up: the teardown had not ended {STOP_DEADLINE:g} s after the stop; leaving with exit {code}{where}",
          file=sys.stderr)
    sys.stderr.flush()
    os._exit(code)


def live_text(started: bool, t: float, v: float, average: float, target: float | None, note: str = "") -> str | None:
    """The live line; none before the simulator's first status, and no NaN for what is not known yet; ``note`` last."""
    if not started:
        return None
    avg = f"{average:.4f} m/s" if math.isfinite(average) else "not yet (under 10 periods)"
    tgt = f"{target:.4f} m/s" if target is not None and math.isfinite(target) else "not known yet"
    speed = f"{v:+.4f} m/s" if math.isfinite(v) else "no state yet"
    return f"t = {t:7.2f} s   v = {speed}   average over 10 periods {avg}   target {tgt}" + (f"   {note}" if note else "")


def foreign_hold(values: Mapping[str, Any], sent: Mapping[str, float] | None) -> str:
    """The note for a hold ``up`` did not ask for (the simulator's ``hold_at`` is not the one up sent), or ""."""
    if not values.get("held") or float(values.get("hold_at", 0.0)) == float((sent or {}).get("hold_at", 0.0)):
        return ""
    return (f"HELD at t = {float(values.get('sim_time', math.nan)):.2f} s by a hold_at up did not set "
            f"({float(values.get('held_for', 0.0)):.0f} s; released after hold_timeout)")


def merged_steps(first: Mapping[str, Any], then: Mapping[str, Any]) -> dict[str, Any]:
    """Two steps applied at one instant as one segment: the later request of a kind replaces the earlier (a speed
    replaces a κ_eff request and the other way round)."""
    merged = dict(first)
    if "target_speed" in then:
        merged.pop("target_kappa_eff", None)
    if "target_kappa_eff" in then:
        merged.pop("target_speed", None)
    return merged | dict(then)


#: Wall seconds ``up`` waits for the designer's first design (its start and its first design take a few seconds).
DESIGN_WAIT = 30.0


class GraphUnreachable(FliptailError):
    """``up`` cannot hear its own children: a one-line refusal (exit 2), not a traceback."""


def no_design_reason(waited: float, env: Mapping[str, str]) -> str:
    """Why no design arrived, as likely as can be told from the environment the children run in."""
    peers = env.get("ROS_STATIC_PEERS", "").strip()
    setting = f"ROS_AUTOMATIC_DISCOVERY_RANGE={env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')}" + (
        f", ROS_STATIC_PEERS={peers}" if peers else "")
    return (f"the designer ({wire.DESIGNER_NODE}) published no design on {wire.DESIGNER_NODE}/natural_oscillation within "
            f"{waited:g} s while its process runs: this process cannot hear the graph's nodes, most likely the discovery "
            f"settings ({setting}, ROS_DOMAIN_ID={env.get('ROS_DOMAIN_ID', '')}) or a blocked loopback or shared memory")


def _fail(text: str, code: int) -> int:
    """A run that ends badly: one line on stderr, and the --json document says the same."""
    print(text, file=sys.stderr, flush=True)
    output.error(text, code)
    return code


def second_terminal(domain: int, discovery: str) -> list[str]:
    """What ``up`` prints first: the ROS domain of the graph and the exact lines that reach it from another terminal."""
    env = f"ROS_DOMAIN_ID={domain} ROS_AUTOMATIC_DISCOVERY_RANGE={discovery}"
    return [f"fliptail up: the graph runs on ROS domain {domain} (discovery {discovery}); from a second terminal:",
            f"    {env} fliptail set-speed 0.26",
            f"    {env} ros2 param set {wire.DESIGNER_NODE} target_speed 0.26"]


def up(options: UpOptions, environ: Mapping[str, str] | None = None) -> int:
    """Run the stack; see ``fliptail up --help``. Returns the exit status."""
    import rclpy

    from fliptail_control.app.monitor import Holds, Monitor
    from fliptail_sim.ros.spinning import shutdown

    params_file = options.params or config_dir() / "fliptail.yaml"
    settings = load_parameters(params_file, wire.DESIGNER_NODE)
    for key, value in DEFAULTS.items():
        settings.setdefault(key, value)
    sim = load_parameters(params_file, wire.SIMULATOR_NODE)
    scenario = load_scenario(options.scenario) if options.scenario else Scenario()
    duration = in_range("--duration", options.duration if options.duration is not None else (scenario.duration or 60.0),
                        0.0, 1e7, "simulated s", ConfigError, lo_open=True)
    check_steps_fit(scenario, duration)
    unknown = sorted(set(options.respawn) - set(RESPAWNABLE))
    if unknown:
        raise ConfigError(f"--respawn names {', '.join(unknown)}; it may name {', '.join(RESPAWNABLE)} (the simulator is the clock)")
    if options.record and options.record.exists() and not options.overwrite:
        raise ConfigError(f"{options.record} exists; refusing to overwrite it (pass --overwrite)")
    graph = graph_environment(os.environ if environ is None else environ, options.domain_id)
    out = _Output(options)
    for w in graph.warnings:
        print(f"fliptail up: warning: {w}", file=sys.stderr)
    if out.live:
        for line in second_terminal(graph.domain, graph.discovery):
            out.say(line)

    sim_over: dict[str, Any] = {"duration": float(duration)}
    if options.mode:
        sim_over["mode"] = options.mode
    if options.control_rate is not None:  # the simulator's control_period: 1e-4 .. 1 s
        sim_over["control_period"] = 1.0 / in_range("--control-rate", options.control_rate, 1.0, 1e4, "Hz", ConfigError)
    if options.seed is not None:
        sim_over["seed"] = integer("--seed", options.seed, 0, 2**31 - 1, ConfigError)
    world = parse_world(options.world) if options.world else {}
    if options.model:
        if world.get("model", options.model) != options.model:
            raise ConfigError(f"--model {options.model} and --world model={world['model']} disagree; give one")
        world["model"] = options.model
    world_body(settings, world)  # refused here, with the reason, if the world is not a body or has other links
    sim_over.update(world)
    sim.update(sim_over)
    lockstep = sim.get("mode", "lockstep") == "lockstep"
    pending = list(scenario.steps)  # the designer takes every step as it is (a κ_eff request included)

    children = Children(graph.env)
    common = ["--params-file", str(params_file)]
    tmp = tempfile.mkdtemp(prefix="fliptail-up-")
    designer_args = list(common)
    designer_over: dict[str, Any] = {k: sim_over[k] for k in ("control_period",) if k in sim_over}  # it designs within
    if options.speed_loop:  # on from t = 0; the barrier keeps lockstep redesigns at their instants (realtime has none)
        designer_over.update(speed_loop=True, redesign_barrier=lockstep)
    if designer_over:
        designer_file = Path(tmp) / "designer.yaml"
        designer_file.write_text(yaml.safe_dump({wire.DESIGNER_NODE: {"ros__parameters": designer_over}}))
        designer_args += ["--params-file", str(designer_file)]
    # Python's own Ctrl-C handling (KeyboardInterrupt), so the children are stopped in order
    import rclpy.signals

    context = rclpy.context.Context()
    rclpy.init(args=[], context=context, domain_id=graph.domain, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", graph.discovery)  # this process's own discovery, like its children's
    stopping: dict[str, int | None] = {"sig": None}
    respawns: dict[str, int] = {}

    def on_term(signum: int, _frame: object) -> None:
        stopping["sig"] = signum
        raise KeyboardInterrupt

    # Ctrl-C is ours whatever the parent left us: a SIGINT inherited as ignored or blocked would never reach us
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    signal.signal(signal.SIGINT, signal.default_int_handler)
    old = signal.signal(signal.SIGTERM, on_term)
    code = 0
    mon: Monitor | None = None
    applied: list[tuple[float, ScenarioStep]] = []
    seg_averages: list[float] = []
    record = options.record
    key_hex = graph.env[wire.COMMAND_KEY_ENV]
    try:
        wire.write_run_key(graph.domain, key_hex)  # so that fliptail status can tell the graph's own messages
    except OSError as exc:
        print(f"fliptail up: warning: the run's key could not be left for fliptail status ({exc})", file=sys.stderr)
    try:
        mon = Monitor(context, wire.command_key(graph.env))
        # with a recorder the controller's commands have two readers: open only when both are matched
        children.start("designer", node_command(NODE_MODULES["designer"], designer_args))
        children.start("controller", node_command(NODE_MODULES["controller"],
                                                  [*common, "-p", f"wait_for_command_readers:={2 if record else 1}"]))
        readers = 1  # the controller (this monitor reads the joints only for the final window)
        if record:
            children.start("recorder", node_command(NODE_MODULES["recorder"], [
                "-p", f"bag:={record}", "-p", "use_sim_time:=true", "-p", f"overwrite:={str(options.overwrite).lower()}"]))
            readers += 1
        sim_over["wait_for_subscribers"] = readers  # lockstep starts when every reader is matched: nothing is lost
        sim_over["wait_for_velocity_readers"] = readers + (1 if options.speed_loop else 0)  # the designer's speed loop
        # scenario steps at t = 0 go in before the first step of the simulation
        for step in pop_due(pending, 0.0):
            ok, why = mon.set_designer(step.values, timeout=60.0)
            if not ok:
                raise ConfigError(f"scenario step at t = 0 refused: {why}")
            applied.append((0.0, step))
        if not mon.spin_until(lambda: mon is not None and (mon.design.msg is not None or children.dead() is not None),
                              DESIGN_WAIT):
            raise GraphUnreachable(no_design_reason(DESIGN_WAIT, graph.env))
        if mon.design.msg is None and (dead := children.dead()) is not None:
            raise GraphUnreachable(f"the {dead[0]} exited with status {dead[1]} before the graph started (its own error "
                                   "is above)")
        runs = Holds(duration, lockstep, pending)
        runs.design_changed(mon)
        if runs.joint_time <= 0.0:
            mon.watch_joints()  # a run shorter than the final window: read the joints throughout
            runs.joints_ready = True
            # a reader before t = 0 counts among the matched ones the simulator starts on: count it, so that it
            # does not stand in for the recorder's
            sim_over["wait_for_subscribers"] = int(sim_over["wait_for_subscribers"]) + 1
            sim_over["wait_for_velocity_readers"] = int(sim_over["wait_for_velocity_readers"]) + 1
        runs.sent = runs.sim_parameters(mon)
        sim_over.update(status_period=0.2, **runs.sent)
        # Node-specific entries of the file outrank a wildcard ``-p``: overrides go in a second file under the node's name.
        override = Path(tmp) / "overrides.yaml"
        override.write_text(yaml.safe_dump({wire.SIMULATOR_NODE: {"ros__parameters": sim_over}}))
        children.start("simulator", node_command(NODE_MODULES["simulator"], [*common, "--params-file", str(override)]))
        seen_design = mon.design.count

        def follow_design() -> None:
            """Take up a new design (a scenario step or a set-speed call): window and holds follow it."""
            nonlocal seen_design
            assert mon is not None
            if mon.design.count != seen_design:
                seen_design = mon.design.count
                if runs.design_changed(mon):
                    runs.sync(mon)

        def live() -> str | None:
            assert mon is not None
            return live_text(mon.values().get("sim_time") is not None, mon.t, mon.v, mon.average,
                             mon.design_values().get("target_speed"), foreign_hold(mon.values(), runs.sent))

        watch = Progress(stall_after=2 * float(sim.get("hold_timeout", 60.0)) + 10.0)
        while True:
            mon.spin_once(0.05)
            dead = children.dead()
            if dead is not None:
                name, status = dead
                if name == "simulator" and status == 0:
                    mon.spin_until(lambda: mon is not None and mon.t >= duration - 1e-9, 5.0)
                    if mon.t < duration - 1e-9:
                        out.end_live()
                        code = _fail(f"fliptail up: the simulator ended at t = {mon.t:.3f} s, before the requested "
                                     f"{duration:g} s; stopping the others", 1)
                    break
                if name in options.respawn and status != 0 and respawns.get(name, 0) < MAX_RESPAWNS:
                    respawns[name] = respawns.get(name, 0) + 1
                    out.say(f"[t = {mon.t:7.2f} s] the {name} exited with status {status}: respawned with the same command line "
                            f"({respawns[name]} of at most {MAX_RESPAWNS})")
                    children.restart(name)
                    continue
                out.end_live()
                code = _fail(f"fliptail up: the {name} exited with status {status}; stopping the others", 1)
                break
            failure = mon.values().get("failure")
            if failure:
                out.end_live()
                code = _fail(f"fliptail up: the simulation diverged: {failure}", 3)
                break
            follow_design()
            t = mon.t
            stalled = watch.stalled(t, mon.held)
            if stalled is not None:
                out.end_live()
                code = _fail(f"fliptail up: the simulator has not advanced for {stalled:.0f} s of wall time at t = {t:.3f} "
                             "s; stopping the graph", 1)
                break
            if mon.joint_sub is None and t > 0.0 and t >= runs.joint_time - EARLY_JOINT_PERIODS * runs.period:
                mon.watch_joints()  # discovered while the loop runs on, so that the hold at joint_time is short
            if not lockstep or (mon.held and t != runs.handled):  # lockstep acts only at a hold, at exactly its time
                acted = False
                if not runs.joints_ready and t >= runs.joint_time - (0.0 if lockstep else 1.0):
                    mon.watch_joints()
                    mon.spin_until(lambda: mon is not None and mon.joint_sub.get_publisher_count() > 0, 10.0)
                    runs.joints_ready = True
                    acted = True
                for step in pop_due(pending, t):  # every step due now, in order (two may share a time)
                    seg_average = mon.average  # the ending segment's last 10 periods
                    count = mon.design.count
                    ok, why = mon.set_designer(step.values)
                    out.say(f"[t = {t:7.2f} s] scenario step at {step.t:g} s: {step.values} "
                            + ("accepted" if ok else f"REFUSED: {why}"))
                    if ok:
                        if applied and applied[-1][0] == t:  # the same time as the last one: the same segment
                            applied[-1] = (t, ScenarioStep(t, merged_steps(applied[-1][1].values, step.values)))
                        else:
                            applied.append((t, step))
                            seg_averages.append(seg_average)
                        mon.spin_until(partial(newer_design, mon, count), 10.0)
                    acted = True
                follow_design()  # after every step due now: its sync must not release the hold between two of them
                if lockstep:
                    runs.handled = t
                    runs.sync(mon)  # release the hold
                elif acted:
                    runs.sync(mon)
            out.live_line(live)
        out.end_live()
        if code == 0:
            mon.spin_until(lambda: mon is not None and mon.values().get("sim_time") is not None and mon.t >= duration - 1e-9, 5.0)
            mon.spin_for(0.5)
            report = final_report(mon, settings, sim, duration, scenario, applied, seg_averages, options, graph.domain)
            for line in report_lines(report, float(sim["control_period"])):
                out.say(line)
            text = json.dumps(report, indent=2, allow_nan=True)
            if options.report:
                options.report.write_text(text + "\n")
            if options.json:
                output.emit(report)
    except KeyboardInterrupt:
        if stopping["sig"] is None:
            print("\nfliptail up: interrupted; stopping every node", file=sys.stderr)
        code = 130 if stopping["sig"] is None else 143
    finally:
        import threading

        deadline = threading.Timer(STOP_DEADLINE, leave_blocked_stop, (code,))  # a stop must end: if teardown blocks
        deadline.daemon = True
        if code in (130, 143):
            deadline.start()
        children.stop(order=STOP_ORDER)
        shutil.rmtree(tmp, ignore_errors=True)
        wire.remove_run_key(graph.domain, key_hex)
        signal.signal(signal.SIGTERM, old)
        if mon is not None:
            mon.close()
        shutdown(context)
        deadline.cancel()
    return code


def final_report(mon: Monitor, settings: dict[str, Any], sim: dict[str, Any], duration: float, scenario: Scenario,
                 applied: list[tuple[float, ScenarioStep]], seg_averages: list[float], options: UpOptions,
                 domain: int) -> UpReport:
    """The end-of-run report: speeds, design, simulator counters, joint errors, segments and the offline reference."""
    dv = mon.design_values()
    avg = mon.average
    report: UpReport = {
        "sim_time": mon.t, "duration": duration, "average_speed_last_10_periods": avg,
        "average_speed_whole_cycles": mon.whole_cycle_average(10),
        "target_speed": dv.get("target_speed"), "design": dv, "simulator": mon.values(),
        "joint_errors": mon.joint_errors() if dv else None,
        "domain_id": domain, "model": dv.get("body"), "world": mon.values().get("world"), "speed_loop": dv.get("speed_loop"),
    }
    if not scenario.steps and options.offline:
        world: dict[str, Any] = {k: sim[k] for k in ("m_o", "l_o", "mu_n", "mu_t", "kappa", "n") if k in sim}
        report["offline_closed_loop_speed"], report["offline_whole_cycles"] = offline_reference(
            settings, sim, duration, world, options.speed_loop)
    if applied:
        report["segments"] = segments_of(settings, applied, [*seg_averages, avg], mon.t)
    return report
