"""Endpoints: the stream and latched QoS, publishers and subscriptions with one event handler, steady timers, stamps."""

from __future__ import annotations

from collections.abc import Callable

from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile

from fliptail_sim import wire

STREAM_QOS = wire.STREAM_QOS.profile()


LATCHED_QOS = wire.LATCHED_QOS.profile()


def stamp_from_ns(ns: int) -> Time:
    """A builtin_interfaces/Time of a time in nanoseconds."""
    sec, nanosec = wire.sec_nanosec(ns)
    return Time(sec=sec, nanosec=nanosec)


def _incompatible_qos_warning(node: Node, topic: str, other: str) -> Callable[[object], None]:
    def warn(event) -> None:
        node.get_logger().warning(f"a {other} on {topic} has an incompatible QoS ({event.last_policy_kind}): "
                                  "no messages pass between us")

    return warn


def publisher(node: Node, msg_type, topic: str, qos: QoSProfile | int):
    """``create_publisher`` with one event handler (incompatible QoS, logged) instead of rclpy's default two.

    Every event handler is one more entity for the executor to wait on (rclpy's SingleThreadedExecutor
    adds each to its wait set at every wake-up), so one per endpoint is kept, not two. What goes
    unreported is rclpy's second default: a peer using another message *type* under one of our topic names.
    """
    ev = PublisherEventCallbacks(incompatible_qos=_incompatible_qos_warning(node, topic, "subscription"),
                                 use_default_callbacks=False)
    return node.create_publisher(msg_type, topic, qos, event_callbacks=ev)


def subscription(node: Node, msg_type, topic: str, callback: Callable, qos: QoSProfile, **kwargs):
    """``create_subscription`` with one event handler (incompatible QoS, logged); see ``publisher``."""
    ev = SubscriptionEventCallbacks(incompatible_qos=_incompatible_qos_warning(node, topic, "publisher"),
                                    use_default_callbacks=False)
    return node.create_subscription(msg_type, topic, callback, qos, event_callbacks=ev, **kwargs)


def wall_timer(node: Node, period: float, callback: Callable[[], None], **kwargs):
    """A timer on the steady clock: it fires even while /clock stands still (before the simulation starts).

    A plain ``create_timer`` follows ``use_sim_time`` and would wait for the first /clock message, which in
    lockstep only comes after the very start-up this timer is waiting for.
    """
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME), **kwargs)
