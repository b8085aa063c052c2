"""``fliptail up``: start the simulator, controller and designer as separate processes.

A plain Python entry script, since launch is not pip-installable. It gives the children the
graph's ROS_DOMAIN_ID and localhost discovery (:func:`~fliptail_control.app.config.graph_environment`),
runs a scenario of timed designer changes, prints a live line, and stops every child cleanly on
Ctrl-C or SIGTERM. A child that dies stops the rest, and the script exits non-zero naming it.

Four steps, each its own piece: the plan (:func:`~fliptail_control.app.up_plan.make_plan`: what to start, every
refusal before anything starts), the launch (:meth:`Run.launch`), the supervision (:meth:`Run.supervise`: the
loop with its exits) and the teardown (:meth:`Run.teardown`).
"""

from __future__ import annotations

import faulthandler
import json
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Mapping
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from fliptail_control.app import interrupt, output
from fliptail_control.app.config import ScenarioStep, pop_due
from fliptail_control.app.interrupt import STOPPED
from fliptail_control.app.offline_reference import offline_reference
from fliptail_control.app.processes import Children, node_command
from fliptail_control.app.report import UpReport, report_lines, segments_of
from fliptail_control.app.up_output import StallWatch, UpOutput, fail, foreign_hold, live_text
from fliptail_control.app.up_plan import (
    DESIGN_WAIT,
    MAX_RESPAWNS,
    NODE_MODULES,
    STOP_ORDER,
    GraphUnreachable,
    Plan,
    UpOptions,
    make_plan,
    no_design_reason,
    second_terminal,
    streams_read,
    twin_on,
)
from fliptail_control.policy.requests import combine_requests
from fliptail_sim import wire
from fliptail_sim.validation import ConfigError, DivergenceError

if TYPE_CHECKING:
    from rclpy.context import Context

    from fliptail_control.app.monitor import Holds, Monitor

__all__ = ["BLOCKED_GRACE", "STOP_DEADLINE", "Run", "UpOptions", "foreign_hold", "leave_blocked_stop",
           "live_text", "no_design_reason", "up"]

#: wall seconds a Ctrl-C or SIGTERM may take to end ``up``: the children's stop (at most ~25 s) and the teardown
STOP_DEADLINE = 40.0
#: ... and, past it, the seconds after which a watchdog thread of the interpreter's own (faulthandler's, which needs no
#: GIL) writes every thread's stack to stderr and ends the process with exit 1: the deadline's timer is a Python thread,
#: and a teardown blocked inside a call into the ROS client library that holds the GIL would stop it too
BLOCKED_GRACE = 10.0


def leave_blocked_stop(code: int) -> None:
    """End the process with ``code`` when the teardown after a Ctrl-C or SIGTERM has not ended in STOP_DEADLINE:
    say so in one line, and write every thread's stack to a file named in it (what blocked is then on record)."""
    import faulthandler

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


def newer_design(mon: Monitor, count: int) -> bool:
    """Whether a design newer than the ``count``-th has come."""
    return mon.design.count > count


