"""Is a design safe to swim? The gait it predicts, checked against the simulator's envelope and torque limit.

A design is refused when what it predicts leaves what the simulator allows, whatever the strategy, α and η:

* its steady gait, the natural oscillation ϑ(t) = Re[z e^{jωt}] (Definition 3.1): every joint's swing |z_i| must
  stay within ``theta_max`` and its rate ω|z_i| within ``dtheta_max``;
* the switch to it from the gait in force: law (12) of the new design (with its ε of (15), so η counts) run on the
  model's closed loop, sampled and held at the simulator's control period, from the gait in force at several of
  its phases, for a few of the new design's periods. The run must stay inside the envelope (|θ_i|, |θ'_i|, |v|)
  and its torque within ``torque_limit`` (the simulator saturates beyond it, which law (12) does not know).

The limits of α and η that a refusal names come from the same prediction (:func:`largest_safe`), not from a
table: they are what this body can swim from where it is.

The switch runs take the Python loop until :func:`load_kernel` has loaded the compiled loop's kernel in this process
(from numba's cache in about 0.3 s, or compiled once per install in about 8 s), then the compiled loop: the same
numbers (the compiled loop is the Python loop bit for bit), 25 times faster (a refusal that names the largest safe η
runs 14 switches: 3.6 s on the Python loop, 0.18 s compiled). The designer loads it on a thread of its own at start.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import Design
from fliptail_sim.plant import BilinearPlant, make_state
from fliptail_sim.stepping import TORQUE_LIMIT, Envelope
from fliptail_sim.validation import DivergenceError, FliptailError

__all__ = ["GaitLimits", "UnsafeDesign", "check_design", "largest_safe", "load_kernel", "steady_violation",
           "switch_violation"]

#: Phases of the gait in force at which the switch is tried (the worst one counts).
SWITCH_PHASES = 4
#: Periods of the new design the switch is followed for, and at least this many seconds.
SWITCH_PERIODS, SWITCH_MIN_SECONDS = 6.0, 3.0
#: Set once the compiled loop's kernel is loaded in this process (:func:`load_kernel`).
KERNEL_LOADED = threading.Event()


class UnsafeDesign(FliptailError):
    """A design whose predicted gait leaves the simulator's envelope or torque limit."""


@dataclass(frozen=True)
class GaitLimits:
    """What the simulator allows (its parameters of the same names) and how it samples the law."""

    envelope: Envelope = field(default_factory=Envelope)
    torque_limit: float = TORQUE_LIMIT
    control_period: float = 0.005
    plant_step: float = 0.005


def steady_violation(design: Design, limits: GaitLimits) -> str | None:
    """What the steady gait of ``design`` would leave, naming the joint and the largest α that stays inside; or None."""
    osc = design.oscillation
    amp = np.abs(osc.z)
    i = int(np.argmax(amp))
    env = limits.envelope
    unit = float(amp[i]) / osc.alpha  # swing of the widest joint per radian of α (this mode shape)
    if amp[i] > env.theta_max:
        return (f"α = {osc.alpha:.4g} rad swings joint {i + 1} through ±{amp[i]:.4g} rad, beyond the envelope's theta_max "
                f"{env.theta_max:.4g} rad; this mode stays inside for α ≤ {env.theta_max / unit:.4g} rad")
    rate = osc.omega * amp[i]
    if rate > env.dtheta_max:
        return (f"α = {osc.alpha:.4g} rad at ω = {osc.omega:.4g} rad/s moves joint {i + 1} at up to {rate:.4g} rad/s, beyond "
                f"the envelope's dtheta_max {env.dtheta_max:.4g} rad/s; this mode stays inside for "
                f"α ≤ {env.dtheta_max / (osc.omega * unit):.4g} rad")
    return None


def switch_violation(current: Design, design: Design, limits: GaitLimits) -> str | None:
    """What the switch from the gait of ``current`` to ``design`` would leave on the model's closed loop; or None.

    The model's plant and law (12) are the same objects the offline loop and the graph run (:func:`simulate`); the
    run is unsaturated, so any torque beyond ``torque_limit`` is a torque the simulator would have cut.
    """
    plant = BilinearPlant(design.model)
    law = design.law()
    old = current.oscillation
    v0 = float(current.predicted_speed)
    duration = max(SWITCH_PERIODS * design.oscillation.period, SWITCH_MIN_SECONDS)
    worst: tuple[float, float, int] = (0.0, 0.0, 0)
    for k in range(SWITCH_PHASES):
        w = old.z * complex(math.cos(2 * math.pi * k / SWITCH_PHASES), math.sin(2 * math.pi * k / SWITCH_PHASES))
        x0 = make_state(w.real, (1j * old.omega * w).real, v0)
        try:
            tr = simulate(plant, law, x0, duration, limits.control_period, limits.plant_step, envelope=limits.envelope,
                          reference=not KERNEL_LOADED.is_set(),  # never a compilation inside a request
                          torque_limit=math.inf, command_limit=math.inf)
        except DivergenceError as exc:
            return f"the switch from the gait in force leaves the envelope: {exc}"
        peak = np.abs(tr.tau).max(axis=1)
        j = int(np.argmax(peak))
        if peak[j] > worst[0]:
            worst = (float(peak[j]), float(tr.t[j]), int(np.argmax(np.abs(tr.tau[j]))))
    if worst[0] > limits.torque_limit:
        return (f"the switch from the gait in force needs |τ_{worst[2] + 1}| = {worst[0]:.4g} N·m at {worst[1]:.3g} s after "
                f"it, beyond the simulator's torque_limit {limits.torque_limit:g} N·m")
    return None


def load_kernel(design: Design, limits: GaitLimits) -> None:
    """Load (or compile) the compiled loop's kernel with a switch of ``design`` to itself, then let every switch check
    of this process use it (:data:`KERNEL_LOADED`)."""
    plant = BilinearPlant(design.model)
    osc = design.oscillation
    x0 = make_state(osc.z.real, (1j * osc.omega * osc.z).real, float(design.predicted_speed))
    simulate(plant, design.law(), x0, 2 * limits.control_period, limits.control_period, limits.plant_step,
             envelope=limits.envelope, torque_limit=math.inf, command_limit=math.inf)
    KERNEL_LOADED.set()


def check_design(design: Design, limits: GaitLimits, current: Design | None = None) -> None:
    """Raise :class:`UnsafeDesign` with the reason when the predicted gait of ``design`` (from ``current``'s, when
    given) leaves ``limits``; the reason names the largest safe η when a smaller η would do."""
    why = steady_violation(design, limits)
    if why is None and current is not None:
        why = switch_violation(current, design, limits)
        if why is not None and design.eta > 0:
            safe = largest_safe(lambda eta: switch_violation(current, replace(design, eta=eta), limits) is None, 0.0,
                                design.eta)
            why += (f"; with this design η ≤ {math.floor(safe * 100) / 100:g} s is predicted safe" if safe is not None else
                    "; no η ≥ 0 makes this switch safe")
    if why is not None:
        raise UnsafeDesign(why)


def largest_safe(safe: Callable[[float], bool], lo: float, hi: float, iterations: int = 12) -> float | None:
    """The largest x in [lo, hi] with ``safe(x)`` by bisection (safety assumed to hold below a threshold); None when
    not even ``lo`` is safe."""
    if not safe(lo):
        return None
    if safe(hi):
        return hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if safe(mid) else (lo, mid)
    return lo
