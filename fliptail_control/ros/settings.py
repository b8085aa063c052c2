"""Parameters shared by the nodes: the body (Section V.A) and the design settings.

The parameter file (config/fliptail.yaml) sets them once under ``/**`` for every node.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rclpy.node import Node

from fliptail_control.theory.consistency import METHODS
from fliptail_control.theory.design import (
    DEFAULT_ALPHA_MAX,
    DEFAULT_KAPPA_RANGE,
    STRATEGIES,
    Design,
    design_at_stiffness,
    design_from_settings,
)
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros.plumbing import body_from_node, declare_body
from fliptail_sim.validation import ConfigError

__all__ = ["body_from_node", "declare_body", "declare_settings", "design_from_values", "merge_request", "settings_from_node"]

SETTINGS = ("target_speed", "target_kappa_eff", "strategy", "alpha", "eta", "method", "kappa_min", "kappa_max", "alpha_max")
#: A setting the parameter file leaves out takes the library's default.
DEFAULTS: dict[str, object] = {"kappa_min": DEFAULT_KAPPA_RANGE[0], "kappa_max": DEFAULT_KAPPA_RANGE[1], "alpha_max": DEFAULT_ALPHA_MAX,
                               "target_kappa_eff": 0.0}


def declare_settings(node: Node, read_only: bool, skip: tuple[str, ...] = ()) -> None:
    """Declare the design settings (all of SETTINGS but ``skip``)."""
    lo, hi = DEFAULT_KAPPA_RANGE
    table = {
        "target_speed": (0.3, rc.float_range(1e-3, 10.0, "target average speed, m/s (the design speed v_o without the speed "
                                                         "loop; the speed the loop holds with it)", read_only)),
        "target_kappa_eff": (0.0, rc.float_range(0.0, 1e4, "a stiffness request instead of a speed: the closed-loop κ_eff at "
                                                          "the fixed alpha (stiffness strategy); v_o is then Fig. 7's "
                                                          "intersection f(v_o, α) = v_o. 0: the target is target_speed",
                                                          read_only)),
        "strategy": ("amplitude", rc.choice_descriptor(STRATEGIES, "amplitude solves α at the body's κ, stiffness solves k_c "
                                                                   "at fixed alpha", read_only)),
        "alpha": (1.25, rc.float_range(1e-3, 10.0, "fixed amplitude α = ‖z‖ of the stiffness strategy, rad", read_only)),
        "eta": (2.0, rc.float_range(0.0, 100.0, "slope η of ε(x) = ρ_o + η(ω − x) (15), s", read_only)),
        "method": ("exact", rc.choice_descriptor(METHODS, "consistency from the exact average (7) or from f̄ (10)", read_only)),
        "kappa_min": (lo, rc.float_range(1e-3, 1e4, "lowest κ_eff of the stiffness strategy and the speed loop", read_only)),
        "kappa_max": (hi, rc.float_range(1e-3, 1e4, "highest κ_eff of the stiffness strategy and the speed loop", read_only)),
        "alpha_max": (DEFAULT_ALPHA_MAX, rc.float_range(0.01, 10.0, "largest amplitude α of the amplitude strategy and the "
                                                                      "speed loop, rad", read_only)),
    }
    for name in SETTINGS:
        if name not in skip:
            default, desc = table[name]
            node.declare_parameter(name, default, desc)


def merge_request(values: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """The settings after a request: a speed request (``target_speed`` without ``target_kappa_eff``) clears a
    stiffness request; a stiffness request (``target_kappa_eff`` > 0) means the stiffness strategy."""
    if "target_speed" in changes and "target_kappa_eff" in changes and float(changes["target_kappa_eff"]) > 0:
        raise ConfigError("give target_speed or target_kappa_eff, not both: a κ_eff request sets the speed itself "
                          "(Fig. 7's intersection at alpha)")
    merged = dict(values) | dict(changes)
    if "target_speed" in changes:
        merged["target_kappa_eff"] = 0.0
    if float(merged.get("target_kappa_eff", 0.0)) > 0:
        if "strategy" in changes and changes["strategy"] != "stiffness":
            raise ConfigError(f"target_kappa_eff is a stiffness request; strategy {changes['strategy']!r} cannot go with it "
                              "(give strategy stiffness or leave it out)")
        merged["strategy"] = "stiffness"
    return merged


def design_from_values(body: FliptailParameters, values: Mapping[str, Any]) -> Design:
    """Run the design for a settings mapping (keys of SETTINGS): for ``target_speed``, or, when
    ``target_kappa_eff`` > 0, for that κ_eff at ``alpha`` (:func:`design_at_stiffness`, Fig. 7), within
    [``kappa_min``, ``kappa_max``]."""
    kappa = float(values.get("target_kappa_eff", 0.0))
    if kappa > 0:
        lo, hi = float(values["kappa_min"]), float(values["kappa_max"])
        if not lo <= kappa <= hi:
            raise ConfigError(f"target_kappa_eff {kappa:g} is outside [kappa_min, kappa_max] = [{lo:g}, {hi:g}]")
        return design_at_stiffness(body, kappa, float(values["alpha"]), float(values["eta"]), str(values["method"]))
    return design_from_settings(
        body,
        float(values["target_speed"]),
        str(values["strategy"]),
        float(values["alpha"]),
        float(values["eta"]),
        str(values["method"]),
        (float(values["kappa_min"]), float(values["kappa_max"])),
        float(values.get("alpha_max", DEFAULT_ALPHA_MAX)),
    )


def settings_from_node(node: Node) -> dict[str, Any]:
    return {k: node.get_parameter(k).value for k in SETTINGS}
