"""The ``fliptail`` command line: offline design and paper reproduction, and the ROS graph.

Every subcommand refuses bad input with a one-line reason on stderr and exit status 2. Every subcommand takes
``--json`` (exactly one JSON document on stdout, errors included as ``{"error": ..., "status": N}``; every human
line on stderr) and ``--quiet`` (no progress bars or live lines).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from fliptail_control.app import output
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.validation import BagError, ConfigError, FliptailError, in_range, integer, positive


def add_body_arguments(p: argparse.ArgumentParser) -> None:
    """Builder parameters of Section V.A (defaults reproduce Table I)."""
    d = FliptailParameters()
    g = p.add_argument_group("body (Section V.A)")
    g.add_argument("--links", type=int, default=d.n, help=f"links per chain n (default {d.n})")
    g.add_argument("--link-mass", type=float, default=d.m_o, help=f"m_o in kg (default {d.m_o})")
    g.add_argument("--half-length", type=float, default=d.l_o, help=f"l_o in m, half the link length (default {d.l_o})")
    g.add_argument("--mu-n", type=float, default=d.mu_n, help=f"normal drag μ_n in N·s/m (default {d.mu_n}; printed 0.2 is a misprint)")
    g.add_argument("--mu-t", type=float, default=d.mu_t, help=f"tangential drag μ_t in N·s/m (default {d.mu_t})")
    g.add_argument("--kappa", type=float, default=d.kappa, help=f"body stiffness κ, k_o = 2.5e-4 κ N·m/rad (default {d.kappa})")


def body_from_args(a: argparse.Namespace) -> FliptailParameters:
    """The body (Section V.A) from the command's body options."""
    return FliptailParameters(a.links, a.link_mass, a.half_length, a.mu_n, a.mu_t, a.kappa)


def _design_from_args(a: argparse.Namespace):
    from fliptail_control.theory.design import design_amplitude, design_stiffness

    body = body_from_args(a)
    if a.alpha is not None:
        in_range("--alpha", a.alpha, 0.0, 10.0, "rad", ConfigError, lo_open=True)
    if a.strategy == "stiffness":
        if a.alpha is None:
            raise ConfigError("--strategy stiffness needs --alpha (the fixed amplitude, rad)")
        return design_stiffness(body, a.speed, a.alpha, a.eta, a.method)
    return design_amplitude(body, a.speed, a.eta, a.method, alpha=a.alpha)


def format_design(s: Mapping[str, Any]) -> str:
    """A design summary as the lines ``fliptail design`` prints (a Table I row)."""
    ph = "  ".join(f"{x:6.1f}" for x in s["phases_deg"])
    am = "  ".join(f"{x:6.1f}" for x in s["amplitudes_deg"])
    ax = s["alpha_exact"]
    af = s["alpha_fbar"]
    lines = [
        f"natural oscillation at v_o = {s['v_o']:.4g} m/s, κ_body = {s['kappa_body']:g}, κ_eff = {s['kappa_eff']:.4g}"
        f" (k_c = {s['k_c']:.4g} N·m/rad), strategy {s['strategy']}",
        f"  period      {s['period_s']:.4f} s   ω = {s['omega']:.4f} rad/s   ρ_o = {s['rho_o']:.4f} 1/s"
        f"   λ_o = {s['lambda_o'][0]:.4f}{s['lambda_o'][1]:+.4f}j",
        f"  phases      {ph}  deg (φ_1..φ_n)",
        f"  amplitudes  {am}  deg at α = {s['alpha']:.4f} rad",
        f"  α exact     {'—' if ax is None else f'{ax:.4f}'}   α from f̄ {'—' if af is None else f'{af:.4f}'}"
        f"   (design uses {s['method']})",
        f"  f(v_o, α) = {s['predicted_speed']:.4f} m/s   f̄(v_o, α) = {s['predicted_speed_fbar']:.4f} m/s",
    ]
    return "\n".join(lines)


def cmd_design(a: argparse.Namespace) -> int:
    """``fliptail design``: the natural oscillation for a target speed (a Table I row), optionally its Floquet multipliers."""
    d = _design_from_args(a)
    s: dict[str, Any] = dict(d.summary())
    if a.floquet:
        s["floquet"] = floquet_of(d, a)
    if a.json:
        output.emit(s)
        return 0
    print(format_design(s))
    for f in s.get("floquet", []):
        rate = "continuous law" if f["control_period_s"] is None else f"law sampled at {1 / f['control_period_s']:g} Hz"
        mags = "  ".join(f"{x:.4f}" for x in f["abs"])
        conv = f"{f['periods_to_1_percent']:.2f} periods to 1 %" if f["periods_to_1_percent"] is not None else "not attracting"
        print(f"  Floquet, {f['body']} body, {rate}: period {f['period_s']:.4f} s; |μ| {mags}")
        print(f"    trivial {f['trivial'][0]:.6f}{f['trivial'][1]:+.1e}j, largest non-trivial {f['largest_nontrivial_abs']:.4f} ({conv})")
    return 0


