"""What the commands share: the refusing parser, the shared options, the body and design options, the graph client."""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NoReturn

from fliptail_control.theory.strategies import STRATEGIES
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.validation import ConfigError, in_range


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


def add_executor_arguments(q: argparse.ArgumentParser, unit: str) -> None:
    """A study's executor options (``--chunk``, ``--workers``, ``--scheduler``, ``--scheduler-timeout``); ``unit`` names
    what a chunk holds (cases, worlds)."""
    from fliptail_control.app.executors import SCHEDULER_TIMEOUT

    q.add_argument("--chunk", type=int, default=20, help=f"{unit} per task handed to the executor (default 20)")
    q.add_argument("--workers", type=int, default=None, help="local worker processes (default: the CPU count)")
    q.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the chunks on this Dask distributed scheduler instead (pip install distributed)")
    q.add_argument("--scheduler-timeout", type=float, default=SCHEDULER_TIMEOUT, metavar="S",
                   help=f"wall seconds to reach the --scheduler before giving up (default {SCHEDULER_TIMEOUT:g})")


def add_priority_argument(q: argparse.ArgumentParser) -> None:
    """``--identify-priority``: what a loop that identifies its world keeps where the identified body's natural
    oscillations do not reach the target (theory/world_design.py's PRIORITIES)."""
    from fliptail_control.theory.world_design import PRIORITIES

    q.add_argument("--identify-priority", choices=PRIORITIES, default="speed",
                   help="with --identify, where no natural oscillation of the identified body reaches the target (low "
                        "drag): speed keeps the model's design and reaches the target; shape swims the world's own "
                        "natural oscillation at the identified path's end and reports the target out of reach "
                        "(default speed)")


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


def add_design_arguments(q: argparse.ArgumentParser) -> None:
    """The design options (target speed, α, η, strategy, consistency method) and the body's."""
    q.add_argument("--speed", type=float, default=0.3, help="target average speed v_o in m/s (default 0.3)")
    q.add_argument("--alpha", type=float, default=None, help="amplitude α = ‖z‖ in rad (default: solved from consistency)")
    q.add_argument("--eta", type=float, default=2.0, help="slope η of ε(x) (15) (default 2)")
    q.add_argument("--strategy", choices=STRATEGIES, default="amplitude",
                   help="amplitude: solve α at the body's κ; stiffness: fixed --alpha, solve k_c; efficient: one k_c,i "
                        "per motor, the natural oscillation of least power at --speed (a few seconds)")
    q.add_argument("--method", choices=("exact", "fbar"), default="exact",
                   help="consistency from the exact average (7) or from f̄ (10) (default exact)")
    add_body_arguments(q)


def add_controller_options(q: argparse.ArgumentParser) -> None:
    """``--controller`` and ``--tracking-bandwidth``: law (12) or the tracking baseline (theory/tracking.py)."""
    q.add_argument("--controller", choices=("entrainment", "tracking"), default=None,
                   help="entrainment: law (12) (default); tracking: the design's natural oscillation as a fixed periodic "
                        "command, tracked by computed-torque PD feedback (the paper's standard method)")
    q.add_argument("--tracking-bandwidth", type=float, default=None, metavar="B",
                   help="tracking: error bandwidth ω_c = B × the gait frequency, critically damped on the model "
                        "(default 4; 0.1-50)")


def body_from_args(a: argparse.Namespace) -> FliptailParameters:
    """The body (Section V.A) from the command's body options."""
    return FliptailParameters(a.links, a.link_mass, a.half_length, a.mu_n, a.mu_t, a.kappa)


def design_from_args(a: argparse.Namespace) -> Any:
    """The design the design options ask for: the amplitude strategy (α solved, or ``--alpha``), the stiffness one or
    the efficient one."""
    from fliptail_control.theory.design import design_amplitude, design_efficient, design_stiffness

    body = body_from_args(a)
    if a.alpha is not None:
        in_range("--alpha", a.alpha, 0.0, 10.0, "rad", ConfigError, lo_open=True)
    if a.strategy == "stiffness":
        if a.alpha is None:
            raise ConfigError("--strategy stiffness needs --alpha (the fixed amplitude, rad)")
        return design_stiffness(body, a.speed, a.alpha, a.eta, a.method)
    if a.strategy == "efficient":
        if a.alpha is not None:
            raise ConfigError("--strategy efficient solves its own α (the consistent one): leave --alpha out")
        return design_efficient(body, a.speed, a.eta, a.method)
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
        *([f"  k_c,i       {'  '.join(f'{k:.4g}' for k in s['k_c_motor'])}  N·m/rad per motor, head to tail"]
          if any(s.get('k_c_motor') or ()) else []),
        f"  period      {s['period_s']:.4f} s   ω = {s['omega']:.4f} rad/s   ρ_o = {s['rho_o']:.4f} 1/s"
        f"   λ_o = {s['lambda_o'][0]:.4f}{s['lambda_o'][1]:+.4f}j",
        f"  phases      {ph}  deg (φ_1..φ_n)",
        f"  amplitudes  {am}  deg at α = {s['alpha']:.4f} rad",
        f"  α exact     {'—' if ax is None else f'{ax:.4f}'}   α from f̄ {'—' if af is None else f'{af:.4f}'}"
        f"   (design uses {s['method']})",
        f"  f(v_o, α) = {s['predicted_speed']:.4f} m/s   f̄(v_o, α) = {s['predicted_speed_fbar']:.4f} m/s",
    ]
    return "\n".join(lines)


def client_domain(a: argparse.Namespace) -> int:
    """The graph's domain for a client command: --domain-id, else $ROS_DOMAIN_ID, else ROS's default 0."""
    from fliptail_control.app.config import domain_id

    return domain_id(os.environ, a.domain_id)


class Client:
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
