"""The simulator's trail: the latest states it published, kept for the end of a run.

``fliptail up``'s report compares the final 10 gait periods with the design (joint amplitudes and phases, the
whole-cycle mean speed, the energy). It used to subscribe to the joint states and head velocity for the last 25
periods: a third process woken at every step, on two cores beside the simulator and the controller. In a realtime
run at 200 Hz that doubled the state-to-command p99 (2.1-2.9 ms against 1.3-1.5 without the reader, 22 Dec
2026, README "The graph at a robot's rates"). The simulator keeps the rows it published instead, as they went out
(after the sensor noise) and once per stamp (a lockstep re-send is the same state), and publishes them in one message
when the run reaches its duration.

A row is (t, v, θ_1..θ_n, τ_1..τ_n): sim time (s), head speed (m/s), joint angles (rad), the torques held over the
period the state ends (N·m), the state message's ``effort``.
"""

from __future__ import annotations

import math

import numpy as np

from fliptail_sim import wire
from fliptail_sim.validation import ConfigError, FloatArray, in_range

__all__ = ["TRAIL_SECONDS_MAX", "Trail", "trail_columns"]

#: The longest trail a simulator keeps, sim s (1 kHz × 10,000 s is 10 M rows: the bound is memory, not use).
TRAIL_SECONDS_MAX = 1e4


def trail_columns(n: int) -> list[str]:
    """The names of a trail row's columns, as the published message labels them."""
    return ["t", "v", *(f"theta_{i + 1}" for i in range(n)), *(f"tau_{i + 1}" for i in range(n))]


class Trail:
    """The last ``seconds`` of sim time of published rows, in a ring buffer (0 s: nothing kept)."""

    def __init__(self, n: int, period: float, seconds: float = 0.0) -> None:
        self.n, self.period = n, period
        self._rows = np.empty((0, 2 + 2 * n))
        self._next = 0  # the slot the next row goes to
        self._count = 0  # rows written since the last resize (at least the buffer's size: it is full)
        self._last_ns: int | None = None
        self.resize(seconds)

    @property
    def seconds(self) -> float:
        """The sim time it keeps, s."""
        return self._seconds

    def resize(self, seconds: float) -> None:
        """Keep the last ``seconds`` s from now on (the rows already kept stay, as many as fit)."""
        in_range("trail_seconds", seconds, 0.0, TRAIL_SECONDS_MAX, "s", ConfigError)
        size = math.ceil(seconds / self.period - 1e-9) + 1 if seconds > 0 else 0
        kept = self.rows()[-size:] if size else self.rows()[:0]
        self._seconds = float(seconds)
        self._rows = np.empty((size, 2 + 2 * self.n))
        self._rows[: len(kept)] = kept
        self._count = len(kept)
        self._next = len(kept) % size if size else 0

    def add(self, ns: int, v: float, theta: FloatArray, tau: FloatArray) -> None:
        """One published state (a second one with the same stamp, a re-send, replaces it)."""
        size = len(self._rows)
        if not size:
            return
        if ns == self._last_ns:
            self._next = (self._next - 1) % size
            self._count -= 1
        row = self._rows[self._next]
        row[0], row[1] = wire.seconds(ns), v
        row[2:2 + self.n] = theta
        row[2 + self.n:] = tau
        self._next = (self._next + 1) % size
        self._count += 1
        self._last_ns = ns

    def rows(self) -> FloatArray:
        """The rows kept, oldest first (a copy)."""
        size = len(self._rows)
        if self._count < size:
            return self._rows[: self._count].copy()
        return np.concatenate((self._rows[self._next:], self._rows[: self._next]))