def floquet_of(d: Any, a: argparse.Namespace) -> list[dict[str, Any]]:
    """The Floquet multipliers of the design's law on the body: the continuous law and, with --floquet-rate, sampled."""
    from fliptail_control.theory.floquet import floquet

    rate = in_range("--floquet-rate", a.floquet_rate, 0.0, 1e4, "Hz (0: the continuous law only)", ConfigError)
    from fliptail_sim.worlds import make_plant

    plant = make_plant(d.body, a.floquet_body)
    step = 1e-3 if a.floquet_body == "bilinear" else 2e-3
    out = []
    for period in (None, *((1.0 / rate,) if rate > 0 else ())):
        res = floquet(d, plant, control_period=period, step=step)
        out.append({"body": a.floquet_body, **res.summary()})
    return out


def cmd_paper(a: argparse.Namespace) -> int:
    """``fliptail paper``: Table I, Fig. 2 and Fig. 7 regenerated beside the paper's values."""
    from fliptail_control.offline.paper import format_fig7, format_table_i, reproduce

    out = Path(a.out)
    res = reproduce(out, body_from_args(a))
    slim = {k: v for k, v in res.items() if k not in ("fig2_curves", "fig7_curves")}  # the curves are in the figures
    (out / "paper.json").write_text(json.dumps(slim, indent=2))
    output.emit(slim)
    print(format_table_i(res["table_i"]))
    print()
    for c in res["fig2"]:
        print(
            f"Fig. 2: v_o = {c['v_o']} m/s, κ = {c['kappa']:g}: α from f̄ = {c['alpha_fbar']:.3f},"
            f" exact α = {c['alpha_exact']:.3f} (difference {c['alpha_fbar'] - c['alpha_exact']:+.3f} rad)"
        )
    print()
    print(format_fig7(res["fig7_curves"]))
    print()
    print("wrote " + ", ".join([*res["files"], str(out / "paper.json")]))
    return 0