class Run:
    """One run of the graph: its children, its monitor, the scenario steps applied, and its exits."""

    def __init__(self, plan: Plan, out: UpOutput, context: Context) -> None:
        self.plan = plan
        self.out = out
        self.context = context
        self.children = Children(plan.graph.env)
        self.tmp = tempfile.mkdtemp(prefix="fliptail-up-")
        self.key_hex = plan.graph.env[wire.COMMAND_KEY_ENV]
        self.mon: Monitor | None = None
        self.runs: Holds | None = None
        self.pending = list(plan.scenario.steps)  # the designer takes every step as it is (a κ_eff request included)
        self.applied: list[tuple[float, ScenarioStep]] = []
        self.seg_averages: list[float] = []
        self.respawns: dict[str, int] = {}
        self.seen_design = 0

    def _override_file(self, name: str, node: str, values: Mapping[str, Any]) -> str:
        """Node-specific entries of a file outrank a wildcard ``-p``: overrides go in a file under the node's name."""
        path = Path(self.tmp) / name
        path.write_text(yaml.safe_dump({node: {"ros__parameters": dict(values)}}))
        return str(path)

    # ------------------------------------------------------------------ launch
    def launch(self) -> None:
        """Start the designer, the controller (the recorder) and the simulator, its t = 0 held; apply the steps at
        t = 0, wait for the first design, then release the simulator with the design's averaging window and first
        hold: the run begins once every reader of its states is matched."""
        from fliptail_control.app.monitor import Holds, Monitor

        plan, children = self.plan, self.children
        try:
            wire.write_run_key(plan.graph.domain, self.key_hex)  # so that fliptail status can tell the graph's own messages
        except OSError as exc:
            print(f"fliptail up: warning: the run's key could not be left for fliptail status ({exc})", file=sys.stderr)
        self.mon = mon = Monitor(self.context, wire.command_key(plan.graph.env))
        common = ["--params-file", str(plan.params_file)]
        designer_args = list(common)
        if plan.designer_over:
            designer_args += ["--params-file", self._override_file("designer.yaml", wire.DESIGNER_NODE, plan.designer_over)]
        record = plan.options.record
        # with a recorder the controller's commands have two readers: open only when both are matched
        children.start("designer", node_command(NODE_MODULES["designer"], designer_args))
        # the law in a file under the node's name: the parameter file's /fliptail/controller entry outranks a -p
        law_file = self._override_file("controller.yaml", wire.CONTROLLER_NODE, plan.controller)
        children.start("controller", node_command(NODE_MODULES["controller"], [
            *common, "--params-file", law_file, "-p", f"wait_for_command_readers:={2 if record else 1}"]))
        streams = streams_read(plan.options, plan.controller)
        readers = 1 + (1 if streams else 0)  # the controller, the designer's paired streams (identification, the loop's
        # twin; this monitor reads none: the final window comes as the simulator's trail)
        if record:
            children.start("recorder", node_command(NODE_MODULES["recorder"], [
                "-p", f"bag:={record}", "-p", "use_sim_time:=true", "-p", f"overwrite:={str(plan.options.overwrite).lower()}"]))
            readers += 1
        sim_over = plan.sim_over
        sim_over["wait_for_subscribers"] = readers  # lockstep starts when every reader is matched: nothing is lost
        # the designer's loop reads the head velocity itself when it is not fed from the paired streams
        sim_over["wait_for_velocity_readers"] = readers + (1 if plan.options.speed_loop and not streams else 0)
        # the simulator imports and builds (about a second) while the designer makes its first design; it holds t = 0
        # until its hold_at is set below, when the design and the steps at t = 0 are in
        sim_over.update(status_period=0.2, start_held=True)
        children.start("simulator", node_command(NODE_MODULES["simulator"], [
            *common, "--params-file", self._override_file("overrides.yaml", wire.SIMULATOR_NODE, sim_over)]))
        for step in pop_due(self.pending, 0.0):  # scenario steps at t = 0 go in before the first step of the simulation
            ok, why = mon.set_designer(step.values, timeout=60.0)
            if not ok:
                raise ConfigError(f"scenario step at t = 0 refused: {why}")
            self.applied.append((0.0, step))
        if not self.applied and self.pending:  # the first step comes later: the run's start is a segment of its own
            self.applied.append((0.0, ScenarioStep(0.0, {})))
        if not mon.spin_until(lambda: mon.design.msg is not None or children.dead() is not None, DESIGN_WAIT):
            raise GraphUnreachable(no_design_reason(DESIGN_WAIT, plan.graph.env))
        if mon.design.msg is None and (dead := children.dead()) is not None:
            raise GraphUnreachable(f"the {dead[0]} exited with status {dead[1]} before the graph started (its own error "
                                   "is above)")
        self.runs = runs = Holds(plan.duration, plan.lockstep, self.pending)
        runs.design_changed(mon)
        runs.sent = runs.sim_parameters(mon)
        self._release_simulator(runs.sent)
        self.seen_design = mon.design.count

    def _release_simulator(self, values: dict[str, Any]) -> None:
        """Set the simulator's first averaging window and hold (and reader counts): this releases its t = 0. It is
        waited for as long as the first design (it imports while the designer designs), unless it exits."""
        assert self.mon is not None
        mon, children = self.mon, self.children
        end = time.monotonic() + DESIGN_WAIT
        while True:
            ok, why = mon.set_parameters(wire.SIMULATOR_NODE, values, timeout=max(1.0, min(10.0, end - time.monotonic())),
                                         label=f"the simulator ({wire.SIMULATOR_NODE})")
            if ok:
                return
            if (dead := children.dead()) is not None:
                raise GraphUnreachable(f"the {dead[0]} exited with status {dead[1]} before the graph started (its own "
                                       "error is above)")
            if time.monotonic() >= end or "not running" not in why:
                raise GraphUnreachable(f"could not start the simulation ({values}): {why}")

    # ------------------------------------------------------------------ supervise
    def follow_design(self) -> None:
        """Take up a new design (a scenario step or a set-speed call): window and holds follow it."""
        assert self.mon is not None and self.runs is not None
        if self.mon.design.count != self.seen_design:
            self.seen_design = self.mon.design.count
            if self.runs.design_changed(self.mon):
                self.runs.sync(self.mon)

    def live(self) -> str | None:
        """The live line now."""
        assert self.mon is not None and self.runs is not None
        mon = self.mon
        return live_text(mon.values().get("sim_time") is not None, mon.t, mon.v, mon.average,
                         mon.design_values().get("target_speed"), foreign_hold(mon.values(), self.runs.sent))

    def supervise(self) -> int:
        """The loop until the run ends: its exit status (0: the duration was reached)."""
        assert self.mon is not None and self.runs is not None
        mon, runs, out = self.mon, self.runs, self.out
        watch = StallWatch(stall_after=2 * float(self.plan.sim.get("hold_timeout", 60.0)) + 10.0)
        while True:
            mon.spin_once(0.05)
            interrupt.check()
            ended = self._child_ended()
            if ended is not None:
                return ended
            failure = mon.values().get("failure")
            if failure:
                out.end_live()
                return fail(f"fliptail up: the simulation diverged: {failure}", 3)
            self.follow_design()
            t = mon.t
            stalled = watch.stalled(t, mon.held)
            if stalled is not None:
                out.end_live()
                return fail(f"fliptail up: the simulator has not advanced for {stalled:.0f} s of wall time at t = {t:.3f} "
                            "s; stopping the graph", 1)
            if not self.plan.lockstep or (mon.held and t != runs.handled):  # lockstep acts only at a hold, at its time
                self._act(t)
            out.live_line(self.live)

    def _child_ended(self) -> int | None:
        """A child that ended: None when the run goes on (none ended, or one was respawned), else the exit status."""
        dead = self.children.dead()
        if dead is None:
            return None
        assert self.mon is not None
        mon, out, duration = self.mon, self.out, self.plan.duration
        name, status = dead
        if name == "simulator" and status == 0:
            mon.spin_until(lambda: mon.t >= duration - 1e-9, 5.0)
            if mon.t < duration - 1e-9:
                out.end_live()
                return fail(f"fliptail up: the simulator ended at t = {mon.t:.3f} s, before the requested {duration:g} s; "
                            "stopping the others", 1)
            return 0
        if name in self.plan.options.respawn and status != 0 and self.respawns.get(name, 0) < MAX_RESPAWNS:
            self.respawns[name] = self.respawns.get(name, 0) + 1
            out.say(f"[t = {mon.t:7.2f} s] the {name} exited with status {status}: respawned with the same command line "
                    f"({self.respawns[name]} of at most {MAX_RESPAWNS})")
            self.children.restart(name)
            return None
        out.end_live()
        return fail(f"fliptail up: the {name} exited with status {status}; stopping the others", 1)

    def _act(self, t: float) -> None:
        """At a hold (lockstep) or on the way (realtime): the scenario steps due, the hold's release."""
        assert self.mon is not None and self.runs is not None
        mon, runs, lockstep = self.mon, self.runs, self.plan.lockstep
        acted = False
        for step in pop_due(self.pending, t):  # every step due now, in order (two may share a time)
            seg_average = mon.average  # the ending segment's last 10 periods
            count = mon.design.count
            ok, why = True, ""
            if step.world:  # the simulator's world parameters: in force from this sim time on
                ok, why = mon.set_parameters(wire.SIMULATOR_NODE, step.world, label=f"the simulator ({wire.SIMULATOR_NODE})")
                self.out.say(f"[t = {t:7.2f} s] scenario step at {step.t:g} s: world {step.world} "
                             + ("in force" if ok else f"REFUSED: {why}"))
            if step.values:
                ok, why = mon.set_designer(step.values)
                self.out.say(f"[t = {t:7.2f} s] scenario step at {step.t:g} s: {step.values} "
                             + ("accepted" if ok else f"REFUSED: {why}"))
            if ok and step.values:
                if self.applied and self.applied[-1][0] == t:  # the same time as the last one: the same segment
                    self.applied[-1] = (t, ScenarioStep(t, combine_requests(self.applied[-1][1].values, step.values)))
                else:
                    self.applied.append((t, step))
                    self.seg_averages.append(seg_average)
                mon.spin_until(partial(newer_design, mon, count), 10.0)
            elif ok:  # a world change alone: a segment of its own, with the request in force
                self.applied.append((t, step))
                self.seg_averages.append(seg_average)
            acted = True
        self.follow_design()  # after every step due now: its sync must not release the hold between two of them
        if lockstep:
            runs.handled = t
            runs.sync(mon)  # release the hold
        elif acted:
            runs.sync(mon)

    # ------------------------------------------------------------------ report and teardown
    def report(self) -> int:
        """The final report: printed, written to ``--report``, and the ``--json`` document. Returns the run's exit
        status: 0, or 4 for a realtime run short of its rate under ``--strict-realtime``."""
        assert self.mon is not None
        mon, plan = self.mon, self.plan
        mon.spin_until(lambda: mon.values().get("sim_time") is not None and mon.t >= plan.duration - 1e-9, 5.0)
        if not mon.take_trail(plan.duration, float(plan.sim["control_period"])):
            dropped = f" ({mon.trails_ignored} that did not end at t = {plan.duration:g} s dropped)" if mon.trails_ignored else ""
            self.out.say(f"fliptail up: warning: the simulator's trail (the final window) did not come within 5 s{dropped}; "
                         "the report has no joint errors, whole-cycle average or energy")
        mon.drain()
        report = final_report(mon, plan, self.applied, self.seg_averages)
        asked, got = plan.options.thread_priority or 0, int((report.get("simulator") or {}).get("thread_priority") or 0)
        if asked and got != asked:
            self.out.say(f"fliptail up: warning: --thread-priority {asked} was refused by the system; the simulator ran "
                         "under the default scheduler (its log says why and what would allow it)")
        for line in report_lines(report, float(plan.sim["control_period"])):
            self.out.say(line)
        text = json.dumps(report, indent=2, allow_nan=True)
        if plan.options.report:
            plan.options.report.write_text(text + "\n")
        short = (report.get("simulator") or {}).get("realtime_shortfalls") or []
        if plan.options.json:
            output.emit({**report, "status": 4} if short and plan.options.strict_realtime else report)
        if short and plan.options.strict_realtime:
            print(f"fliptail up: the realtime run fell short (--strict-realtime): {'; '.join(short)}", file=sys.stderr)
            return 4
        return 0

    def teardown(self) -> None:
        """Stop every child (the clock first, the recorder last), remove the run's files, close the monitor."""
        self.children.stop(order=STOP_ORDER)
        shutil.rmtree(self.tmp, ignore_errors=True)
        wire.remove_run_key(self.plan.graph.domain, self.key_hex)
        if self.mon is not None:
            self.mon.close()


