"""Shared ROS plumbing: topic names, QoS, stamps, parameter declaration, node entry points.

Only the nodes import this module (it imports rclpy); the mathematics never does.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor, TimeoutException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.subscription import Subscription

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

    Every event handler is a waitable that rclpy's executor adds to its wait set on every wake-up (in
    the nodes on a ``FastLane``, at every drain; in the designer, at every wake-up), so one per endpoint
    is kept, not two. What goes unreported is rclpy's second default: a peer using another message
    *type* under one of our topic names.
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


class FastLane:
    """Spin a node with a fast lane for its high-rate subscriptions: those on the topics ``hot``.

    rclpy's executor rebuilds its whole wait set (every subscription, timer, service and event handler
    of the node, in Python) on every wake-up and takes one message per wake-up; in the simulator and
    controller (a dozen entities each, a thousand wake-ups a second in lockstep) that bookkeeping was a
    large share of the step. A bare two-endpoint echo gains nothing from the lane within the noise
    (``benchmarks/bench_graph.py`` prints both); the nodes here do.

    The lane keeps one wait set of the node's handles, rebuilt only when the node's entities change.
    When a hot subscription is ready, every message it holds is taken and its callback run at once (the
    way ``rclpy.wait_for_message`` takes one). When anything else is ready (a service request, a due
    timer, another subscription), the ordinary ``executor`` is drained, so it runs those callbacks as
    usual; it is also drained every ``waitable_period`` wall seconds for the event handlers (QoS
    events), which the lane does not wait on. One thread runs both, so callbacks never overlap.

    ``executor`` defaults to a new ``SingleThreadedExecutor``; a caller that also uses
    ``rclpy.spin_once(node)`` elsewhere passes ``rclpy.get_global_executor()``.
    """

    def __init__(self, node: Node, hot: Sequence[str], *, executor=None, waitable_period: float = 0.5) -> None:
        self.node = node
        self.hot = frozenset(hot)
        self.waitable_period = waitable_period
        self._own = executor is None
        self.executor = SingleThreadedExecutor(context=node.context) if executor is None else executor
        self.executor.add_node(node)
        self._sigint = SignalHandlerGuardCondition(context=node.context)
        self._key: tuple = ()
        self._subs: list[Subscription] = []
        self._hot_pointers: set[int] = set()
        self._handles: list[tuple[Callable, object]] = []
        self._wait_set = None
        self._next_drain = 0.0  # first call: drain (the executor's own guard condition, timers not yet due)

    def _refresh(self) -> None:
        """Rebuild the wait set when a subscription, timer, service, client or guard condition came or went."""
        n = self.node
        key = (list(n.subscriptions), list(n.timers), list(n.services), list(n.clients), list(n.guards))
        if key == self._key:
            return
        self._key = key
        subs, timers, services, clients, guards = key
        self._subs = [s for s in subs if s.topic_name in self.hot]
        self._hot_pointers = {s.handle.pointer for s in self._subs}
        ws = _rclpy.WaitSet(len(subs), len(guards) + 1, len(timers), len(clients), len(services), 0, n.context.handle)
        self._handles = ([(ws.add_subscription, s.handle) for s in subs] + [(ws.add_timer, t.handle) for t in timers]
                         + [(ws.add_service, s.handle) for s in services] + [(ws.add_client, c.handle) for c in clients]
                         + [(ws.add_guard_condition, g.handle) for g in guards] + [(ws.add_guard_condition, self._sigint.handle)])
        self._wait_set = ws

    def spin_once(self, timeout_sec: float) -> None:
        """Wait up to ``timeout_sec``; run the hot messages at once and the rest through the executor."""
        now = time.monotonic()
        if now >= self._next_drain:
            self.drain()
            self._next_drain = now + self.waitable_period
        self._refresh()
        ws = self._wait_set
        ws.clear_entities()
        for add, handle in self._handles:
            add(handle)
        ws.wait(max(0, round(min(timeout_sec, self._next_drain - now) * 1e9)))
        context = self.node.context
        if not context.ok():  # Ctrl-C or SIGTERM during the wait: no callback may publish into a shut context
            raise ExternalShutdownException()
        ready = ws.get_ready_entities("subscription")
        for sub in self._subs:
            if sub.handle.pointer in ready:
                with sub.handle:
                    while context.ok() and (info := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                        sub.callback(info[0])
        if (any(p not in self._hot_pointers for p in ready) or ws.get_ready_entities("timer")
                or ws.get_ready_entities("service") or ws.get_ready_entities("client")):
            self.drain()
        elif ws.get_ready_entities("guard_condition"):
            self._next_drain = 0.0  # Ctrl-C or a node's guard condition: let the executor see it

    def spin_until(self, done: Callable[[], bool] = lambda: False) -> None:
        """Spin until ``done()`` or shutdown."""
        while rclpy.ok(context=self.node.context) and not done():
            self.spin_once(self.waitable_period)

    def drain(self, limit: int = 100) -> None:
        """Run every callback of the executor that is ready now (at most ``limit``), without waiting."""
        for _ in range(limit):
            try:
                handler, _entity, _node = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)
            except TimeoutException:
                return
            handler()
            handler.result()  # re-raise what the callback raised

    def close(self) -> None:
        self._sigint.destroy()
        if self._own:
            self.executor.shutdown()
        else:
            self.executor.remove_node(self.node)

    def __enter__(self) -> FastLane:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
        # a signal shut the context down while a callback was publishing: that is a shutdown, not a failure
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