def cmd_simulate(a: argparse.Namespace) -> int:
    """Offline closed loop: design on the model, run law (12) on the world (by default the model itself)."""
    from fliptail_control.analysis.steady_state import steady_profile, whole_cycle_mean
    from fliptail_control.app.config import parse_world, world_body
    from fliptail_control.offline.closed_loop import random_initial_state, simulate
    from fliptail_control.theory.speed_loop import SpeedLoop

    duration = in_range("--duration", a.duration, 0.0, 1e4, "s", ConfigError, lo_open=True)
    plant_step = in_range("--plant-step", a.plant_step, 1e-6, 0.1, "s", ConfigError)
    d = _design_from_args(a)
    world = parse_world(a.world) if a.world else {}
    model_kind = str(world.pop("model", a.model))
    simulated = world_body({k: getattr(d.body, k) for k in d.body.FIELDS}, world)
    from fliptail_sim.worlds import make_plant

    plant = make_plant(simulated, model_kind)
    x0 = random_initial_state(d.body.n, np.random.default_rng(a.seed))
    period = None if a.control_rate == 0 else 1.0 / in_range("--control-rate", a.control_rate, 1.0, 1e5, "Hz (or 0 for the "
                                                                                                     "continuous law)", ConfigError)
    loop = None
    if a.speed_loop:
        if period is None:
            raise ConfigError("--speed-loop needs a sampled loop: give --control-rate > 0")
        loop = SpeedLoop.from_design(d, d.target_speed)
    with output.progress(total=duration, desc="simulate", unit="sim s") as bar:
        tr = simulate(plant, d.law(), x0, duration, period, plant_step, speed_loop=loop,
                      progress=lambda t: bar.update(t - bar.n))
    final = loop.design if loop is not None else d
    osc = final.oscillation
    periods = min(10, int(duration / osc.period) - 1)
    if periods < 1:
        raise ConfigError(f"--duration {duration:g} s is shorter than two periods of the design ({osc.period:.3g} s); "
                          "nothing to measure")
    prof = steady_profile(tr.t, tr.theta, osc.omega, periods, osc.amplitudes, osc.phases)
    v_avg = whole_cycle_mean(tr.t, tr.v, osc.period, periods)
    assert prof.amplitude_error_pct is not None and prof.phase_error_deg is not None
    res: dict[str, Any] = {
        "design": final.summary(),
        "duration_s": duration,
        "control_rate_hz": a.control_rate,
        "model": model_kind,
        "world": {k: getattr(simulated, k) for k in simulated.FIELDS},
        "average_speed": v_avg,
        "target_speed": d.target_speed,
        "predicted_speed": final.predicted_speed,
        "frequency_shift_pct": 100 * (prof.omega / osc.omega - 1),
        "amplitude_error_pct": prof.amplitude_error_pct.tolist(),
        "phase_error_deg": prof.phase_error_deg.tolist(),
        "speed_loop": loop.state() if loop is not None else {"enabled": False},
    }
    if a.json:
        output.emit(res)
        return 0
    print(format_design(final.summary()))
    rate = "continuous-time law" if period is None else f"law sampled at {a.control_rate:g} Hz"
    differs = [f"{k} {getattr(simulated, k):g} (model {getattr(d.body, k):g})" for k in d.body.FIELDS
               if getattr(simulated, k) != getattr(d.body, k)]
    print(f"closed loop on the {model_kind} body, {duration:g} s from a random state (seed {a.seed}), {rate}"
          + (f"; the world differs from the model: {', '.join(differs)}" if differs else "") + ":")
    print(f"  average speed over the last {periods} periods {v_avg:.4f} m/s   target {d.target_speed:.4f} m/s   "
          f"f(v_o, α) of the design in force {final.predicted_speed:.4f} m/s")
    if loop is not None:
        st = loop.state()
        print(f"  speed loop: v_cmd {st['v_cmd']:.4f} m/s, κ_eff {st['kappa_eff']:.3g}, α {st['alpha']:.3f} rad after "
              f"{st['updates']} updates; {st['message']}")
    print(f"  joint amplitude error {np.array2string(prof.amplitude_error_pct, precision=2)} %   phase error "
          f"{np.array2string(prof.phase_error_deg, precision=2)} deg   frequency {res['frequency_shift_pct']:+.2f} %")
    return 0


def cmd_study(a: argparse.Namespace) -> int:
    """``fliptail study``: Table II, designs for several α applied to the nonlinear body."""
    from fliptail_control.offline.study import large_amplitude_study, write_study

    alphas = tuple(in_range("--alphas", x, 0.0, 10.0, "rad", ConfigError, lo_open=True) for x in a.alphas)
    eta = in_range("--eta", a.eta, 0.0, 100.0, "s", ConfigError)
    duration = in_range("--duration", a.duration, 0.0, 1e5, "s", ConfigError, lo_open=True)
    step = in_range("--plant-step", a.plant_step, 0.0, 0.1, "s", ConfigError, lo_open=True)
    kappa = in_range("--kappa", a.kappa, 0.0, 1e4, "", ConfigError, lo_open=True)
    with output.progress(total=len(alphas) * (2 if a.speed_loop else 1), desc="study", unit="case") as bar:
        def done(what: str) -> None:
            bar.update(1)
            bar.set_postfix_str(what)

        rows = large_amplitude_study(alphas, eta, duration, step, kappa, a.speed_loop, progress=done)
    res = write_study(Path(a.out), rows)
    output.emit({"files": res["files"], "study": json.loads((Path(a.out) / "study.json").read_text())})
    print(res["table"])
    print("wrote " + ", ".join(res["files"]))
    return 0


def cmd_robustness(a: argparse.Namespace) -> int:
    """``fliptail robustness``: the robustness map of the nominal design over mismatched worlds."""
    from fliptail_control.app.robustness import robustness
    from fliptail_control.offline.robustness import StudySettings

    rate = in_range("--control-rate", a.control_rate, 10.0, 1e4, "Hz", ConfigError)
    ranges = {name: tuple(getattr(a, name)) for name in ("mu_n", "mu_t", "kappa", "m_o")}
    s = StudySettings(target_speed=a.speed, duration=a.duration, control_period=1.0 / rate, grid=tuple(a.grid),
                      samples=a.samples, seed=a.seed, ranges=ranges, tolerance=a.tolerance, chunk=a.chunk, model=a.model,
                      alpha_max=a.alpha_max)
    doc = robustness(Path(a.out), s, a.scheduler, a.workers, floquet=not a.no_floquet)
    output.emit(doc)
    print(Path(a.out, "report.md").read_text())
    print("wrote " + ", ".join(doc["files"]))
    return 0