def up(options: UpOptions, environ: Mapping[str, str] | None = None) -> int:
    """Run the stack; see ``fliptail up --help``. Returns the exit status."""
    import threading

    import rclpy

    from fliptail_control.ros.graph_client import ros_init_for_client
    from fliptail_sim.ros.spinning import shutdown

    plan = make_plan(options, environ)
    out = UpOutput(options)
    for w in plan.warnings:
        print(f"fliptail up: warning: {w}", file=sys.stderr)
    if out.live:
        for line in second_terminal(plan.graph.domain, plan.graph.discovery):
            out.say(line)
    # Python's own Ctrl-C handling (KeyboardInterrupt), so the children are stopped in order
    context = rclpy.context.Context()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", plan.graph.discovery)  # this process's own, like its children's
    ros_init_for_client(context, plan.graph.domain)
    # Ctrl-C is ours whatever the parent left us: a SIGINT inherited as ignored or blocked would never reach us
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    interrupt.take()  # KeyboardInterrupt, and remembered: a Ctrl-C swallowed since the start still stops the run
    old = interrupt.take_sigterm()
    code = 0
    run = Run(plan, out, context)
    try:
        interrupt.check()  # before any node starts
        run.launch()
        code = run.supervise()
        out.end_live()
        if code == 0:
            code = run.report()
    except KeyboardInterrupt:
        if not interrupt.terminated():
            print("\nfliptail up: interrupted; stopping every node", file=sys.stderr)
        code = 143 if interrupt.terminated() else 130
    finally:
        deadline = threading.Timer(STOP_DEADLINE, leave_blocked_stop, (code,))  # a stop must end: if teardown blocks
        deadline.daemon = True
        if code in STOPPED:
            deadline.start()
            faulthandler.dump_traceback_later(STOP_DEADLINE + BLOCKED_GRACE, exit=True)
        run.teardown()
        signal.signal(signal.SIGTERM, old)
        shutdown(context)
        deadline.cancel()
        if code in STOPPED:
            faulthandler.cancel_dump_traceback_later()
    return code


