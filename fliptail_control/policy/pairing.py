"""The controller's stepping, ROS-free: pairing the two state streams by stamp, and the redesign barrier.

A state is (θ, θ') on ``joint_states`` and v on ``head_velocity``, published separately with one stamp. The
controller answers a state only when both halves are in, exactly paired by stamp (as message_filters'
TimeSynchronizer pairs), keeping at most ``depth`` (:data:`DEPTH` by default) unpaired halves of either kind; the
halves dropped past it are counted (``dropped``).

The redesign barrier (the speed loop in lockstep): the designer names the sim time of its next redesign
(``gains_due_at``); the state stamped at or after it is parked until a gain set arrives with the time of the
next one (:meth:`Pairing.set_barrier`), so that the new gains answer exactly that state, as in the offline loop. A
parked state waits at most ``wait_timeout`` wall seconds (:meth:`Pairing.watch`), then the gains in force answer it
and the barrier is dropped.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

from fliptail_sim import wire

__all__ = ["DEPTH", "GAINS_WAIT_TIMEOUT", "Pairing"]

S = TypeVar("S")
#: Unpaired halves kept of either stream.
DEPTH = 100
#: Wall seconds a state waits at the redesign barrier before the gains in force answer it (the controller's
#: ``gains_wait_timeout`` by default). A lockstep simulator must wait longer for a command (``up`` sees to it).
GAINS_WAIT_TIMEOUT = 5.0


class Pairing(Generic[S]):
    """Pairs states with head velocities by stamp (ns) and answers each pair through ``answer(state, v)``, unless the
    redesign barrier holds it."""

    def __init__(self, answer: Callable[[S, float], None], wait_timeout: float, gains_due_at: float = 0.0,
                 clock: Callable[[], float] = time.monotonic, depth: int = DEPTH) -> None:
        self.answer = answer
        self.depth = int(depth)
        self.dropped = 0  # halves dropped past the depth unpaired (their states never answered)
        self._newest = -1  # the newest stamp paired: a velocity kept after its state was answered is not a loss
        self.wait_timeout = float(wait_timeout)
        self.gains_due_at = float(gains_due_at)
        self.clock = clock
        self.parked: tuple[int, S, float, float] | None = None  # (stamp ns, state, v, wall time) at the barrier
        self.barrier_timeouts = 0
        self._vel: OrderedDict[int, float] = OrderedDict()
        self._pending: OrderedDict[int, S] = OrderedDict()

    def on_velocity(self, ns: int, v: float) -> None:
        """The head velocity stamped ``ns``: answers its state if that came first."""
        self._vel[ns] = v
        while len(self._vel) > self.depth:
            if self._vel.popitem(last=False)[0] > self._newest:
                self.dropped += 1
        state = self._pending.pop(ns, None)
        if state is not None:
            self._paired(ns, state, v)

    def on_state(self, ns: int, state: S) -> None:
        """The joint state stamped ``ns``: answered now if its velocity is in, else kept until it is."""
        v = self._vel.get(ns)
        if v is None:
            self._pending[ns] = state
            while len(self._pending) > self.depth:
                self._pending.popitem(last=False)
                self.dropped += 1
            return
        self._paired(ns, state, v)

    def holds(self, ns: int) -> bool:
        """Whether the barrier holds the state stamped ``ns`` (its redesign is on the way)."""
        return self.gains_due_at > 0.0 and wire.seconds(ns) >= self.gains_due_at - 1e-12

    def _paired(self, ns: int, state: S, v: float) -> None:
        self._newest = max(self._newest, ns)
        if self.holds(ns):
            if self.parked is None or self.parked[0] != ns:  # a re-sent state keeps its first wait
                self.parked = (ns, state, v, self.clock())
            return
        self.answer(state, v)

    def set_barrier(self, gains_due_at: float) -> None:
        """A gain set came with the time of the next redesign (0: none): the parked state goes, if no longer held."""
        self.gains_due_at = float(gains_due_at)
        self._release()

    def _release(self) -> None:
        if self.parked is None or self.holds(self.parked[0]):
            return
        _, state, v, _ = self.parked
        self.parked = None
        self.answer(state, v)

    def watch(self) -> str | None:
        """Call every ~0.1 s: a state parked longer than ``wait_timeout`` is answered with the gains in force and the
        barrier dropped; returns the line to log then."""
        if self.parked is None or self.clock() - self.parked[3] <= self.wait_timeout:
            return None
        self.barrier_timeouts += 1
        line = (f"no gain set for the redesign at t = {self.gains_due_at:g} s within {self.wait_timeout:g} s: answering "
                "with the gains in force and dropping the barrier")
        self.set_barrier(0.0)
        return line
