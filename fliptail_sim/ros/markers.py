"""The body for RViz and Foxglove: both chains and the head as a visualization_msgs/MarkerArray, and their clearing."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from fliptail_sim import wire
from fliptail_sim.geometry import chain_points

__all__ = ["GRID_REACH", "GRID_SPACING", "body_markers", "clear_markers"]

#: spacing of the reference grid drawn under a followed swimmer, m (and how far it reaches either side)
GRID_SPACING, GRID_REACH = 0.1, 1.0


def body_markers(theta: np.ndarray, x_o: float, l_o: float, stamp: Any, follow: bool = False) -> MarkerArray:
    """The body for RViz/Foxglove: both chains as line strips and the head as a sphere.

    In frame ``world`` (the head at x_o), or with ``follow`` in frame ``fliptail_follow`` that moves with the head
    (the head at the origin) over a grid of lines fixed in the water (every ``GRID_SPACING`` m of world x), which
    slide backwards as the body swims: the swimmer stays in view and the forward motion shows.
    """
    shift = float(x_o) if follow else 0.0
    frame = wire.FOLLOW_FRAME if follow else wire.WORLD_FRAME
    pts = chain_points(theta, x_o, l_o) - np.array([shift, 0.0])
    arr = MarkerArray()
    for i, sign in enumerate((1.0, -1.0)):
        m = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, id=i, ns="fliptail_chain")
        m.header.stamp = stamp
        m.header.frame_id = frame
        m.scale.x = 0.2 * l_o
        m.color.r, m.color.g, m.color.b, m.color.a = 0.1, 0.4, 0.9, 1.0
        m.pose.orientation.w = 1.0
        m.points = [Point(x=float(px), y=float(sign * py), z=0.0) for px, py in pts]
        arr.markers.append(m)
    head = Marker(type=Marker.SPHERE, action=Marker.ADD, id=2, ns="fliptail_head")
    head.header.stamp = stamp
    head.header.frame_id = frame
    head.pose.position.x = float(x_o) - shift
    head.pose.orientation.w = 1.0
    head.scale.x = head.scale.y = head.scale.z = 0.8 * l_o
    head.color.r, head.color.g, head.color.b, head.color.a = 0.9, 0.3, 0.1, 1.0
    arr.markers.append(head)
    if follow:
        grid = Marker(type=Marker.LINE_LIST, action=Marker.ADD, id=3, ns="fliptail_grid")
        grid.header.stamp = stamp
        grid.header.frame_id = frame
        grid.pose.orientation.w = 1.0
        grid.scale.x = 0.004
        grid.color.r, grid.color.g, grid.color.b, grid.color.a = 0.5, 0.5, 0.5, 0.6
        first = math.ceil((x_o - GRID_REACH) / GRID_SPACING)
        for k in range(first, first + int(2 * GRID_REACH / GRID_SPACING) + 1):
            gx = k * GRID_SPACING - shift
            grid.points += [Point(x=gx, y=-0.3, z=-0.01), Point(x=gx, y=0.3, z=-0.01)]
        arr.markers.append(grid)
    return arr


def clear_markers(stamp: Any) -> MarkerArray:
    """DELETEALL, for every namespace of ours: a viewer drops the body when the run ends."""
    m = Marker(action=Marker.DELETEALL)
    m.header.stamp = stamp
    return MarkerArray(markers=[m])
