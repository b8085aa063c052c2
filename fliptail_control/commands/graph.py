"""``fliptail up``, ``fliptail set-speed`` and ``fliptail status``: the running ROS graph."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fliptail_control.app import output
from fliptail_control.commands.common import (
    Client,
    add_controller_options,
    add_priority_argument,
    client_domain,
    format_design,
)
from fliptail_control.theory.describe import loop_text, world_text
from fliptail_control.theory.strategies import STRATEGIES
from fliptail_sim.validation import ConfigError, in_range, positive
from fliptail_sim.worlds import MODELS

#: ``fliptail status`` names the publishers of the latched topics no sooner than this after it joined (wall s; its
#: ``--settle`` option, up to its ``--timeout``): the
#: graph's own latched messages can arrive before discovery has listed a foreign publisher (a fresh participant
#: hears of the others within a few of Fast DDS's 200 ms announcements; a fresh-clone CI run on two loaded cores
#: missed a foreign publisher in four status calls in a row that returned as soon as the graph's messages were in).
DISCOVERY_SETTLE = 0.6
#: Wall seconds status waits past DISCOVERY_SETTLE for discovery to name the sender of an unsigned message it ignored.
NAMING_WAIT = 3.0


def cmd_up(a: argparse.Namespace) -> int:
    """``fliptail up``: start the ROS graph (see :func:`fliptail_control.app.up.up`)."""
    from fliptail_control.app.up import UpOptions, up

    return up(UpOptions(
        params=Path(a.params) if a.params else None, duration=a.duration, scenario=Path(a.scenario) if a.scenario else None,
        domain_id=a.domain_id, mode=a.mode, control_rate=a.control_rate, seed=a.seed, model=a.model, quiet=a.quiet,
        offline=not a.no_offline, json=a.json, record=Path(a.record) if a.record else None, overwrite=a.overwrite,
        report=Path(a.report) if a.report else None, world=a.world, speed_loop=a.speed_loop, identify=a.identify,
        identify_priority=a.identify_priority, twin=not a.no_twin,
        respawn=tuple(x.strip() for x in a.respawn.split(",") if x.strip()),
        controller=a.controller, tracking_bandwidth=a.tracking_bandwidth, strict_realtime=a.strict_realtime,
        strategy=a.strategy, thread_priority=a.thread_priority,
    ))


def cmd_set_speed(a: argparse.Namespace) -> int:
    """``fliptail set-speed``: a new target speed (or κ_eff) for the running graph, through the designer's parameter service."""
    from fliptail_sim import wire

    if (a.speed is None) == (a.kappa_eff is None):
        raise ConfigError("give a target speed (fliptail set-speed 0.26) or a target stiffness (fliptail set-speed "
                          "--kappa-eff 3 [--alpha 1.25]), one of the two")
    values: dict[str, object]
    if a.speed is not None:
        values = {"target_speed": positive("speed", a.speed, "m/s", ConfigError)}
    else:
        values = {"target_kappa_eff": positive("--kappa-eff", a.kappa_eff, "", ConfigError)}
    if a.strategy:
        values["strategy"] = a.strategy
    if a.alpha is not None:
        values["alpha"] = positive("--alpha", a.alpha, "rad", ConfigError)
    if a.speed_loop is not None:
        values["speed_loop"] = a.speed_loop
    timeout = positive("--timeout", a.timeout, "s", ConfigError)
    with Client(a, "fliptail_set_speed") as client:
        latest = client.latest(wire.DESIGN)
        # the design latched before the request (its count tells the new design from it): up to --timeout, at most 5 s
        client.spin_until(lambda: latest.msg is not None, min(timeout, 5.0))
        before = latest.count
        ok, why = client.set_designer(values, timeout=timeout)
        if not ok:
            output.emit({"accepted": False, "reason": why, "error": f"fliptail set-speed: refused: {why}", "status": 1})
            print(f"fliptail set-speed: refused: {why}", file=sys.stderr)
            return 1
        client.spin_until(lambda: latest.count > before, min(timeout, 5.0))
        design = latest.values()
        if a.json:
            output.emit({"accepted": True, "design": design})
        else:
            print("accepted")
            if design:
                print(format_design(design))
        return 0


def ignored_publishers(readers: Sequence[tuple[Any, str]]) -> list[str]:
    """One line per latched topic with a foreign publisher (another node than its own, as discovery lists them) or with
    messages not signed by this run: what is ignored, and from whom. A foreign publisher is named even when its message
    has not arrived yet (discovery lists it first); one that takes the own node's name is told by its messages alone."""
    lines = []
    for latest, own in readers:
        others = latest.foreign_publishers(own) if latest.key is not None else []
        if latest.ignored or others:
            who = ", ".join(others) if others else f"a publisher discovery has not named yet, or one that takes the name {own}"
            lines.append(f"ignored {latest.ignored} message(s) on {latest.topic} not signed by this run, and anything "
                         f"else from {who}")
    return lines


