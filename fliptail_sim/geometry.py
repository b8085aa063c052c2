"""Where the links are: joint positions of the two mirror chains (Section V.A, Fig. 1)."""

from __future__ import annotations

import numpy as np

from fliptail_sim.model import FloatArray


def chain_points(theta: FloatArray, x_o: float, l_o: float) -> FloatArray:
    """Joint positions (n+1, 2) of the upper chain: p_0 = (x_o, 0), p_k = p_{k−1} + 2 l_o (−cos θ_k, sin θ_k).

    The lower chain is the mirror image (y → −y).
    """
    th = np.asarray(theta, dtype=float)
    steps = 2.0 * l_o * np.column_stack([-np.cos(th), np.sin(th)])
    head = np.array([x_o, 0.0])
    return np.vstack([head, head + np.cumsum(steps, axis=0)])
