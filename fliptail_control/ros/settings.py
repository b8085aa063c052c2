"""Parameters shared by the nodes: the body (Section V.A), the design settings and the simulator's limits.

What the settings mean is :mod:`fliptail_control.policy.requests`'s; this module only declares and reads them.

The parameter file (config/fliptail.yaml) sets them once under ``/**`` for every node.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node

from fliptail_control.policy.requests import DEFAULTS, SETTINGS, design_from_values, merge_request
from fliptail_control.policy.safety import GaitLimits
from fliptail_control.theory.consistency import METHODS
from fliptail_control.theory.design import DEFAULT_ALPHA_MAX, DEFAULT_KAPPA_RANGE
from fliptail_control.theory.strategies import STRATEGIES, STRATEGY_TEXT
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros.plumbing import body_from_node, declare_body
from fliptail_sim.stepping import Envelope

__all__ = ["DEFAULTS", "SETTINGS", "body_from_node", "declare_body", "declare_limits", "declare_settings",
           "design_from_values", "merge_request", "settings_from_node"]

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
        "strategy": ("amplitude", rc.choice_descriptor(STRATEGIES, STRATEGY_TEXT, read_only)),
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


def declare_limits(node: Node) -> GaitLimits:
    """Declare (read-only) what the simulator allows, under the simulator's own parameter names (the parameter file
    sets them for every node), and return them: the designer refuses a design whose predicted gait leaves them."""
    d = GaitLimits()
    e = d.envelope
    table = {
        "control_period": (d.control_period, rc.float_range(1e-4, 1.0, "the simulator's torque hold time, s (the law's "
                                                                        "sampling the designer predicts with)", True)),
        "plant_step": (d.plant_step, rc.float_range(1e-5, 0.1, "the simulator's RK4 step, s", True)),
        "torque_limit": (d.torque_limit, rc.float_range(1e-3, 10.0, "the simulator's |τ_i| limit, N·m: a design whose "
                                                                     "predicted torque exceeds it is refused", True)),
        "theta_max": (e.theta_max, rc.float_range(0.1, 100.0, "the simulator's envelope: largest |θ_i|, rad", True)),
        "dtheta_max": (e.dtheta_max, rc.float_range(0.1, 1e5, "the simulator's envelope: largest |θ'_i|, rad/s", True)),
        "speed_max": (e.speed_max, rc.float_range(0.01, 1e3, "the simulator's envelope: largest |v|, m/s", True)),
    }
    values = {name: float(node.declare_parameter(name, default, desc).value) for name, (default, desc) in table.items()}
    return GaitLimits(Envelope.from_mapping(values), values["torque_limit"],
                      values["control_period"], values["plant_step"])


def settings_from_node(node: Node) -> dict[str, Any]:
    """The node's design settings (SETTINGS) as they are in force."""
    return {k: node.get_parameter(k).value for k in SETTINGS}
