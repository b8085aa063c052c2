"""Where a simulated state may be: the envelope the simulator stops a run at, and the offline loops raise at."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fliptail_sim.state import dtheta, position, speed, state_name, theta
from fliptail_sim.validation import FloatArray

__all__ = ["TORQUE_LIMIT", "TORQUE_LIMIT_RANGE", "Envelope", "state_name"]

#: The simulator's |τ_i| limit by default, N·m: a command beyond it is saturated (the simulator's ``torque_limit``),
#: in the graph and in the offline loops that stand for it.
TORQUE_LIMIT = 0.5
#: The values a torque limit may take, N·m: the simulator's ``torque_limit`` and the controller's ``command_limit``.
TORQUE_LIMIT_RANGE = (1e-3, 10.0)


@dataclass(frozen=True)
class Envelope:
    """Where a simulated state may be: |θ_i| ≤ theta_max, |θ'_i| ≤ dtheta_max, |v| ≤ speed_max, all finite."""

    theta_max: float = 2 * math.pi
    dtheta_max: float = 200.0
    speed_max: float = 10.0

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Envelope:
        """The envelope of a simulator's parameters (``theta_max``, ``dtheta_max``, ``speed_max``; the default's where
        one is not given)."""
        d = cls()
        return cls(float(values.get("theta_max", d.theta_max)), float(values.get("dtheta_max", d.dtheta_max)),
                   float(values.get("speed_max", d.speed_max)))

    def inside(self, state: FloatArray, n: int) -> bool:
        """Whether ``state`` = (θ, θ', v, x_o) is finite and inside (a NaN fails every comparison)."""
        a = np.abs(state)
        return bool(theta(a, n).max() <= self.theta_max and dtheta(a, n).max() <= self.dtheta_max
                    and speed(a, n) <= self.speed_max and position(a, n) < math.inf)

    def as_array(self, torque_limit: float = math.inf, command_limit: float = math.inf) -> FloatArray:
        """(θ_max, θ'_max, v_max, τ_max, τ_cmd), as the compiled loops take the limits: the check
        :func:`fliptail_sim.kernels.inside_envelope` reads the first three, the simulator's saturation
        (:func:`fliptail_sim.kernels.saturate`) the fourth, the controller's command limit
        (:func:`fliptail_sim.kernels.limit_command`) the last."""
        return np.array([self.theta_max, self.dtheta_max, self.speed_max, torque_limit, command_limit])

    def violation(self, state: FloatArray, n: int) -> str | None:
        """None when ``state`` = (θ, θ', v, x_o) is inside; else what left it."""
        if self.inside(state, n):
            return None
        if not np.all(np.isfinite(state)):
            bad = int(np.nonzero(~np.isfinite(state))[0][0])
            return f"{state_name(bad, n)} became {state[bad]}"
        for lo, hi, bound, label in ((0, n, self.theta_max, "rad"), (n, 2 * n, self.dtheta_max, "rad/s"),
                                     (2 * n, 2 * n + 1, self.speed_max, "m/s")):
            seg = np.abs(state[lo:hi])
            i = int(np.argmax(seg))
            if seg[i] > bound:
                return f"{state_name(lo + i, n)} = {state[lo + i]:.6g} {label} left the envelope ±{bound:g} {label}"
        return None

