"""Fuzz, part 1 (no graph): scenario, parameter and world files, bag directories and command-line arguments.

Seeded and bounded: every input is generated from a fixed seed, the whole part runs in well under a
minute. Every input is either accepted or refused with a FliptailError (one line, a reason, exit 2 on
the command line); nothing else may come out (a traceback is a bug). The counts are printed.
"""

from __future__ import annotations

import contextlib
import io
import random
import shutil
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from fliptail_control import cli
from fliptail_control.app.config import load_parameters, load_scenario, parse_world, world_body
from fliptail_control.runs.run_analysis import load_run
from fliptail_sim import wire
from fliptail_sim.validation import FliptailError

SEED = 20261213
TS = get_typestore(Stores.ROS2_JAZZY)
ATOMS = ["0", "-1", "1e308", "-1e308", "nan", ".nan", "-.inf", ".inf", "5e-324", "true", "null", "~", "'x'", "[]", "{}",
         "[1, 2]", "{t: 1}", "abc", "\"\"", "0.3", "300", "1e9", "-0.0", "[[1]]", "!!binary aGVsbG8=", "&a 1", "*a", "? x"]
KEYS = ["t", "duration", "steps", "kappa_eff", "target_speed", "alpha", "strategy", "eta", "method", "kappa_min", "kappa_max",
        "alpha_max", "speed_loop", "speed", "T", "", "ros__parameters", "/**", "/fliptail/simulator", "mu_n", "n", "model"]


class Tally:
    def __init__(self, what: str) -> None:
        self.what = what
        self.tried = self.refused = self.accepted = 0

    def refuse(self, exc: BaseException) -> None:
        assert isinstance(exc, FliptailError), f"{self.what}: not a refusal but {type(exc).__name__}: {exc}"
        text = str(exc)
        assert text and "\n" not in text, f"{self.what}: a refusal must be one line with a reason, got {text!r}"
        self.refused += 1

    def report(self) -> str:
        return f"{self.what}: tried {self.tried}, refused with a reason {self.refused}, accepted {self.accepted}"


def random_yaml(rng: random.Random, depth: int = 0) -> str:
    kind = rng.random()
    if depth > 2 or kind < 0.35:
        return rng.choice(ATOMS)
    if kind < 0.7:
        items = [f"{rng.choice(KEYS)}: {random_yaml(rng, depth + 1)}" for _ in range(rng.randint(0, 4))]
        return "{" + ", ".join(items) + "}"
    return "[" + ", ".join(random_yaml(rng, depth + 1) for _ in range(rng.randint(0, 4))) + "]"


def garble(rng: random.Random, text: str) -> str:
    chars = list(text)
    for _ in range(rng.randint(1, 4)):
        if chars:
            chars[rng.randrange(len(chars))] = rng.choice(":[]{}-\t'\"\n#&*!|>%@`")
    return "".join(chars)


def test_fuzz_files(tmp_path, capsys):
    rng = random.Random(SEED)
    tallies = [Tally("scenario files"), Tally("parameter files"), Tally("world specs")]
    valid_scenario = (Path(__file__).resolve().parents[1] / "config" / "fig8.yaml").read_text()
    for k in range(400):
        tally = tallies[0]
        text = random_yaml(rng) if k % 3 else garble(rng, valid_scenario)
        if k % 7 == 0:
            text = "steps:\n" + "\n".join(f"  - {random_yaml(rng)}" for _ in range(rng.randint(1, 3)))
        path = tmp_path / f"s{k}.yaml"
        path.write_text(text)
        tally.tried += 1
        try:
            load_scenario(path)
            tally.accepted += 1
        except Exception as exc:
            tally.refuse(exc)
    for k in range(200):
        tally = tallies[1]
        path = tmp_path / f"p{k}.yaml"
        path.write_text(random_yaml(rng) if k % 2 else f"/**:\n  ros__parameters: {random_yaml(rng)}\n")
        tally.tried += 1
        try:
            load_parameters(path, "/fliptail/designer")
            tally.accepted += 1
        except Exception as exc:
            tally.refuse(exc)
    model = {"n": 5, "m_o": 0.04, "l_o": 0.05, "mu_n": 0.5, "mu_t": 0.01, "kappa": 5.0}
    for _ in range(200):
        tally = tallies[2]
        spec = ",".join(f"{rng.choice(KEYS)}{rng.choice(['=', '', '=='])}{rng.choice(ATOMS)}" for _ in range(rng.randint(1, 3)))
        tally.tried += 1
        try:
            world_body(model, parse_world(spec))
            tally.accepted += 1
        except Exception as exc:
            tally.refuse(exc)
    with capsys.disabled():
        for t in tallies:
            print("\n  fuzz " + t.report())
    assert sum(t.tried for t in tallies) == 800


