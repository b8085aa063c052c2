"""Parameters shared by the nodes: the body (Section V.A) and the design settings.

The parameter file (config/fliptail.yaml) sets them once under ``/**`` for every node.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from fliptail_control.theory.design import DEFAULT_KAPPA_RANGE, STRATEGIES, Design, design_from_settings
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros.plumbing import body_from_node, declare_body

__all__ = ["body_from_node", "declare_body", "declare_settings", "design_from_values", "settings_from_node"]

SETTINGS = ("target_speed", "strategy", "alpha", "eta", "method", "kappa_min", "kappa_max")


def declare_settings(node: Node, read_only: bool, skip: tuple[str, ...] = ()) -> None:
    """Declare the design settings (all of SETTINGS but ``skip``)."""
    lo, hi = DEFAULT_KAPPA_RANGE
    text = ParameterDescriptor
    table = {
        "target_speed": (0.3, rc.float_range(0.0, 10.0, "target average speed v_o, m/s", read_only)),
        "strategy": ("amplitude", text(description=f"one of {STRATEGIES}: amplitude solves α at the body's κ, "
                                       "stiffness solves k_c at fixed alpha", read_only=read_only)),
        "alpha": (1.25, rc.float_range(0.0, 10.0, "fixed amplitude α = ‖z‖ of the stiffness strategy, rad", read_only)),
        "eta": (2.0, rc.float_range(0.0, 100.0, "slope η of ε(x) = ρ_o + η(ω − x) (15)", read_only)),
        "method": ("exact", text(description="consistency from the exact average (7) or f̄ (10): exact | fbar", read_only=read_only)),
        "kappa_min": (lo, rc.float_range(1e-3, 1e4, "lowest κ_eff of the stiffness strategy", read_only)),
        "kappa_max": (hi, rc.float_range(1e-3, 1e4, "highest κ_eff of the stiffness strategy", read_only)),
    }
    for name in SETTINGS:
        if name not in skip:
            default, desc = table[name]
            node.declare_parameter(name, default, desc)


def design_from_values(body: FliptailParameters, values: Mapping[str, Any]) -> Design:
    """Run the design for a settings mapping (keys of SETTINGS)."""
    return design_from_settings(
        body,
        float(values["target_speed"]),
        str(values["strategy"]),
        float(values["alpha"]),
        float(values["eta"]),
        str(values["method"]),
        (float(values["kappa_min"]), float(values["kappa_max"])),
    )


def settings_from_node(node: Node) -> dict[str, Any]:
    return {k: node.get_parameter(k).value for k in SETTINGS}