def cmd_status(a: argparse.Namespace) -> int:
    """``fliptail status``: the running graph's design, speed and diagnostics, only as its own nodes signed them."""
    from fliptail_control.app.report import ms_text
    from fliptail_sim import wire

    timeout = positive("--timeout", a.timeout, "s", ConfigError)
    settle = in_range("--settle", a.settle, 0.0, timeout, "s (at most --timeout)", ConfigError)
    key = wire.read_run_key(client_domain(a))
    with Client(a, "fliptail_status") as client:
        joined = time.monotonic()
        design, status = client.latest(wire.DESIGN, key), client.latest(wire.SIM_STATUS, key)
        diag = client.diagnostics(key)
        names = {f"fliptail: {n}" for n in (wire.SIMULATOR, wire.CONTROLLER, wire.DESIGNER)}
        client.spin_until(lambda: design.msg is not None and status.msg is not None, timeout)
        if design.msg is not None or status.msg is not None:
            client.spin_until(lambda: names <= set(diag.entries), min(timeout, 2.5))  # /diagnostics comes once a second
        if design.msg is None and status.msg is None:
            text = f"fliptail status: no fliptail graph found in ROS domain {client_domain(a)}"
            print(text, file=sys.stderr)
            output.error(text, 1)
            return 1
        if (left := settle - (time.monotonic() - joined)) > 0.0:
            client.spin_for(left)  # a foreign publisher discovery has not listed yet
        # an unsigned message came in from a publisher discovery has not named yet: wait (at most NAMING_WAIT) to name it
        # (a fresh-clone CI run under load named none in four status calls 0.6 s after joining)
        readers = ((design, wire.DESIGNER_NODE), (status, wire.SIMULATOR_NODE))
        client.spin_until(lambda: not any(r.ignored and r.key is not None and not r.foreign_publishers(own)
                                           for r, own in readers), min(timeout, NAMING_WAIT))
        d = design.values() or None
        st = status.values() or None
        ignored = ignored_publishers(readers)
        for line in ignored:
            print(f"fliptail status: warning: {line}", file=sys.stderr)
        if key is None:
            print("fliptail status: warning: no run key for this domain (fliptail up leaves one for its user): what is "
                  "shown is not checked to come from the graph's own nodes", file=sys.stderr)
        if a.json:
            output.emit({"design": d, "simulator": st, "diagnostics": diag.entries, "verified": key is not None,
                         "ignored": ignored})
            return 0
        if d:
            print(format_design(d))
            loop = d.get("speed_loop") or {}
            if loop.get("enabled"):
                print("  " + loop_text(loop))
            if "world_identified" in d:
                print("  " + world_text(d["world_identified"]))
        if d and st:
            from fliptail_control.app.report import world_differences

            diff = world_differences(d.get("body"), st.get("world"))
            if diff:
                print("  the simulated world differs from the model: " + ", ".join(diff))
        if st:
            print(f"simulator ({st['mode']}): t = {st['sim_time']:.2f} s, v = {st['speed']:.4f} m/s, average over the last "
                  f"{st['average_window']:g} s {st['average_speed']:.4f} m/s")
            print(f"  steps {int(st['steps'])}, commands {int(st['commands'])}, rejected {int(st['rejected'])}, "
                  f"missing {int(st['missing'])}, late {int(st['late'])}, saturated {int(st['saturated'])}, "
                  f"timeouts {int(st['timeouts'])}; latency p50 {ms_text(st['latency_p50_ms'])}, p99 {ms_text(st['latency_p99_ms'])}")
            if st.get("held"):
                print(f"  HELD at t = {st['sim_time']:.3f} s (hold_at {st.get('hold_at', 0.0):g} s) for "
                      f"{float(st.get('held_for', 0.0)):.1f} s of wall time; a hold lasts at most the simulator's hold_timeout")
        for name in sorted(diag.entries):
            e = diag.entries[name]
            print(f"{name}: {e['level']}: {e['message']}")
        return 0