def _good_bag(path: Path) -> None:
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection(wire.JOINT_STATES, "sensor_msgs/msg/JointState", typestore=TS)
        T = TS.types
        for k in range(50):
            ns = k * 5_000_000
            msg = T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                                frame_id=""),
                name=["joint_1"], position=np.array([0.1 * k]), velocity=np.zeros(1), effort=np.zeros(1))
            w.write(c, ns, TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def test_fuzz_bags(tmp_path, capsys):
    """Bag directories broken in every way a disk or a user breaks them: refused in one line, never a traceback."""
    rng = random.Random(SEED + 1)
    tally = Tally("bag directories")
    template = tmp_path / "good"
    _good_bag(template)
    storage = next(template.glob("*.mcap"))
    size = storage.stat().st_size
    for k in range(60):
        bag = tmp_path / f"b{k}"
        shutil.copytree(template, bag)
        mcap = bag / storage.name
        meta = bag / "metadata.yaml"
        case = k % 10
        if case == 0:
            mcap.write_bytes(mcap.read_bytes()[: rng.randrange(size)])  # truncated
        elif case == 1:
            mcap.write_bytes(b"")  # zero length
        elif case == 2:
            meta.write_text(garble(rng, meta.read_text()))
        elif case == 3:
            meta.write_text(random_yaml(rng))
        elif case == 4:
            mcap.unlink()  # a listed split is missing
        elif case == 5:
            shutil.rmtree(bag)
            bag.mkdir()  # an empty directory
        elif case == 6:
            data = bytearray(mcap.read_bytes())
            for _ in range(20):
                data[rng.randrange(len(data))] = rng.randrange(256)
            mcap.write_bytes(bytes(data))  # flipped bytes
        elif case == 7:
            meta.write_text(meta.read_text().replace("sensor_msgs/msg/JointState", "geometry_msgs/msg/TwistStamped"))
        elif case == 8:
            shutil.rmtree(bag)
            bag.write_text("not a directory")
        else:
            meta.unlink()
        tally.tried += 1
        try:
            load_run(bag)
            tally.accepted += 1
        except Exception as exc:
            tally.refuse(exc)
    with capsys.disabled():
        print("\n  fuzz " + tally.report())
    assert tally.refused >= 50


def _argv(rng: random.Random) -> list[str]:
    cmd = rng.choice(["design", "design", "simulate", "analyze", "up", "set-speed", "status", "record", "study", "bogus", ""])
    values = ["nan", "-nan", "inf", "-1", "0", "1e308", "abc", "", "-0.0", "5e-324", "1000", "0.7", "99999", "--", "-x"]
    options = {"design": ["--speed", "--alpha", "--eta", "--kappa", "--links", "--mu-n", "--mu-t", "--link-mass", "--half-length",
                          "--strategy", "--method"],
               "simulate": ["--duration", "--control-rate", "--plant-step", "--seed", "--world"],
               "analyze": ["--periods", "--half-length", "--out"],
               "up": ["--duration", "--control-rate", "--seed", "--world", "--scenario", "--params", "--respawn", "--domain-id",
                      "--mode", "--model"],
               "set-speed": ["--alpha", "--timeout", "--strategy", "--domain-id"],
               "status": ["--timeout", "--domain-id", "--settle"],
               "record": ["--split-seconds", "--storage", "--topics"],
               "study": ["--alphas", "--duration", "--eta", "--kappa"]}.get(cmd, ["--x"])
    argv = [cmd] if cmd else []
    if cmd in ("analyze", "record"):
        argv.append(rng.choice(["/nonexistent/bag", "/dev/null", "."]))
    if cmd == "set-speed":
        argv.append(rng.choice(values))
    bad = ["nan", "-nan", "inf", "-1", "abc", "", "1e308", "5e-324"]  # refused by every option here
    pairs = []
    for k in range(rng.randint(1, 3)):
        # simulate and study would run for seconds on valid values, and the graph commands would look for a graph:
        # one option always gets a bad value (the valid paths are tested elsewhere), and it comes last, so that a
        # repeat of the same option cannot override it (argparse keeps the last)
        one_bad = k == 0 and cmd in ("simulate", "study", "up", "set-speed", "status", "record")
        pairs.append([rng.choice(options), rng.choice(bad if one_bad else values)])
    for pair in pairs[1:] + pairs[:1]:
        argv += pair
    return argv


def test_fuzz_command_line(capsys, monkeypatch):
    """Command lines that must be refused before anything runs: exit 2, one line on stderr that says what, no traceback."""
    rng = random.Random(SEED + 2)
    monkeypatch.setenv("ROS_DOMAIN_ID", "abc")  # graph commands must refuse the environment too, without starting ROS
    tally = Tally("command lines")
    for _ in range(400):
        argv = _argv(rng)
        err = io.StringIO()
        out = io.StringIO()
        tally.tried += 1
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                code = cli.main(argv)
            except SystemExit as exc:
                code = int(exc.code) if isinstance(exc.code, int) else 2
        text = err.getvalue().strip()
        if code == 0:
            tally.accepted += 1  # a valid offline command (design, a short simulate)
            continue
        assert code == 2, (argv, code, text)
        assert "Traceback" not in text, (argv, text)
        lines = [line for line in text.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("fliptail") and "error" in lines[0], (argv, text)
        tally.refused += 1
    with capsys.disabled():
        print("\n  fuzz " + tally.report())
    assert tally.refused >= 300

