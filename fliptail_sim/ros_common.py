"""Shared ROS plumbing: topic names, QoS, stamps, parameter declaration, node entry points.

Only the nodes import this module (it imports rclpy); the mathematics never does.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fliptail_sim.fliptail import FliptailParameters

NS = "/fliptail"
JOINT_STATES = f"{NS}/joint_states"
HEAD_VELOCITY = f"{NS}/head_velocity"
TORQUE_COMMAND = f"{NS}/torque_command"
SIMULATOR = "simulator"
CONTROLLER = "controller"
DESIGNER = "designer"

#: State and command streams: RELIABLE so that lockstep never loses the message it waits for, and
#: a deep history (10 s at 200 Hz) so that a slower reader (recorder, monitor) loses nothing either:
#: with KEEP_LAST a reliable writer drops what its slowest reader has not acknowledged past the depth.
STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=2000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)
#: Latched descriptions (design, status): a late joiner gets the last one.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def joint_names(n: int) -> list[str]:
    return [f"joint_{i + 1}" for i in range(n)]


def stamp_from_ns(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def ns_from_stamp(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def _incompatible_qos_warning(node: Node, topic: str, other: str) -> Callable[[object], None]:
    def warn(event) -> None:
        node.get_logger().warning(f"a {other} on {topic} has an incompatible QoS ({event.last_policy_kind}): "
                                  "no messages pass between us")

    return warn


def publisher(node: Node, msg_type, topic: str, qos: QoSProfile | int):
    """``create_publisher`` with one event handler (incompatible QoS, logged) instead of rclpy's default two.

    Every event handler is a waitable that the executor adds to its wait set on every wake-up; in a
    lockstep loop of about a thousand wake-ups a second that bookkeeping is a visible share of the
    step (see benchmarks/bench_graph.py). What goes unreported is rclpy's second default: a peer using
    another message *type* under one of our topic names.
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


def float_range(lo: float, hi: float, description: str, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(
        description=description, read_only=read_only, floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    )


def int_range(lo: int, hi: int, description: str, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(
        description=description, read_only=read_only, integer_range=[IntegerRange(from_value=lo, to_value=hi, step=1)]
    )


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None, spin: Callable[[Node], None] | None = None) -> int:
    """The ros2/examples main(): init, spin, clean shutdown on Ctrl-C / SIGTERM / external shutdown."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        if spin is None:
            rclpy.spin(node)
        else:
            spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:  # refused configuration: say what and exit non-zero
        print(f"fliptail: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return code



def declare_body(node: Node) -> FliptailParameters:
    """Declare the read-only body parameters of Section V.A and build the body from them."""
    d = FliptailParameters()
    ro = True
    node.declare_parameter("n", d.n, int_range(2, 64, "links per chain", ro))
    node.declare_parameter("m_o", d.m_o, float_range(1e-6, 100.0, "link mass, kg", ro))
    node.declare_parameter("l_o", d.l_o, float_range(1e-6, 10.0, "half link length, m", ro))
    node.declare_parameter("mu_n", d.mu_n, float_range(1e-9, 100.0, "normal drag, N·s/m (0.5 reproduces Table I)", ro))
    node.declare_parameter("mu_t", d.mu_t, float_range(0.0, 100.0, "tangential drag, N·s/m", ro))
    node.declare_parameter("kappa", d.kappa, float_range(1e-6, 1e4, "body stiffness κ, k_o = 2.5e-4 κ N·m/rad", ro))
    return body_from_node(node)


def body_from_node(node: Node) -> FliptailParameters:
    return FliptailParameters.from_mapping({k: node.get_parameter(k).value for k in FliptailParameters.FIELDS})
