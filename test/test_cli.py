"""The fliptail console script, run as a user would."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

CLI = [sys.executable, "-m", "fliptail_control.cli"]


def run(*args, check=True):
    p = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
    if check and p.returncode != 0:
        raise AssertionError(p.stderr)
    return p


def test_design_json():
    out = json.loads(run("design", "--speed", "0.3", "--kappa", "5", "--json").stdout)
    for key in ("period_s", "omega", "rho_o", "lambda_o", "phases_deg", "amplitudes_deg", "alpha_exact", "alpha_fbar"):
        assert key in out
    assert out["period_s"] == pytest.approx(1.22, abs=0.01)
    assert out["alpha_fbar"] == pytest.approx(1.25, abs=0.01)
    assert len(out["phases_deg"]) == 5


def test_design_table_row_and_body_options():
    text = run("design", "--speed", "0.1", "--kappa", "1", "--alpha", "0.52").stdout
    assert "2.116" in text and "period" in text
    out = json.loads(run("design", "--json", "--links", "8", "--link-mass", "0.02", "--half-length", "0.03",
                         "--mu-n", "0.5", "--mu-t", "0.01", "--speed", "0.1").stdout)
    assert len(out["amplitudes_deg"]) == 8


def test_design_refuses_bad_input():
    p = run("design", "--speed", "0.7", check=False)
    assert p.returncode == 2 and "not reachable" in p.stderr and "at most" in p.stderr
    p = run("design", "--kappa", "0", check=False)
    assert p.returncode == 2 and "kappa" in p.stderr
    p = run("design", "--speed", "nan", check=False)
    assert p.returncode == 2 and "speed" in p.stderr
    # issue 22, minor: an overflowing speed is one line (no numpy warning before it); a negative number is the value
    # it is, whatever follows it
    p = run("design", "--speed", "1e308", check=False)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "overflow a double" in p.stderr, p.stderr
    for args, what in ((("set-speed", "-0.1", "--domain-id", "55"), "got -0.1"),
                       (("set-speed", "-nan", "--json", "--domain-id", "55"), "got nan"),
                       (("design", "--speed", "-1e3", "--kappa", "5"), "got -1000.0")):
        p = run(*args, check=False)
        assert p.returncode == 2 and what in p.stderr and "unrecognized" not in p.stderr, p.stderr


def test_paper_writes_figures_and_json(tmp_path):
    p = run("paper", "--out", str(tmp_path), "--json")
    assert "Table I" in p.stderr and "Fig. 7" in p.stderr  # under --json the human lines go to stderr
    assert json.loads(p.stdout) == json.loads((tmp_path / "paper.json").read_text())  # and the one document to stdout
    for name in ("fig2.png", "fig7.png", "paper.json"):
        assert (tmp_path / name).stat().st_size > 1000
    data = json.loads((tmp_path / "paper.json").read_text())
    got = [r["intersection_fbar"] for r in data["fig7"]]
    assert got == pytest.approx([0.16, 0.22, 0.26, 0.28, 0.30], abs=0.01)
    assert data["table_i"][0]["period_s"] == pytest.approx(1.22, abs=0.01)


def test_simulate_prints_speed_beside_target():
    out = json.loads(run("simulate", "--duration", "30", "--control-rate", "0", "--plant-step", "0.002", "--json").stdout)
    assert out["average_speed"] == pytest.approx(out["target_speed"], abs=2e-3)


# ---------------------------------------------------------------------------- the CLI contract (issue 11)

def _parsers():
    import argparse

    from fliptail_control.cli import build_parser

    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return p, sub.choices


def test_every_option_of_every_command_has_help_and_the_json_quiet_contract():
    import argparse

    top, commands = _parsers()
    assert len(commands) == 15  # design paper simulate mjcf study robustness reach compare floor analyze reproduce record up
    # set-speed status
    assert all((act.help or '').strip() for act in top._actions)
    missing = [(name, act.option_strings or act.dest) for name, q in commands.items() for act in q._actions
               if not isinstance(act, argparse._HelpAction) and not (act.help or "").strip()]
    assert missing == []
    for name, q in commands.items():
        opts = {o for act in q._actions for o in act.option_strings}
        assert {"--json", "--quiet"} <= opts, name


def test_version():
    p = run("--version")
    assert p.stdout.strip().startswith("fliptail ") and p.stdout.strip().split()[1][0].isdigit()


def _one_document(p):
    """stdout holds exactly one JSON document (json.loads refuses trailing text)."""
    doc = json.loads(p.stdout)
    if p.returncode != 0:
        assert doc["status"] == p.returncode and doc["error"].startswith("fliptail"), doc
    return doc


def test_json_contract_of_every_command(tmp_path):
    """Each command with --json, a success and a failure where it runs offline: one JSON document on stdout,
    errors as {"error", "status"} with the exit status, the human lines on stderr."""
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from test_bags import write_synthetic

    write_synthetic(tmp_path / "bag", "mcap")
    (tmp_path / "exists").mkdir()
    cases = [
        (("design", "--speed", "0.3"), 0),
        (("design", "--speed", "0.8"), 2),
        (("design", "--sped", "0.3"), 2),  # argparse's own refusal
        (("simulate", "--duration", "3", "--control-rate", "200"), 0),
        (("simulate", "--duration", "0.5"), 2),
        (("study", "--alphas", "0.27", "--duration", "15", "--out", str(tmp_path / "study")), 0),
        (("study", "--alphas", "-1"), 2),
        (("reach", "--grid", "2", "2", "--duration", "10", "--out", str(tmp_path / "reach")), 0),
        (("reach", "--kappa-range", "5", "1"), 2),
        (("analyze", str(tmp_path / "bag"), "--out", str(tmp_path / "an")), 0),
        (("analyze", str(tmp_path)), 2),
        (("paper", "--out", str(tmp_path / "paper"), "--links", "1"), 2),
        (("record", str(tmp_path / "exists")), 2),
        (("reproduce", "--domain-id", "-3", "--out", str(tmp_path / "rep")), 2),
        (("up", "--duration", "-1"), 2),
        (("set-speed", "nan"), 2),
        (("set-speed", "0.25", "--timeout", "1", "--domain-id", "231"), 1),
        (("status", "--timeout", "1", "--domain-id", "231"), 1),
        (("status", "--settle", "5", "--timeout", "1"), 2),  # listening longer than it waits
    ]
    for args, status in cases:
        started = time.monotonic()
        p = run(*args, "--json", check=False)
        took = time.monotonic() - started
        assert p.returncode == status, (args, p.returncode, p.stderr[-2000:])
        if args[0] == "set-speed" and status == 1:  # --timeout bounds its waits for the graph (it waited 5 s more for
            assert took < 6.0, (args, took)  # the latched design whatever --timeout said: 6.8 s for --timeout 1)
        assert "Traceback" not in p.stderr, (args, p.stderr[-3000:])
        doc = _one_document(p)
        if status == 0:
            assert "error" not in doc, (args, doc)
        if args[0] == "analyze" and status == 0:  # one segment (no target change): Figs. 3-5, no Fig. 8 of a set point
            made = sorted(p.name for p in (tmp_path / "an").iterdir())
            assert {"fig3.png", "fig4.png", "fig5.png", "power.png", "analysis.json"} <= set(made) and "fig8.png" not in made, made
        if args[0] == "study" and status == 0:
            assert "| α rad |" in p.stderr and doc["study"]  # the table for people on stderr, the data on stdout


def test_progress_bars_only_on_a_terminal_and_not_with_quiet():
    import fcntl
    import os
    import pty
    import struct
    import termios

    def on_a_terminal(*args):
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal of 100 columns
        p = subprocess.Popen([*CLI, *args], stdout=slave, stderr=slave, close_fds=True)
        os.close(slave)
        out = b""
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            out += chunk
        p.wait(timeout=300)
        os.close(master)
        return p.returncode, out.decode(errors="replace")

    code, text = on_a_terminal("simulate", "--duration", "20", "--control-rate", "200")
    assert code == 0 and "simulate:" in text and "sim s" in text, text[-2000:]  # tqdm's bar
    code, text = on_a_terminal("simulate", "--duration", "20", "--control-rate", "200", "--quiet")
    assert code == 0 and "sim s" not in text and "average speed" in text, text[-2000:]
    piped = run("simulate", "--duration", "20", "--control-rate", "200")  # stdout a pipe: no bar
    assert "sim s" not in piped.stderr and "sim s" not in piped.stdout


def test_live_line_says_what_is_not_known_yet():
    import math

    from fliptail_control.app.up import live_text

    assert live_text(False, 0.0, math.nan, math.nan, None) is None  # nothing before the first status
    line = live_text(True, 0.0, math.nan, math.nan, None)
    assert "nan" not in line and "no state yet" in line and "not known yet" in line
    assert "+0.3000 m/s" in live_text(True, 5.0, 0.3, 0.29, 0.3)


def test_the_live_line_shows_a_hold_up_did_not_set():
    """Issue 22, item 6: the simulator's hold_at is not the one up sent: the live line says so."""
    from fliptail_control.app.up import foreign_hold, live_text

    held = {"held": True, "hold_at": 30.0, "sim_time": 30.0, "held_for": 7.2}
    assert foreign_hold(held, {"hold_at": 30.0}) == ""  # up's own hold (a scenario step)
    assert foreign_hold({**held, "held": False}, {"hold_at": 0.0}) == ""
    assert foreign_hold({**held, "held_for": 0.3}, {"hold_at": 0.0}) == ""  # up's own, just moved on: the status lags
    note = foreign_hold(held, {"hold_at": 0.0})
    assert "HELD at t = 30.00 s by a hold_at up did not set" in note and "7 s" in note
    assert live_text(True, 30.0, 0.3, 0.3, 0.3, note).endswith(note)


