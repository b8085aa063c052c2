"""``fliptail analyze``, ``fliptail reproduce`` and ``fliptail record``: recorded runs."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from fliptail_control.app import output
from fliptail_control.commands.common import (
    client_domain,
)
from fliptail_control.runs.errors import BagError
from fliptail_sim.validation import ConfigError, integer, positive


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
        plots.power_and_work(run, reps[-1], out / "power.png")
    if a.json:
        output.emit(reports_json(reps))
    else:
        print(format_reports(reps))
    return 0


def cmd_reproduce(a: argparse.Namespace) -> int:
    """``fliptail reproduce``: the paper's cases through the ROS graph, recorded, with figures and a report."""
    from fliptail_control.app.reproduce import CaseFailed, reproduce_cases

    try:
        path = reproduce_cases(Path(a.out), a.domain_id)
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
    """Run the recorder node in this process: Ctrl-C and SIGTERM write what had arrived, then close the bag."""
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


def add_parsers(sub: Any, parents: list[argparse.ArgumentParser]) -> None:
    """The parsers of analyze, reproduce, record, each with its handler; ``parents`` carry the shared options."""
    q = sub.add_parser("analyze", parents=parents, help="per-segment analysis of a recorded bag (MCAP or sqlite3)")
    q.add_argument("bag", help="rosbag2 bag directory")
    q.add_argument("--out", default=None, help="also write analysis.json and the figures here")
    q.add_argument("--periods", type=int, default=10, help="averaging window in periods (default 10)")
    q.add_argument("--half-length", type=float, default=0.05, help="l_o of the recorded body, for the snapshots")
    q.set_defaults(func=cmd_analyze)

    q = sub.add_parser("reproduce", parents=parents, help="run the paper's cases through the ROS graph, record, write figures and report")
    q.add_argument("--out", default="reproduce-out", help="directory for the bags, figures and report.md (default reproduce-out)")
    q.add_argument("--domain-id", type=int, default=60, help="first ROS_DOMAIN_ID (one per case)")
    q.set_defaults(func=cmd_reproduce)

    q = sub.add_parser("record", parents=parents, help="record the stack's topics (or --topics) into a rosbag2 bag")
    q.add_argument("bag", help="bag directory to create")
    q.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="storage plugin of the bag (default mcap)")
    q.add_argument("--topics", nargs="+", default=None, help="topics to record (default: the stack's)")
    q.add_argument("--split-seconds", type=float, default=1.0, help="wall seconds per closed split (default 1)")
    q.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    q.add_argument("--clock", choices=("sim", "wall"), default="sim", help="bag timestamps: /clock time (default) or wall clock")
    q.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the graph (default $ROS_DOMAIN_ID, else 0)")
    q.set_defaults(func=cmd_record)
