"""What a set_parameters request to the designer means: the settings it leaves, the design it asks for, or why not.

The designer takes a target speed (``target_speed``) or a target stiffness (``target_kappa_eff`` > 0: κ_eff at the
fixed α, whose speed is Fig. 7's intersection), with the strategy (amplitude, stiffness), α, η, the consistency
method and the ranges of κ_eff and α. :func:`decide` turns the settings in force and a request into a
:class:`Decision` or raises a :class:`~fliptail_sim.validation.FliptailError` with the reason, changing nothing:

* a request that names the state in force (the speed, or the κ_eff, that is swum now) keeps the design in force;
  so does one that only clears a κ_eff request (``target_kappa_eff`` 0): its speed becomes the target;
* with the speed loop on, a new target alone moves the loop's v_cmd by the change (the loop's feed-forward), and
  loop settings alone keep the design in force;
* any other request is designed afresh (:func:`design_from_values`);
* a new design is refused when its predicted gait leaves the simulator's limits (:mod:`.safety`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fliptail_control.policy.safety import GaitLimits, check_design
from fliptail_control.theory.design import (
    DEFAULT_ALPHA_MAX,
    DEFAULT_KAPPA_RANGE,
    Design,
    design_at_stiffness,
    design_from_settings,
)
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.validation import ConfigError

__all__ = ["DEFAULTS", "LOOP_SETTINGS", "SETTINGS", "Decision", "decide", "design_from_values", "merge_request",
           "names_design"]

#: The designer's settings that shape the design.
SETTINGS = ("target_speed", "target_kappa_eff", "strategy", "alpha", "eta", "method", "kappa_min", "kappa_max", "alpha_max")
#: The designer's settings of the speed loop.
LOOP_SETTINGS = ("speed_loop", "speed_loop_gain", "speed_loop_periods", "redesign_barrier")
#: A setting the parameter file leaves out takes the library's default.
DEFAULTS: dict[str, object] = {"kappa_min": DEFAULT_KAPPA_RANGE[0], "kappa_max": DEFAULT_KAPPA_RANGE[1], "alpha_max": DEFAULT_ALPHA_MAX,
                               "target_kappa_eff": 0.0}
#: Two settings name the same value when they agree to this relative tolerance (a speed read back and sent again).
SAME = 1e-9


#: The two kinds of request, each of which replaces the other: a speed, or a stiffness (κ_eff at the fixed α).
REQUEST_KINDS = ("target_speed", "target_kappa_eff")


def combine_requests(first: Mapping[str, Any], then: Mapping[str, Any]) -> dict[str, Any]:
    """Two requests made at one instant as one: ``then``'s values win, and a request of one kind drops the other kind
    from ``first`` (a speed replaces a κ_eff request and the other way round), as :func:`merge_request` reads them."""
    merged = {k: v for k, v in first.items() if not (k in REQUEST_KINDS and any(o in then for o in REQUEST_KINDS if o != k))}
    return merged | dict(then)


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


def _same(a: float, b: float) -> bool:
    return math.isclose(float(a), float(b), rel_tol=SAME, abs_tol=1e-15)


def names_design(values: Mapping[str, Any], design: Design) -> bool:
    """Whether the settings ``values`` describe ``design``: its speed (or its κ_eff at its α), strategy, η and method,
    with the design inside the ranges of κ_eff and α they allow."""
    if str(values["method"]) != design.method or not _same(values["eta"], design.eta):
        return False
    if not float(values["kappa_min"]) * (1 - SAME) <= design.kappa_eff <= float(values["kappa_max"]) * (1 + SAME):
        if design.strategy == "stiffness":
            return False
    kappa = float(values.get("target_kappa_eff", 0.0))
    if kappa > 0:
        return design.strategy == "stiffness" and _same(kappa, design.kappa_eff) and _same(values["alpha"], design.alpha)
    if str(values["strategy"]) != design.strategy or not _same(values["target_speed"], design.target_speed):
        return False
    if design.strategy == "stiffness":
        return _same(values["alpha"], design.alpha)
    return design.alpha <= float(values.get("alpha_max", DEFAULT_ALPHA_MAX)) * (1 + SAME)


@dataclass(frozen=True)
class Decision:
    """A request accepted: the design to push, the target to hold, the settings it leaves, and whether the design in
    force simply stays."""

    design: Design
    target: float
    values: dict[str, Any]
    kept: bool


def decide(body: FliptailParameters, values_in_force: Mapping[str, Any], design_in_force: Design,
           changes: Mapping[str, Any], loop: SpeedLoop | None = None, loop_on: bool = False,
           limits: GaitLimits | None = None) -> Decision:
    """The decision on a request ``changes`` (any of SETTINGS and LOOP_SETTINGS) given the settings and the design in
    force and the speed loop (``loop``, running; ``loop_on``, whether it runs after the request); see the module
    docstring. Raises FliptailError with the reason to refuse."""
    design_changes = {k: v for k, v in changes.items() if k in SETTINGS}
    loop_changes = {k: v for k, v in changes.items() if k in LOOP_SETTINGS}
    values = merge_request(values_in_force, design_changes)
    target = float(values["target_speed"])
    if not (target > 0.0 and math.isfinite(target)):
        raise ConfigError(f"target_speed must be a finite number > 0 m/s, got {target!r}")
    only_target = set(design_changes) <= {"target_speed"}
    kept = False
    if loop_on and loop is not None and only_target and set(loop_changes) <= {"speed_loop"} and design_changes:
        design = loop.path.design(loop.v_cmd + (target - loop.target))  # the loop's feed-forward
    elif loop_on and loop is not None and not design_changes:
        design, kept = design_in_force, True  # loop settings only: the design in force stays
    elif not loop_on and names_design(values, design_in_force):
        design, kept = design_in_force, True
    else:
        design = design_from_values(body, values)
    if float(values.get("target_kappa_eff", 0.0)) > 0 or (kept and not loop_on):
        target = design.target_speed  # a stiffness request's speed is the design's (Fig. 7); so is the state in force's
        values["target_speed"] = target
    if limits is not None and not kept:
        check_design(design, limits, design_in_force)
    return Decision(design, target, values, kept)
