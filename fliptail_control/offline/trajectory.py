"""What an offline closed loop returns (the samples at the control instants and the speed loop's updates), and the
two steps every form of the loop shares: the control instants, and the speed loop's sample at one of them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from fliptail_sim import state, wire
from fliptail_sim.validation import FloatArray

if TYPE_CHECKING:
    from fliptail_control.theory.design import Design
    from fliptail_control.theory.speed_loop import SpeedLoop

__all__ = ["LoopEvent", "Trajectory", "control_instants", "instant_at", "loop_sample"]


@dataclass(frozen=True)
class LoopEvent:
    """An update (or a target change) of the speed loop: when, the target, the new v_cmd, what was measured."""

    t: float
    target: float
    v_cmd: float
    measured: float
    kappa_eff: float
    alpha: float


@dataclass(frozen=True)
class Trajectory:
    """Samples at the control instants: t (k,), state (k, 2n+2) = (θ, θ', v, x_o), tau (k, n)
    (the torque applied from t[k] to t[k+1])."""

    t: FloatArray
    state: FloatArray
    tau: FloatArray
    loop: list[LoopEvent] = field(default_factory=list)

    @property
    def n(self) -> int:
        """Joints per chain."""
        return int(self.tau.shape[1])

    @property
    def theta(self) -> FloatArray:
        """Joint angles θ (k, n), rad."""
        return state.theta(self.state, self.n)

    @property
    def dtheta(self) -> FloatArray:
        """Joint rates θ' (k, n), rad/s."""
        return state.dtheta(self.state, self.n)

    @property
    def v(self) -> FloatArray:
        """Head velocity v (k,), m/s."""
        return state.speed(self.state, self.n)

    @property
    def x(self) -> FloatArray:
        """Head position x_o (k,), m."""
        return state.position(self.state, self.n)


def control_instants(control_period: float, steps: int) -> FloatArray:
    """t_0 … t_steps: the stamps the simulator node would put out (whole nanoseconds of the control period)."""
    period_ns = round(control_period * 1e9)
    return np.array([wire.seconds(k * period_ns) for k in range(steps + 1)])


def instant_at(ts: FloatArray, t: float) -> int:
    """The index of the first control instant at or after t (to 1e-12 s)."""
    return int(np.searchsorted(ts, t - 1e-12))


def loop_sample(loop: SpeedLoop, t: float, v: float, targets: Sequence[float], events: list[LoopEvent]) -> Design | None:
    """The speed loop at control instant t, in the order a lockstep run keeps: the target changes due, then its
    sample of v(t). An update or a target change is appended to ``events``. Returns the design it moved to, or None."""
    updates = loop.updates
    changed = None
    for target in targets:
        changed = loop.set_target(target) or changed
    changed = loop.observe(t, v) or changed
    if changed is not None or loop.updates > updates:
        events.append(LoopEvent(t, loop.target, loop.v_cmd, loop.measured, loop.design.kappa_eff, loop.design.alpha))
    return changed