def cmd_analyze(a: argparse.Namespace) -> int:
    """``fliptail analyze``: per-segment analysis of a recorded bag."""
    from fliptail_control.runs.run_analysis import analyze, format_reports, load_run, reports_json

    periods = integer("--periods", a.periods, 1, 1000, ConfigError)
    half_length = positive("--half-length", a.half_length, "m", ConfigError)
    out = Path(a.out) if a.out else None
    if out is not None and out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; give a directory for analysis.json and the figures")
    run = load_run(a.bag)
    reps = analyze(run, periods)
    if not reps:
        raise BagError(f"{a.bag} holds too few states to analyse")
    if a.out:
        from fliptail_control.runs import plots

        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "analysis.json").write_text(json.dumps(reports_json(reps), indent=2))
        plots.fig4_joint_angles(run, reps[-1], out / "fig4.png")
        plots.fig5_speed([(Path(a.bag).name, run, reps)], out / "fig5.png")
        if len(reps) > 1:  # set-point tracking needs a set point that moved
            plots.fig8_tracking(run, reps, out / "fig8.png")
        if run.speed_loop().size:
            plots.speed_loop_tracking(run, reps, out / "speed_loop.png")
        plots.fig3_snapshots(run, reps[-1], half_length, out / "fig3.png")
    if a.json:
        output.emit(reports_json(reps))
    else:
        print(format_reports(reps))
    return 0


def cmd_reproduce(a: argparse.Namespace) -> int:
    """``fliptail reproduce``: the paper's cases through the ROS graph, recorded, with figures and a report."""
    from fliptail_control.app.reproduce import CaseFailed, reproduce

    try:
        path = reproduce(Path(a.out), a.domain_id)
    except CaseFailed as exc:  # a run went wrong, not the input: exit 1
        text = f"fliptail reproduce: {exc}"
        print(text, file=sys.stderr)
        output.error(text, 1)
        return 1
    output.emit({"report": str(path), "cases": json.loads((path.parent / "reproduce.json").read_text())})
    print(path.read_text())
    print(f"wrote {path} and the figures beside it")
    return 0


def cmd_record(a: argparse.Namespace) -> int:
    """Run the recorder node in this process: Ctrl-C and SIGTERM close the bag (rclpy's handlers)."""
    from fliptail_control.ros import recorder_node

    dom = client_domain(a)
    os.environ["ROS_DOMAIN_ID"] = str(dom)  # the node reads the domain from its environment, as `ros2 run` would
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if Path(a.bag).exists() and not a.overwrite:
        raise ConfigError(f"{a.bag} exists; refusing to overwrite it (pass --overwrite)")
    sim = "true" if a.clock == "sim" else "false"
    args = ["fliptail", "--ros-args", "-p", f"bag:={a.bag}", "-p", f"storage:={a.storage}", "-p", f"use_sim_time:={sim}",
            "-p", f"split_seconds:={positive('--split-seconds', a.split_seconds, 's', ConfigError)}",
            "-p", f"overwrite:={str(a.overwrite).lower()}"]
    if a.topics:
        args += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in a.topics) + "]"]
    code = recorder_node.main(args)
    if code == 0 and Path(a.bag, "metadata.yaml").exists():
        import yaml

        info = yaml.safe_load(Path(a.bag, "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        output.emit({"bag": str(a.bag), "storage": a.storage, "message_count": info["message_count"],
                     "topics": {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}})
    return code


def cmd_up(a: argparse.Namespace) -> int:
    """``fliptail up``: start the ROS graph (see :func:`fliptail_control.app.up.up`)."""
    from fliptail_control.app.up import UpOptions, up

    return up(UpOptions(
        params=Path(a.params) if a.params else None, duration=a.duration, scenario=Path(a.scenario) if a.scenario else None,
        domain_id=a.domain_id, mode=a.mode, control_rate=a.control_rate, seed=a.seed, model=a.model, quiet=a.quiet,
        offline=not a.no_offline, json=a.json, record=Path(a.record) if a.record else None, overwrite=a.overwrite,
        report=Path(a.report) if a.report else None, world=a.world, speed_loop=a.speed_loop,
        respawn=tuple(x.strip() for x in a.respawn.split(",") if x.strip()),
    ))


def client_domain(a: argparse.Namespace) -> int:
    """The graph's domain for a client command: --domain-id, else $ROS_DOMAIN_ID, else ROS's default 0."""
    from fliptail_control.app.config import domain_id

    return domain_id(os.environ, a.domain_id)


