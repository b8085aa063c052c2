"""The designer's view of the world it swims in: the joint states and head velocity, paired by stamp, fed to the
online identification (:class:`~fliptail_control.theory.identification.WorldEstimator`) and to the speed loop (its
estimator, its twin, and its head-speed samples, in the offline loop's order: the state before, with the torque
applied from it, then the head speed of the state just paired).

The designer runs it (not a fourth node): it is the node that will design for the world as identified, the estimate
goes out with its design, and the estimator costs a few tens of µs a state, which a process of its own would spend
again on discovery and a second copy of the streams.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fliptail_control.policy.pairing import Pairing
from fliptail_control.theory.identification import WorldEstimate, WorldEstimator
from fliptail_control.theory.world_design import IDENTIFY_HORIZON
from fliptail_sim import cdr, wire
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.ros import plumbing as rc

__all__ = ["WorldWatch"]

#: Sim seconds between estimates (a least-squares solve over the horizon each time): in sim time, so that a lockstep
#: run many times faster than the wall clock is identified as often per simulated second as a realtime one.
ESTIMATE_PERIOD = 1.0


class WorldWatch:
    """Subscribes the node to the state streams and keeps the world's latest estimate (``estimate``)."""

    def __init__(self, node: Node, geometry: FliptailParameters, horizon: float = IDENTIFY_HORIZON,
                 identify: bool = True) -> None:
        #: the designer's own estimate (``identify``); without it the watch only feeds the sinks (the loop's twin)
        self.estimator = WorldEstimator(geometry, horizon=horizon) if identify else None
        self.estimate: WorldEstimate | None = None
        self.updated = -math.inf  # sim time of the last estimate (a sample earlier than it: a new run, estimate again)
        self.on_estimate: Callable[[], None] | None = None  # told of every estimate
        self.sink: Callable[[float, Any, Any], None] | None = None  # also fed every sample (the speed loop's)
        self.sink_gap: Callable[[], None] | None = None  # and told of every gap
        self.sink_velocity: Callable[[float, float], None] | None = None  # and every paired state's head speed, after
        self._node = node
        self._subs: list[Any] = []
        self._last: tuple[int, cdr.JointStateReading, float] | None = None  # the previous paired state: its torque is the next's
        self._step: int | None = None  # the smallest stamp step seen (ns): the control period
        self.gaps = 0  # states lost between two paired ones (the estimators' windows restarted)
        # as deep as the streams' history: a designer behind one stream by up to what DDS keeps for it loses nothing
        self.pairing: Pairing[cdr.JointStateReading] = Pairing(self._paired, wait_timeout=1.0, depth=wire.STREAM_QOS.depth)
        guard = node.containment.guard  # type: ignore[attr-defined]
        # raw: read from the CDR (fliptail_sim.cdr), a third of the CPU of rclpy's messages
        self._subs = [
            rc.subscription(node, JointState, wire.JOINT_STATES, guard("identification: joint state", self._on_state),
                            rc.STREAM_QOS, raw=True),
            rc.subscription(node, TwistStamped, wire.HEAD_VELOCITY, guard("identification: head velocity",
                                                                          self._on_velocity), rc.STREAM_QOS, raw=True)]
        self.malformed = 0  # stream messages that were not a JointState / TwistStamped
        self.reader = cdr.JointStateReader(wire.joint_names(geometry.n))

    def _on_state(self, raw: bytes) -> None:
        try:
            msg = self.reader.read(raw)
        except cdr.CdrError:
            self.malformed += 1
            return
        self.pairing.on_state(msg.stamp_ns, msg)

    def _on_velocity(self, raw: bytes) -> None:
        try:
            ns, v = cdr.parse_twist_stamped(raw)
        except cdr.CdrError:
            self.malformed += 1
            return
        self.pairing.on_velocity(ns, v)

    def _paired(self, msg: cdr.JointStateReading, v: float) -> None:
        """A state with its head velocity: the previous one goes to the estimator with this state's effort (the torque
        applied over the period between them)."""
        ns = msg.stamp_ns
        last = self._last
        if last is not None and ns > last[0]:
            step = ns - last[0]
            self._step = step if self._step is None else min(self._step, step)
            if step > 1.5 * self._step:  # a state was lost between them: msg's effort is not last's torque
                if self.estimator is not None:
                    self.estimator.break_window()
                if self.sink_gap is not None:
                    self.sink_gap()
                self.gaps += 1
                last = None
        if last is not None and ns > last[0] and len(msg.effort) == len(last[1].position):
            prev = last[1]
            t, theta, dtheta, tau = wire.seconds(last[0]), np.asarray(prev.position), np.asarray(prev.velocity), np.asarray(msg.effort)
            if self.estimator is not None:
                self.estimator.observe(t, theta, dtheta, last[2], tau)
            if self.sink is not None:  # the speed loop's own estimator
                self.sink(t, np.concatenate((theta, dtheta, [last[2]])), tau)
        if last is None or ns > last[0]:
            self._last = (ns, msg, v)
        if self.sink_velocity is not None:
            self.sink_velocity(wire.seconds(ns), v)
        now = wire.seconds(ns)
        if self.estimator is not None and not 0.0 <= now - self.updated < ESTIMATE_PERIOD:
            self.updated = now
            self.estimate = self.estimator.estimate()
            if self.on_estimate is not None:
                self.on_estimate()

    def losses(self) -> dict[str, int]:
        """What the estimator and the loop did not get: ``gaps`` (times a state went missing between two paired ones:
        their windows restarted) and ``dropped`` (halves dropped unpaired, the other stream more than the pairing's
        depth ahead)."""
        return {"gaps": self.gaps, "dropped": self.pairing.dropped}

    def close(self) -> None:
        """Unsubscribe (the loop that needed the streams stopped)."""
        for sub in self._subs:
            self._node.destroy_subscription(sub)
        self._subs = []

    def summary(self) -> dict[str, Any] | str:
        """The estimate for the designer's message and diagnostics, or why there is none yet."""
        if self.estimator is None:
            return "off"
        return self.estimate.summary() if self.estimate is not None else "not yet: too few or too little excited data"
