"""What an offline closed loop returns: the samples at the control instants and the speed loop's updates."""

from __future__ import annotations

from dataclasses import dataclass, field

from fliptail_sim.validation import FloatArray

__all__ = ["LoopEvent", "Trajectory"]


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
        return int(self.tau.shape[1])

    @property
    def theta(self) -> FloatArray:
        return self.state[:, : self.n]

    @property
    def dtheta(self) -> FloatArray:
        return self.state[:, self.n : 2 * self.n]

    @property
    def v(self) -> FloatArray:
        return self.state[:, 2 * self.n]

    @property
    def x(self) -> FloatArray:
        return self.state[:, 2 * self.n + 1]
