"""The node's entry on /diagnostics, and the run's key that signs what a node says of itself."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from rclpy.node import Node

from fliptail_sim import wire
from fliptail_sim.ros.endpoints import wall_timer
from fliptail_sim.validation import ConfigError


def run_key() -> bytes | None:
    """This run's key (``fliptail up`` gives it to its children), or None; a malformed one is a refused configuration."""
    try:
        return wire.command_key(os.environ)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def signed_values(key: bytes | None, name: str, message: str, values: dict[str, object]) -> list[Any]:
    """A DiagnosticStatus's ``values`` as KeyValue messages, signed with the run's key (:func:`fliptail_sim.wire.sign_status`)."""
    from diagnostic_msgs.msg import KeyValue

    return [KeyValue(key=k, value=v) for k, v in wire.signed_pairs(key, name, message, wire.encode_values(values))]


class SlackTimer:
    """A periodic publication that, ``deferred``, waits for the node's slack: the timer marks it due and the node runs
    it at its next :meth:`in_slack`; one still due at the next tick (no slack for a whole period) runs then."""

    def __init__(self, run: Callable[[], object], deferred: bool) -> None:
        self.run, self.deferred, self.due = run, deferred, False

    def tick(self) -> None:
        """The timer's callback."""
        if self.deferred and not self.due:
            self.due = True
            return
        self.due = False
        self.run()

    def in_slack(self) -> bool:
        """Run it if it is due; whether it was."""
        if not self.due:
            return False
        self.due = False
        self.run()
        return True


class Diagnostics:
    """The node's entry on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, about once a second), as
    rqt_robot_monitor and Foxglove's diagnostics panel read it.

    ``report`` returns (level, message, values); level is DiagnosticStatus.OK, WARN or ERROR (bytes, as the
    message defines them); the values are JSON-encoded (:func:`fliptail_sim.wire.encode_values`). The entry is
    named ``fliptail: <node>``. Every entry also carries ``instance``: an id drawn when the process started, so a
    listener tells a restarted node from the one before it even while DDS still lists the old one.
    """

    def __init__(self, node: Node, report: Callable[[], tuple[bytes, str, dict[str, object]]], period: float = 1.0,
                 deferred: bool = False) -> None:
        """``deferred``: the timer only marks the entry due, and the node publishes it in its slack
        (:meth:`in_slack`); an entry still due at the next tick is published then."""
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        self.report = report
        self.name = f"fliptail: {node.get_name()}"
        self.hardware_id = node.get_fully_qualified_name()
        self.instance = f"{os.getpid()}-{time.time_ns():x}"
        self.key = run_key()
        self.pub = node.create_publisher(DiagnosticArray, wire.DIAGNOSTICS, wire.DIAGNOSTICS_QOS.profile())
        self.slack = SlackTimer(self._tick, deferred)
        wall_timer(node, period, self.slack.tick)

    def in_slack(self) -> bool:
        """Publish the entry if it is due (``deferred``); whether it was."""
        return self.slack.in_slack()

    def _tick(self) -> None:
        """The timer's publication: a stop that lands in it ends it quietly (as :meth:`Containment.guard` does)."""
        try:
            self.publish()
        except KeyboardInterrupt:
            from fliptail_sim.ros.spinning import note_interrupt

            note_interrupt()
        except Exception:
            if self.node.context.ok():
                raise

    def publish(self) -> None:
        """Publish the node's entry on /diagnostics now, signed with the run's key."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        level, message, values = self.report()
        values = {**values, "instance": self.instance}
        pairs = wire.signed_pairs(self.key, self.name, message, wire.encode_values(values))
        status = DiagnosticStatus(level=level, name=self.name, message=message, hardware_id=self.hardware_id,
                                  values=[KeyValue(key=k, value=v) for k, v in pairs])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)