def test_a_blocked_teardown_after_ctrl_c_still_ends_and_says_why(tmp_path):
    """up's last resort after a stop (a teardown that blocks past STOP_DEADLINE): exit with the stop's code, one
    line saying so, every thread's stack in the file the line names; a thread stuck in a wait shows there."""
    code = ("import threading, time\n"
            "from fliptail_control.app.up import leave_blocked_stop\n"
            "threading.Thread(target=lambda: time.sleep(60), name='stuck', daemon=True).start()\n"
            "leave_blocked_stop(130)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "TMPDIR": str(tmp_path)})
    assert p.returncode == 130
    (line,) = p.stderr.strip().splitlines()
    assert line.startswith("fliptail up: the teardown had not ended 40 s after the stop; leaving with exit 130")
    dump = Path(line.rsplit(" ", 1)[1]).read_text()
    assert dump.count("(most recent call first)") == 2 and "in <lambda>" in dump and "in leave_blocked_stop" in dump


def test_a_stopped_up_leaves_past_a_blocked_finalization():
    """After a stopped run's teardown, up leaves with the stop's code at once, its output flushed: a thread that would
    hold the interpreter's exit (as a DDS participant's destruction can) does not (leave_stopped). Other codes return."""
    code = ("import sys, threading, time\n"
            "from fliptail_control.app.interrupt import leave_stopped\n"
            "threading.Thread(target=lambda: time.sleep(120), name='holds-exit').start()\n"
            "leave_stopped(0)\n"
            "print('report', end='')\n"
            "print('stopped', end='', file=sys.stderr)\n"
            "leave_stopped(130)\n")
    start = time.monotonic()
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 130 and p.stdout == "report" and p.stderr == "stopped", (p.returncode, p.stdout, p.stderr)
    assert time.monotonic() - start < 30


def test_ctrl_c_while_the_commands_import_is_one_line_and_130(monkeypatch, capsys):
    """A Ctrl-C in the first second, while the commands' modules import: exit 130 and one line (with --json, the
    error document too), not a traceback from inside an import."""
    from fliptail_control import cli

    def interrupted() -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["design", "--target-speed", "0.3"]) == 130
    out, err = capsys.readouterr()
    assert (out, err) == ("", "fliptail: interrupted\n")
    assert cli.main(["design", "--json"]) == 130
    out, err = capsys.readouterr()
    assert json.loads(out) == {"error": "fliptail: interrupted", "status": 130} and err == "fliptail: interrupted\n"


