"""The layout of a simulated state: x = (θ, θ', v, x_o) of 2n + 2 entries, for one state or a trajectory of them.

Every Python reader of a state goes through these accessors (the compiled kernels index it directly, with the
same layout); a trajectory (k, 2n + 2) is read along its last axis.
"""

from __future__ import annotations

from typing import Any

from fliptail_sim.validation import FloatArray

__all__ = ["dtheta", "position", "speed", "state_name", "state_size", "theta"]


def state_size(n: int) -> int:
    """Entries of the state of a body of ``n`` joints: θ (n), θ' (n), v, x_o."""
    return 2 * n + 2


def theta(x: FloatArray, n: int) -> FloatArray:
    """Joint angles θ, rad (a view)."""
    return x[..., :n]


def dtheta(x: FloatArray, n: int) -> FloatArray:
    """Joint rates θ', rad/s (a view)."""
    return x[..., n : 2 * n]


def speed(x: FloatArray, n: int) -> Any:
    """Head velocity v, m/s (a float for one state, an array for a trajectory)."""
    return x[..., 2 * n]


def position(x: FloatArray, n: int) -> Any:
    """Head position x_o, m (a float for one state, an array for a trajectory)."""
    return x[..., 2 * n + 1]


def state_name(i: int, n: int) -> str:
    """The name of entry ``i`` of a state of ``n`` joints."""
    if i < n:
        return f"θ_{i + 1}"
    if i < 2 * n:
        return f"θ'_{i - n + 1}"
    return "v" if i == 2 * n else "x_o"