def add_parsers(sub: Any, parents: list[argparse.ArgumentParser]) -> None:
    """The parsers of up, set-speed, status, each with its handler; ``parents`` carry the shared options."""
    q = sub.add_parser("up", parents=parents, help="start the ROS graph: simulator, controller and designer processes")
    q.add_argument("--params", default=None, help="ROS parameter file (default config/fliptail.yaml)")
    q.add_argument("--duration", type=float, default=None, help="simulated seconds (default 60, or the scenario's)")
    q.add_argument("--scenario", default=None, help="YAML file of timed designer changes (e.g. config/fig8.yaml)")
    q.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID for the graph (default $ROS_DOMAIN_ID, else ROS's default 0); discovery stays on localhost")
    q.add_argument("--mode", choices=("lockstep", "realtime"), default=None, help="simulator mode (default: the file's)")
    q.add_argument("--control-rate", type=float, default=None, help="control rate in Hz (default: the file's, 200)")
    q.add_argument("--strict-realtime", action="store_true",
                   help="realtime: exit 4 when the run fell behind the wall clock (below 99.5 %% of the rate) or more of "
                        "its steps than the simulator's realtime_missing_limit (default 1 %%) went without a command")
    q.add_argument("--thread-priority", type=int, default=None, metavar="N",
                   help="the simulator's and controller's thread_priority: 1-99 runs every thread of both under "
                        "SCHED_FIFO at N, as a robot runs its control loop (needs CAP_SYS_NICE or `ulimit -r N`; "
                        "refused by the system: a warning and the default scheduler); 0 (the default): the default scheduler")
    q.add_argument("--seed", type=int, default=None, help="seed of the initial state (default: the file's)")
    q.add_argument("--model", choices=MODELS, default=None, help="the simulated body (default: the file's)")
    q.add_argument("--world", default=None, metavar="SPEC",
                   help="a simulated world apart from the model: key=value pairs (mu_n=0.75,mu_t=0.03) or a YAML file "
                        "(config/world_*.yaml); keys m_o, l_o, mu_n, mu_t, kappa, model")
    q.add_argument("--speed-loop", action="store_true", help="close the outer speed loop from t = 0 (the designer moves v_cmd)")
    q.add_argument("--strategy", choices=STRATEGIES, default=None,
                   help="the designer's strategy (default: the file's): amplitude solves α at the body's κ, stiffness "
                        "k_c at the fixed alpha, efficient one k_c,i per motor for the natural oscillation of least power")
    add_controller_options(q)
    q.add_argument("--identify", action="store_true",
                   help="the designer identifies the world online (m_o, μ_n, μ_t, κ), shown in status and the report")
    add_priority_argument(q)
    q.add_argument("--no-twin", action="store_true",
                   help="the speed loop's search for a world's fastest gait measures without the twin's guess (the exact "
                        "body identified online and simulated, offline/twin.py)")
    q.add_argument("--respawn", default="", metavar="NODES",
                   help="restart these children, with the same command line, when they die (comma-separated: controller, "
                        "designer); without it a dead child stops the rest")
    q.add_argument("--no-offline", action="store_true", help="skip the offline closed-loop comparison at the end")
    q.add_argument("--report", default=None, metavar="FILE", help="also write the final report (JSON) to FILE")
    q.add_argument("--record", default=None, metavar="BAG", help="also record the run into this rosbag2 bag (MCAP)")
    q.add_argument("--overwrite", action="store_true", help="with --record: replace an existing bag")
    q.set_defaults(func=cmd_up)

    for name, func, text in (("set-speed", cmd_set_speed, "change the target speed of the running graph"),
                             ("status", cmd_status, "the running graph's design, speed and loop statistics")):
        q = sub.add_parser(name, parents=parents, help=text)
        if name == "set-speed":
            q.add_argument("speed", type=float, nargs="?", default=None, help="target average speed in m/s")
            q.add_argument("--kappa-eff", type=float, default=None, metavar="K",
                           help="instead of a speed: the closed-loop stiffness κ_eff at the fixed --alpha (the "
                                "designer's target_kappa_eff; the speed is Fig. 7's intersection)")
            q.add_argument("--strategy", choices=STRATEGIES, default=None,
                           help="amplitude: solve α at the body's κ; stiffness: solve k_c at the fixed --alpha; "
                                "efficient: one k_c,i per motor, the natural oscillation of least power")
            q.add_argument("--alpha", type=float, default=None, help="fixed amplitude for the stiffness strategy, rad")
            loop = q.add_mutually_exclusive_group()
            loop.add_argument("--speed-loop", dest="speed_loop", action="store_const", const=True, default=None,
                              help="also switch the outer speed loop on (it then holds the measured speed at SPEED)")
            loop.add_argument("--no-speed-loop", dest="speed_loop", action="store_const", const=False,
                              help="also switch the outer speed loop off (the design in force stays)")
        q.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the graph (default $ROS_DOMAIN_ID)")
        q.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the graph (default 30)")
        if name == "status":
            q.add_argument("--settle", type=float, default=DISCOVERY_SETTLE, metavar="S",
                           help=f"seconds after joining that status listens for other publishers of the graph's latched "
                                f"topics before it reports (default {DISCOVERY_SETTLE:g}; discovery on a loaded machine "
                                f"can take longer, and a publisher it has not listed is not named)")
        q.set_defaults(func=func)