class _Client:
    """A GraphClient on the graph's domain, in an rclpy context of its own."""

    def __init__(self, a: argparse.Namespace, name: str) -> None:
        from rclpy.context import Context

        from fliptail_control.ros.graph_client import GraphClient, ros_init_for_client

        self.domain = client_domain(a)
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # as fliptail up's graph
        self.context = Context()
        ros_init_for_client(self.context, self.domain)
        self.client = GraphClient(name, context=self.context)

    def __enter__(self):
        return self.client

    def __exit__(self, *exc: object) -> None:
        from fliptail_sim.ros.spinning import shutdown

        self.client.close()
        shutdown(self.context)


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
    with _Client(a, "fliptail_set_speed") as client:
        latest = client.latest(wire.DESIGN)
        client.spin_until(lambda: latest.msg is not None, 5.0)
        before = latest.count
        ok, why = client.set_designer(values, timeout=timeout)
        if not ok:
            output.emit({"accepted": False, "reason": why, "error": f"fliptail set-speed: refused: {why}", "status": 1})
            print(f"fliptail set-speed: refused: {why}", file=sys.stderr)
            return 1
        client.spin_until(lambda: latest.count > before, 5.0)
        design = latest.values()
        if a.json:
            output.emit({"accepted": True, "design": design})
        else:
            print("accepted")
            if design:
                print(format_design(design))
        return 0


def _ms(value: object) -> str:
    """A latency in ms, rounded like the other figures (or "n/a")."""
    return f"{float(value):.3f} ms" if isinstance(value, (int, float)) and math.isfinite(value) else "n/a"


def ignored_publishers(readers: Sequence[tuple[Any, str]]) -> list[str]:
    """One line per latched topic whose foreign messages were ignored, naming the publishers that are not its node."""
    lines = []
    for latest, own in readers:
        if latest.ignored:
            others = latest.foreign_publishers(own)
            who = ", ".join(others) if others else f"a publisher that takes the name {own}"
            lines.append(f"ignored {latest.ignored} message(s) on {latest.topic} not signed by this run (from {who})")
    return lines


def cmd_status(a: argparse.Namespace) -> int:
    """``fliptail status``: the running graph's design, speed and diagnostics, only as its own nodes signed them."""
    from fliptail_sim import wire

    timeout = positive("--timeout", a.timeout, "s", ConfigError)
    key = wire.read_run_key(client_domain(a))
    with _Client(a, "fliptail_status") as client:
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
        d = design.values() or None
        st = status.values() or None
        ignored = ignored_publishers(((design, wire.DESIGNER_NODE), (status, wire.SIMULATOR_NODE)))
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
                print(f"  speed loop: target {loop['target_speed']:.4f} m/s, v_cmd {loop['v_cmd']:.4f} m/s ({loop['knob']} knob), "
                      f"{loop['updates']} updates; {loop['message']}")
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
                  f"timeouts {int(st['timeouts'])}; latency p50 {_ms(st['latency_p50_ms'])}, p99 {_ms(st['latency_p99_ms'])}")
            if st.get("held"):
                print(f"  HELD at t = {st['sim_time']:.3f} s (hold_at {st.get('hold_at', 0.0):g} s) for "
                      f"{float(st.get('held_for', 0.0)):.1f} s of wall time; a hold lasts at most the simulator's hold_timeout")
        for name in sorted(diag.entries):
            e = diag.entries[name]
            print(f"{name}: {e['level']}: {e['message']}")
        return 0


