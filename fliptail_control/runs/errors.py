"""The refusal of a recorded run: a directory that is not a bag, or a bag that lacks what an analysis needs."""

from __future__ import annotations

from fliptail_sim.validation import FliptailError

__all__ = ["BagError"]


class BagError(FliptailError):
    """A directory is not a readable rosbag2 bag of the stack, or holds too little to analyse."""
