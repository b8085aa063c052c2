"""The simulator's trail (:mod:`fliptail_sim.trail`) on the wire, both ways: the ``~/trail`` message the simulator
publishes once at the end of a run, and its reading by ``fliptail up``'s monitor. A std_msgs/Float64MultiArray,
dimension 0 the steps and dimension 1 the columns, labelled with their names, row-major."""

from __future__ import annotations

import array
from typing import NamedTuple

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fliptail_sim.trail import trail_columns
from fliptail_sim.validation import FloatArray

__all__ = ["TrailRows", "trail_message", "trail_rows"]


def trail_message(rows: FloatArray, n: int) -> Float64MultiArray:
    """The trail's rows (:mod:`fliptail_sim.trail`) as a Float64MultiArray: dimension 0 the steps, dimension 1 the
    columns, labelled with their names (t, v, theta_1.., tau_1..), row-major."""
    cols = trail_columns(n)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="steps", size=len(rows), stride=len(rows) * len(cols)),
                      MultiArrayDimension(label=",".join(cols), size=len(cols), stride=len(cols))]
    msg.data = array.array("d", np.ascontiguousarray(rows, dtype=float).tobytes())
    return msg


class TrailRows(NamedTuple):
    """A trail's columns (:mod:`fliptail_sim.trail`): sim times, head speeds, joint angles and torques by row."""
    t: np.ndarray
    v: np.ndarray
    theta: np.ndarray
    tau: np.ndarray


def trail_rows(msg: Float64MultiArray) -> TrailRows:
    """The columns of a trail message (:func:`trail_message`'s); ValueError when it is not one."""
    dims = msg.layout.dim
    if len(dims) != 2 or dims[0].label != "steps":
        raise ValueError("not a trail: its layout is not (steps, columns)")
    cols = dims[1].label.split(",")
    rows, width = int(dims[0].size), int(dims[1].size)
    n = (width - 2) // 2
    if width < 4 or cols != trail_columns(n) or len(msg.data) != rows * width or rows < 1:
        raise ValueError(f"not a trail: columns {dims[1].label!r}, {len(msg.data)} values for {rows} × {width}")
    a = np.asarray(msg.data, dtype=float).reshape(rows, width)
    return TrailRows(a[:, 0], a[:, 1], a[:, 2:2 + n], a[:, 2 + n:])
