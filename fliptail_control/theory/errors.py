"""The refusals of the design and of law (12): a speed no natural oscillation reaches, a gain set that is not law (12)'s."""

from __future__ import annotations

from fliptail_sim.validation import FliptailError

__all__ = ["GainError", "InfeasibleTarget"]


class InfeasibleTarget(FliptailError):
    """No natural oscillation reaches the requested speed; ``reachable`` is the largest speed that does, ``lowest`` the
    smallest (when known)."""

    def __init__(self, message: str, requested: float, reachable: float | None, lowest: float | None = None) -> None:
        self.requested = requested
        self.reachable = reachable
        self.lowest = lowest
        super().__init__(message)


class GainError(FliptailError):
    """A gain set for law (12) is inconsistent (lengths, shapes, ranges, not the natural oscillation)."""