def _swallowed_ctrl_c() -> None:
    """A SIGINT to this process whose KeyboardInterrupt something swallows, as a finalizer ("Exception ignored in")
    or a C extension's initialisation can."""
    import signal

    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)  # the handler runs here, and raises
    except BaseException:  # the point: what a library does with it
        pass


def test_a_ctrl_c_that_a_library_swallows_still_ends_the_command_with_130(monkeypatch, capsys):
    """A Ctrl-C while the commands import, whose KeyboardInterrupt is swallowed: the command does not run, one line
    and 130. One swallowed while a command runs: the command's result is not passed off as a success (130, the JSON
    document says interrupted). An error after a Ctrl-C (a C extension reports the interrupt as an ImportError) is the
    interruption too. A fresh-clone CI run saw `fliptail up` run its full 300 s and exit 0 after a SIGINT at 0.78 s."""
    import signal

    from fliptail_control import cli
    from fliptail_control.app import interrupt
    from fliptail_control.commands import design

    handler = signal.getsignal(signal.SIGINT)
    real_parser = cli.build_parser
    try:
        monkeypatch.setitem(interrupt._seen, "sigint", False)

        def parser_swallowing():
            _swallowed_ctrl_c()
            return real_parser()

        monkeypatch.setattr(cli, "build_parser", parser_swallowing)
        assert cli.main(["design", "--speed", "0.3"]) == 130
        out, err = capsys.readouterr()
        assert (out, err) == ("", "fliptail: interrupted\n")

        monkeypatch.setitem(interrupt._seen, "sigint", False)

        def parser_broken_by_it():  # the import cut short, then another that finds the module half made
            _swallowed_ctrl_c()
            raise AttributeError("partially initialized module 'numba.core.types' has no attribute 'misc'")

        monkeypatch.setattr(cli, "build_parser", parser_broken_by_it)
        assert cli.main(["design", "--json"]) == 130
        out, err = capsys.readouterr()
        assert json.loads(out) == {"error": "fliptail: interrupted", "status": 130} and err == "fliptail: interrupted\n"
        monkeypatch.setattr(cli, "build_parser", real_parser)

        monkeypatch.setitem(interrupt._seen, "sigint", False)
        ran = []

        def command_swallowing(a):
            _swallowed_ctrl_c()
            ran.append(a.command)
            return 0

        monkeypatch.setattr(design, "cmd_design", command_swallowing)
        assert cli.main(["design", "--speed", "0.3", "--json"]) == 130 and ran == ["design"]
        out, err = capsys.readouterr()
        assert json.loads(out) == {"error": "fliptail design: interrupted", "status": 130}
        assert err == "fliptail design: interrupted\n"

        monkeypatch.setitem(interrupt._seen, "sigint", False)

        def command_failing(a):
            _swallowed_ctrl_c()
            raise ImportError("generic_type: type already registered")

        monkeypatch.setattr(design, "cmd_design", command_failing)
        assert cli.main(["design", "--speed", "0.3"]) == 130
        assert capsys.readouterr().err == "fliptail design: interrupted\n"

        monkeypatch.setitem(interrupt._seen, "sigint", False)

        def command_interrupted(a):  # a Ctrl-C that nothing swallowed: the same one line
            raise KeyboardInterrupt

        monkeypatch.setattr(design, "cmd_design", command_interrupted)
        assert cli.main(["design", "--speed", "0.3"]) == 130
        assert capsys.readouterr().err == "fliptail design: interrupted\n"

        monkeypatch.setitem(interrupt._seen, "sigint", False)  # without a Ctrl-C, the same error is a bug: its traceback

        def command_broken(a):
            raise ImportError("generic_type: type already registered")

        monkeypatch.setattr(design, "cmd_design", command_broken)
        with pytest.raises(ImportError, match="already registered"):
            cli.main(["design", "--speed", "0.3"])
    finally:
        signal.signal(signal.SIGINT, handler)
