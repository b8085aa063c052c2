"""The ``fliptail`` command line: offline design and paper reproduction, and the ROS graph.

Every subcommand refuses bad input with a one-line reason on stderr and exit status 2. Every subcommand takes
``--json`` (exactly one JSON document on stdout, errors included as ``{"error": ..., "status": N}``; every human
line on stderr) and ``--quiet`` (no progress bars or live lines), from one parent parser. Each command's parser sits
beside its handler in :mod:`fliptail_control.commands`; this module only assembles them and dispatches.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from fliptail_control.app import interrupt


def shared_options() -> argparse.ArgumentParser:
    """The parent parser of every command: ``--json`` and ``--quiet``."""
    shared = argparse.ArgumentParser(add_help=False)
    shared.add_argument("--json", action="store_true", help="print the result as one JSON document on stdout (human "
                                                            "lines on stderr)")
    shared.add_argument("--quiet", action="store_true", help="no progress bars or live lines")
    return shared


def build_parser() -> argparse.ArgumentParser:
    """The command line: one subcommand per command, each with its handler (importing every command's module)."""
    from fliptail_control.commands import compare, design, graph, runs, simulate, studies
    from fliptail_control.commands.common import Parser, package_version

    p = Parser(prog="fliptail", description="Natural-oscillation control of the fliptail swimmer.")
    p.add_argument("--version", action="version", version=f"fliptail {package_version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND",
                           help="one of the commands below; fliptail COMMAND --help lists its options")

    parents = [shared_options()]
    for module in (design, simulate, studies, compare, runs, graph):
        module.add_parsers(sub, parents)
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


def _interrupted_importing(args: Sequence[str]) -> int:
    """Say that the command line was interrupted before its command ran (the JSON document too): exit status 130."""
    print("fliptail: interrupted", file=sys.stderr)
    if "--json" in args:
        print(json.dumps({"error": "fliptail: interrupted", "status": 130}))
    return 130


def _interrupted(command: str) -> int:
    """Say that ``command`` was interrupted (stderr, and the JSON document): exit status 130."""
    from fliptail_control.app import output

    print(f"fliptail {command}: interrupted", file=sys.stderr)
    output.error(f"fliptail {command}: interrupted", 130)
    return 130


def main(argv: Sequence[str] | None = None) -> int:
    """The ``fliptail`` entry point: parse, run the command, refuse bad input in one line; returns the exit status.

    A Ctrl-C while the commands' modules still import (numpy, scipy: most of the first second) ends with exit 130
    and one line, as it does once a command runs, not with a traceback from inside an import. (A Ctrl-C before the
    interpreter's own handler is in place, which with the PyPI ROS wheels includes their re-exec of the interpreter
    at start-up, ends the process by the signal itself: no output, and a shell reports status 130 all the same.)"""
    args = list(sys.argv[1:] if argv is None else argv)
    # a Ctrl-C is remembered, whatever swallows its KeyboardInterrupt (app/interrupt.py); up takes SIGINT even where
    # the parent left it ignored (a background job of a script), from here on, as up.py does once it runs
    if args[:1] == ["up"]:
        interrupt.take()
    else:
        interrupt.install()
    try:
        parser = build_parser()
        from fliptail_control.app import output
        from fliptail_control.commands.common import Parser
        from fliptail_sim.validation import FliptailError
        interrupt.check()
    except Exception:
        if not interrupt.interrupted():
            raise  # a bug keeps its traceback
        # an import a Ctrl-C cut short, whose KeyboardInterrupt a library swallowed: a later import then fails (one
        # run: "partially initialized module 'numba.core.types' has no attribute 'misc'")
        return _interrupted_importing(args)
    except KeyboardInterrupt:
        return _interrupted_importing(args)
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
    except KeyboardInterrupt:  # one line, as a refusal is (up, which stops its nodes first, has said so too)
        code = _interrupted(a.command)
    except Exception:
        if not interrupt.interrupted():
            raise  # a bug keeps its traceback
        # the error of an interrupted import or call (a C extension reports a KeyboardInterrupt as an ImportError)
        code = _interrupted(a.command)
    finally:
        if interrupt.interrupted() and code not in interrupt.STOPPED:  # the command went on past a swallowed Ctrl-C
            code = _interrupted(a.command)
        output.finish(code)
    if a.command == "up":  # a stopped run leaves at once, past the interpreter's finalization (see leave_stopped)
        interrupt.leave_stopped(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