def package_version() -> str:
    """The installed distribution's version (setup.py), else package.xml's (a source tree)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fliptail")
    except PackageNotFoundError:
        import re

        xml = (Path(__file__).resolve().parents[1] / "package.xml").read_text()
        found = re.search(r"<version>([^<]+)</version>", xml)
        return found.group(1) if found else "unknown"


class Parser(argparse.ArgumentParser):
    """argparse with the project's refusal: one line on stderr, ``fliptail CMD: error: ...``, exit status 2
    (argparse's own prints the usage too; ``--help`` still does)."""

    json_errors = False  # set by main when the command line asks for --json

    def error(self, message: str) -> NoReturn:
        """Refuse in one line (``fliptail CMD: error: ...``, exit 2), as JSON with ``--json``."""
        text = f"{self.prog}: error: {message} (see {self.prog} --help)"
        if Parser.json_errors:
            print(json.dumps({"error": text, "status": 2}, indent=2), flush=True)
        self.exit(2, text + "\n")


def build_parser() -> argparse.ArgumentParser:
    """The command line: one subcommand per command, each with its handler."""
    p = Parser(prog="fliptail", description="Natural-oscillation control of the fliptail swimmer.")
    p.add_argument("--version", action="version", version=f"fliptail {package_version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND",
                           help="one of the commands below; fliptail COMMAND --help lists its options")

    def design_args(q: argparse.ArgumentParser) -> None:
        q.add_argument("--speed", type=float, default=0.3, help="target average speed v_o in m/s (default 0.3)")
        q.add_argument("--alpha", type=float, default=None, help="amplitude α = ‖z‖ in rad (default: solved from consistency)")
        q.add_argument("--eta", type=float, default=2.0, help="slope η of ε(x) (15) (default 2)")
        q.add_argument("--strategy", choices=("amplitude", "stiffness"), default="amplitude",
                       help="amplitude: solve α at the body's κ; stiffness: fixed --alpha, solve k_c")
        q.add_argument("--method", choices=("exact", "fbar"), default="exact",
                       help="consistency from the exact average (7) or from f̄ (10) (default exact)")
        q.add_argument("--json", action="store_true", help="print one JSON object")
        add_body_arguments(q)

    q = sub.add_parser("design", help="natural oscillation for a target speed (a Table I row)")
    design_args(q)
    q.add_argument("--floquet", action="store_true", help="also the Floquet multipliers of the closed loop's limit cycle "
                                                          "(how fast the gait attracts)")
    q.add_argument("--floquet-body", choices=("bilinear", "nonlinear"), default="bilinear",
                   help="the body the law drives for --floquet (default bilinear)")
    q.add_argument("--floquet-rate", type=float, default=200.0,
                   help="also the law sampled at this rate for --floquet, Hz (default 200; 0: continuous only)")
    q.set_defaults(func=cmd_design)

    q = sub.add_parser("paper", help="regenerate Table I, Fig. 2 and Fig. 7 beside the paper's values")
    q.add_argument("--out", default="paper-out", help="directory for the PNG files (default paper-out)")
    q.add_argument("--json", action="store_true", help="also write paper.json")
    add_body_arguments(q)
    q.set_defaults(func=cmd_paper)

    q = sub.add_parser("simulate", help="offline closed loop of law (12) on the bilinear plant")
    design_args(q)
    q.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    q.add_argument("--control-rate", type=float, default=1000.0, help="law sampling rate in Hz, 0 = continuous (default 1000)")
    q.add_argument("--plant-step", type=float, default=1e-3, help="RK4 step of the plant in s (default 1e-3)")
    q.add_argument("--seed", type=int, default=0, help="seed of the random initial state (default 0)")
    q.add_argument("--model", choices=("bilinear", "nonlinear"), default="bilinear", help="the body to drive (default bilinear)")
    q.add_argument("--world", default=None, metavar="SPEC",
                   help="a world apart from the model (key=value pairs or a YAML file; see fliptail up --help)")
    q.add_argument("--speed-loop", action="store_true", help="close the outer speed loop (needs --control-rate > 0)")
    q.set_defaults(func=cmd_simulate)

    q = sub.add_parser("study", help="Table II: designs for several α applied to the nonlinear body (μ_t = 0)")
    q.add_argument("--out", default="study-out", help="directory for table_ii.md, study.json, study.png")
    q.add_argument("--alphas", type=float, nargs="+", default=[0.27, 0.53, 1.07, 1.6], help="amplitudes α in rad")
    q.add_argument("--eta", type=float, default=2.0, help="slope η of ε(x) (15) (default 2)")
    q.add_argument("--kappa", type=float, default=5.0, help="body stiffness κ of the study's body (default 5)")
    q.add_argument("--duration", type=float, default=120.0, help="simulated seconds per case (default 120)")
    q.add_argument("--plant-step", type=float, default=2e-3, help="RK4 step of the loop-off runs (continuous-time law), s")
    q.add_argument("--speed-loop", action="store_true", help="also run every case with the speed loop on (law at 200 Hz)")
    q.set_defaults(func=cmd_study)

    q = sub.add_parser("robustness", help="the robustness map: the nominal design in mismatched worlds, loop off and on")
    q.add_argument("--out", default="robustness-out", help="directory for cases.csv, heatmap.png, report.md, summary.json")
    q.add_argument("--speed", type=float, default=0.3, help="target speed of the nominal design, m/s (default 0.3)")
    q.add_argument("--duration", type=float, default=60.0, help="simulated seconds per closed loop (default 60)")
    q.add_argument("--control-rate", type=float, default=200.0, help="law sampling rate, Hz (default 200, as the graph)")
    q.add_argument("--grid", type=int, nargs=2, default=[9, 9], metavar=("NMU", "NKAPPA"),
                   help="grid points over μ_n × κ for the heatmaps (default 9 9)")
    q.add_argument("--samples", type=int, default=419, help="Monte Carlo worlds (default 419: with the grid, 1,000 loops)")
    q.add_argument("--seed", type=int, default=0, help="seed of the draw and of the initial states (default 0)")
    for name, flag, (lo, hi) in (("mu_n", "--mu-n", (0.5, 1.5)), ("mu_t", "--mu-t", (0.0, 3.0)),
                                 ("kappa", "--kappa", (0.7, 1.3)), ("m_o", "--m-o", (0.7, 1.3))):
        q.add_argument(flag, dest=name, type=float, nargs=2, default=[lo, hi], metavar=("LO", "HI"),
                       help=f"range of the world's {name} as a factor on the model's (default {lo:g} {hi:g})")
    q.add_argument("--tolerance", type=float, default=0.005,
                   help="entrained: cycle-to-cycle change of period and amplitude below this (default 0.005)")
    q.add_argument("--model", choices=("bilinear", "nonlinear"), default="bilinear",
                   help="the worlds' body: the bilinear model (1)-(2) or the exact nonlinear fliptail (default bilinear)")
    q.add_argument("--alpha-max", type=float, default=3.0,
                   help="largest amplitude α (rad) the speed loop may command, as the designer's alpha_max (default 3)")
    q.add_argument("--chunk", type=int, default=20, help="cases per task handed to the executor (default 20)")
    q.add_argument("--workers", type=int, default=None, help="local worker processes (default: the CPU count)")
    q.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the chunks on this Dask distributed scheduler instead (pip install distributed)")
    q.add_argument("--no-floquet", action="store_true", help="skip the nominal case's Floquet multipliers")
    q.set_defaults(func=cmd_robustness)

    q = sub.add_parser("analyze", help="per-segment analysis of a recorded bag (MCAP or sqlite3)")
    q.add_argument("bag", help="rosbag2 bag directory")
    q.add_argument("--out", default=None, help="also write analysis.json and the figures here")
    q.add_argument("--periods", type=int, default=10, help="averaging window in periods (default 10)")
    q.add_argument("--half-length", type=float, default=0.05, help="l_o of the recorded body, for the snapshots")
    q.add_argument("--json", action="store_true", help="print the per-segment reports as one JSON document")
    q.set_defaults(func=cmd_analyze)

    q = sub.add_parser("reproduce", help="run the paper's cases through the ROS graph, record, write figures and report")
    q.add_argument("--out", default="reproduce-out", help="directory for the bags, figures and report.md (default reproduce-out)")
    q.add_argument("--domain-id", type=int, default=60, help="first ROS_DOMAIN_ID (one per case)")
    q.set_defaults(func=cmd_reproduce)

    q = sub.add_parser("record", help="record the stack's topics (or --topics) into a rosbag2 bag")
    q.add_argument("bag", help="bag directory to create")
    q.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="storage plugin of the bag (default mcap)")
    q.add_argument("--topics", nargs="+", default=None, help="topics to record (default: the stack's)")
    q.add_argument("--split-seconds", type=float, default=1.0, help="wall seconds per closed split (default 1)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    q.add_argument("--clock", choices=("sim", "wall"), default="sim", help="bag timestamps: /clock time (default) or wall clock")
    q.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the graph (default $ROS_DOMAIN_ID, else 0)")
    q.set_defaults(func=cmd_record)

    q = sub.add_parser("up", help="start the ROS graph: simulator, controller and designer processes")
    q.add_argument("--params", default=None, help="ROS parameter file (default config/fliptail.yaml)")
    q.add_argument("--duration", type=float, default=None, help="simulated seconds (default 60, or the scenario's)")
    q.add_argument("--scenario", default=None, help="YAML file of timed designer changes (e.g. config/fig8.yaml)")
    q.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID for the graph (default $ROS_DOMAIN_ID, else ROS's default 0); discovery stays on localhost")
    q.add_argument("--mode", choices=("lockstep", "realtime"), default=None, help="simulator mode (default: the file's)")
    q.add_argument("--control-rate", type=float, default=None, help="control rate in Hz (default: the file's, 200)")
    q.add_argument("--seed", type=int, default=None, help="seed of the initial state (default: the file's)")
    q.add_argument("--model", choices=("bilinear", "nonlinear"), default=None, help="the simulated body (default: the file's)")
    q.add_argument("--world", default=None, metavar="SPEC",
                   help="a simulated world apart from the model: key=value pairs (mu_n=0.75,mu_t=0.03) or a YAML file "
                        "(config/world_*.yaml); keys m_o, l_o, mu_n, mu_t, kappa, model")
    q.add_argument("--speed-loop", action="store_true", help="close the outer speed loop from t = 0 (the designer moves v_cmd)")
    q.add_argument("--respawn", default="", metavar="NODES",
                   help="restart these children, with the same command line, when they die (comma-separated: controller, "
                        "designer); without it a dead child stops the rest")
    q.add_argument("--quiet", action="store_true", help="no live line and no second-terminal lines")
    q.add_argument("--no-offline", action="store_true", help="skip the offline closed-loop comparison at the end")
    q.add_argument("--json", action="store_true", help="print the final report as one JSON document on stdout (human lines on stderr)")
    q.add_argument("--report", default=None, metavar="FILE", help="also write the final report (JSON) to FILE")
    q.add_argument("--record", default=None, metavar="BAG", help="also record the run into this rosbag2 bag (MCAP)")
    q.add_argument("--overwrite", action="store_true", help="with --record: replace an existing bag")
    q.set_defaults(func=cmd_up)

    for name, func, text in (("set-speed", cmd_set_speed, "change the target speed of the running graph"),
                             ("status", cmd_status, "the running graph's design, speed and loop statistics")):
        q = sub.add_parser(name, help=text)
        if name == "set-speed":
            q.add_argument("speed", type=float, nargs="?", default=None, help="target average speed in m/s")
            q.add_argument("--kappa-eff", type=float, default=None, metavar="K",
                           help="instead of a speed: the closed-loop stiffness κ_eff at the fixed --alpha (the "
                                "designer's target_kappa_eff; the speed is Fig. 7's intersection)")
            q.add_argument("--strategy", choices=("amplitude", "stiffness"), default=None,
                           help="amplitude: solve α at the body's κ; stiffness: solve k_c at the fixed --alpha")
            q.add_argument("--alpha", type=float, default=None, help="fixed amplitude for the stiffness strategy, rad")
            loop = q.add_mutually_exclusive_group()
            loop.add_argument("--speed-loop", dest="speed_loop", action="store_const", const=True, default=None,
                              help="also switch the outer speed loop on (it then holds the measured speed at SPEED)")
            loop.add_argument("--no-speed-loop", dest="speed_loop", action="store_const", const=False,
                              help="also switch the outer speed loop off (the design in force stays)")
        q.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the graph (default $ROS_DOMAIN_ID)")
        q.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for the graph (default 30)")
        q.add_argument("--json", action="store_true", help="print JSON")
        q.set_defaults(func=func)
    for q in sub.choices.values():  # the contract every subcommand keeps
        have = {o for act in q._actions for o in act.option_strings}
        if "--json" not in have:
            q.add_argument("--json", action="store_true", help="print the result as one JSON document on stdout (human "
                                                                  "lines on stderr)")
        if "--quiet" not in have:
            q.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def _negative_numbers_are_values(argv: list[str]) -> list[str]:
    """argparse reads "-nan", "-inf" and "-1e3" as options; a number is a value. A leading space keeps argparse from
    taking it for an option (float() ignores it), wherever it stands: the options after it are still options."""
    out: list[str] = []
    for k, arg in enumerate(argv):
        if k > 0 and arg.startswith("-") and not arg.startswith("--"):
            try:
                float(arg)
            except ValueError:
                out.append(arg)
                continue
            out.append(" " + arg)
            continue
        out.append(arg)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """The ``fliptail`` entry point: parse, run the command, refuse bad input in one line; returns the exit status."""
    parser = build_parser()
    args = list(sys.argv[1:] if argv is None else argv)
    Parser.json_errors = "--json" in args
    a = parser.parse_args(_negative_numbers_are_values(args))
    output.begin(bool(getattr(a, "json", False)), bool(getattr(a, "quiet", False)))
    code = 1
    try:
        code = int(a.func(a))
    except FliptailError as exc:  # refused input (ModelError, InfeasibleTarget, ConfigError, ...); bugs keep their traceback
        text = f"fliptail {a.command}: error: {exc}"
        print(text, file=sys.stderr)
        output.error(text, 2)
        code = 2
    except KeyboardInterrupt:
        output.error(f"fliptail {a.command}: interrupted", 130)
        code = 130
    finally:
        output.finish(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