def final_report(mon: Monitor, plan: Plan, applied: list[tuple[float, ScenarioStep]], seg_averages: list[float]) -> UpReport:
    """The end-of-run report: speeds, design, simulator counters, joint errors, segments and the offline reference."""
    dv = mon.design_values()
    avg = mon.average
    report: UpReport = {
        "sim_time": mon.t, "duration": plan.duration, "average_speed_last_10_periods": avg,
        "average_speed_whole_cycles": mon.whole_cycle_average(10),
        "target_speed": dv.get("target_speed"), "design": dv, "simulator": mon.values(),
        "joint_errors": mon.joint_errors() if dv else None,
        "domain_id": plan.graph.domain, "model": dv.get("body"), "world": mon.values().get("world"),
        "speed_loop": dv.get("speed_loop"), "controller": dict(plan.controller),
    }
    body = dv.get("body")
    report["energy"] = mon.energy({**body, **(mon.values().get("world") or {})} if isinstance(body, dict) else None)
    sim, settings = plan.sim, plan.settings
    if not plan.scenario.steps and plan.options.offline:
        world: dict[str, Any] = {k: sim[k] for k in ("m_o", "l_o", "mu_n", "mu_t", "kappa", "n") if k in sim}
        try:
            report["offline_closed_loop_speed"], report["offline_whole_cycles"] = offline_reference(
                settings, sim, plan.duration, world, plan.options.speed_loop, plan.options.identify, plan.controller,
                twin_on(plan.options, plan.controller))
        except DivergenceError as exc:  # the graph's run stands: the reference to compare it with has none to give
            report["offline_failure"] = str(exc)
    if applied:
        report["segments"] = segments_of(settings, applied, [*seg_averages, avg], mon.t)
    return report
