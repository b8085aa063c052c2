"""Containment: throttled logging, and callbacks whose exceptions are counted and logged instead of killing the node."""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from typing import Any

from rclpy.node import Node

from fliptail_sim.validation import FliptailError


class Throttle:
    """At most one log line per ``period`` wall seconds, and how many were held back: a clock check per call.

    rclpy's ``throttle_duration_sec`` does its call-site bookkeeping in Python on every call, printed or not, which
    under a flood of bad messages is what starves the loop.
    """

    def __init__(self, period: float = 2.0) -> None:
        self.period = period
        self.next = 0.0
        self.held_back = 0

    def __call__(self) -> str | None:
        """None to stay quiet; else a suffix that counts the lines held back since the last one."""
        now = time.monotonic()
        if now < self.next:
            self.held_back += 1
            return None
        self.next = now + self.period
        note = f" ({self.held_back} more like it in the last {self.period:g} s)" if self.held_back else ""
        self.held_back = 0
        return note


def warn_throttled(node: Node, throttle: Throttle, text: str, level: str = "warning") -> None:
    """``text`` through the node's logger, at most once per the throttle's period."""
    note = throttle()
    if note is None:
        return
    # one call site per severity: rclpy refuses a call site whose severity changes between calls
    if level == "error":
        node.get_logger().error(text + note)
    elif level == "info":
        node.get_logger().info(text + note)
    else:
        node.get_logger().warning(text + note)


class Containment:
    """Counts and throttled logs of what a node contained (malformed requests, failing callbacks)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.counts: dict[str, int] = {"refused_requests": 0, "contained_errors": 0}
        self._refused, self._refusal, self._bug = Throttle(), Throttle(), Throttle()

    def refused(self, reason: str) -> None:
        """A refused request: counted and logged (throttled)."""
        self.counts["refused_requests"] += 1
        warn_throttled(self.node, self._refused, f"refused request: {reason}")

    def error(self, where: str, exc: BaseException) -> None:
        """An exception inside a callback: logged (a traceback unless it is a refusal), counted, the node goes on."""
        self.counts["contained_errors"] += 1
        if isinstance(exc, FliptailError):
            warn_throttled(self.node, self._refusal, f"{where}: {exc}")
        else:
            trace = "".join(traceback.format_exception(exc)).rstrip()
            warn_throttled(self.node, self._bug, f"{where} raised; the node goes on:\n{trace}", "error")

    def guard(self, where: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` with every exception contained (see :meth:`error`); the wrapper keeps ``fn``'s arity.

        A stop that lands inside ``fn`` (a KeyboardInterrupt, or any error once the context is down) ends the callback
        quietly and tells the spinner (:func:`~fliptail_sim.ros.spinning.note_interrupt`): an exception raised into
        rclpy's EventsExecutor is logged as FATAL with its stack, which a clean stop must not print."""

        def guarded(*args: Any) -> Any:
            try:
                return fn(*args)
            except KeyboardInterrupt:
                # a Ctrl-C inside the callback: the shutdown, which rclpy's handler completes; raised into the
                # EventsExecutor it would be logged as FATAL with its stack
                from fliptail_sim.ros.spinning import note_interrupt

                note_interrupt()
                return None
            except Exception as exc:
                if not self.node.context.ok():
                    return None  # shutting down (a publish into the closing context): that is the stop, not an error
                self.error(where, exc)
                return None

        return guarded
