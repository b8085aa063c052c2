"""ROS plumbing the nodes share: endpoints with one event handler, steady timers, parameter
descriptors, the body's parameters, and the ros2/examples ``main``.

Names, QoS and the status codec are the wire contract's (:mod:`fliptail_sim.wire`).
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile

from fliptail_sim import wire
from fliptail_sim.fliptail import BODY_RANGES, MAX_LINKS, FliptailParameters
from fliptail_sim.validation import ConfigError, FliptailError, choice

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


def float_range(lo: float, hi: float, description: str, read_only: bool = False) -> ParameterDescriptor:
    """A parameter descriptor with a floating-point range and a description."""
    return ParameterDescriptor(
        description=description, read_only=read_only, floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    )


def int_range(lo: int, hi: int, description: str, read_only: bool = False) -> ParameterDescriptor:
    """A parameter descriptor with an integer range and a description."""
    return ParameterDescriptor(
        description=description, read_only=read_only, integer_range=[IntegerRange(from_value=lo, to_value=hi, step=1)]
    )


def choice_descriptor(choices: Sequence[str], description: str, read_only: bool = False) -> ParameterDescriptor:
    """A string parameter that takes one of ``choices``: named in ``additional_constraints``, enforced by
    :func:`contain_parameter_services` (rclpy itself enforces only ranges)."""
    return ParameterDescriptor(description=f"{description} (one of {', '.join(choices)})", read_only=read_only,
                               additional_constraints=f"one of: {', '.join(choices)}")


#: The ParameterType values a request may carry (rcl_interfaces/msg/ParameterType: NOT_SET .. STRING_ARRAY).
_PARAMETER_TYPES = range(0, 10)


def _choices(desc: ParameterDescriptor) -> list[str] | None:
    prefix = "one of: "
    c = desc.additional_constraints
    return [x.strip() for x in c[len(prefix):].split(",")] if c.startswith(prefix) else None


def parameter_refusal(node: Node, msg: Any) -> str | None:
    """Why a parameter message of a set request is refused before rclpy sees it (None if it may go on).

    Catches what would otherwise kill the node or be answered without a useful reason: an empty or
    undeclared name, a type code outside ParameterType, a string outside its declared choices.
    """
    name = msg.name
    if not name:
        return "a parameter name must not be empty"
    if msg.value.type not in _PARAMETER_TYPES:
        return (f"parameter {name!r}: type {msg.value.type} is not a ParameterType (allowed 0..9: not set, bool, integer, "
                "double, string, byte/bool/integer/double/string array)")
    if not node.has_parameter(name):
        names = ", ".join(sorted(n for n in node._parameters if not n.startswith("qos_overrides")))
        return f"{node.get_fully_qualified_name()} has no parameter {name!r}; its parameters: {names}"
    if msg.value.type == 4:  # a string: enforce declared choices
        choices = _choices(node.describe_parameter(name))
        if choices is not None and msg.value.string_value not in choices:
            return f"parameter {name!r} must be one of {', '.join(choices)}, got {msg.value.string_value!r}"
    return None


class Throttle:
    """At most one log line per ``period`` wall seconds, and how many were held back: a clock check per call.

    rclpy's ``throttle_duration_sec`` does its call-site bookkeeping in Python on every call, printed or not
    (about a millisecond each on this machine): under a flood of 10,000 bad messages that alone starved the loop.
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


def contain_parameter_services(node: Node, containment: Containment) -> None:
    """Wrap the node's standard parameter services so that no request can take the node down.

    A set request is checked with :func:`parameter_refusal` first (refused with the reason, nothing
    changed); any exception from rclpy's handler is answered as a failure with its text (set
    services) or an empty answer (get, describe, list), logged with throttling and counted.
    """
    from rcl_interfaces.msg import SetParametersResult
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically

    for srv in node.services:
        original = srv.callback
        kind = srv.srv_type
        name = srv.srv_name

        if kind is SetParameters:
            def set_each(request: Any, response: Any, original: Callable = original) -> Any:
                for p in request.parameters:
                    why = parameter_refusal(node, p)
                    if why is None:
                        try:
                            srv_type: Any = SetParameters
                            sub = srv_type.Request(parameters=[p])
                            result = original(sub, srv_type.Response()).results[0]
                        except Exception as exc:
                            containment.error(f"set_parameters({p.name!r})", exc)
                            result = SetParametersResult(successful=False, reason=f"malformed request: {exc}")
                    else:
                        containment.refused(why)
                        result = SetParametersResult(successful=False, reason=why)
                    response.results.append(result)
                return response

            srv.callback = set_each
        elif kind is SetParametersAtomically:
            def set_all(request: Any, response: Any, original: Callable = original) -> Any:
                for p in request.parameters:
                    why = parameter_refusal(node, p)
                    if why is not None:
                        containment.refused(why)
                        response.result = SetParametersResult(successful=False, reason=why)
                        return response
                try:
                    return original(request, response)
                except Exception as exc:
                    containment.error("set_parameters_atomically", exc)
                    response.result = SetParametersResult(successful=False, reason=f"malformed request: {exc}")
                    return response

            srv.callback = set_all
        else:
            def answer(request: Any, response: Any, original: Callable = original, name: str = name, kind: Any = kind) -> Any:
                try:
                    return original(request, response)
                except Exception as exc:
                    containment.error(name, exc)
                    return kind.Response()

            srv.callback = answer


def declare_spinner(node: Node, default: str = "events") -> str:
    """The read-only ``spinner`` parameter: how the node spins (see :mod:`fliptail_sim.ros.spinning`)."""
    from fliptail_sim.ros.spinning import SPINNERS

    value = node.declare_parameter("spinner", default, choice_descriptor(SPINNERS, "how the node spins", True)).value
    return choice("spinner", value, SPINNERS, ConfigError)


def declare_body(node: Node) -> FliptailParameters:
    """Declare the read-only body parameters of Section V.A and build the body from them."""
    d = FliptailParameters()
    ro = True
    node.declare_parameter("n", d.n, int_range(2, MAX_LINKS, "links per chain n (Section V.A)", ro))
    text = {"m_o": "link mass m_o, kg", "l_o": "half link length l_o, m", "mu_n": "normal drag μ_n, N·s/m (0.5 reproduces Table I)",
            "mu_t": "tangential drag μ_t, N·s/m", "kappa": "body stiffness κ, k_o = 2.5e-4 κ N·m/rad"}
    for name, (lo, hi, _unit) in BODY_RANGES.items():
        node.declare_parameter(name, getattr(d, name), float_range(lo, hi, text[name], ro))
    return body_from_node(node)


def body_from_node(node: Node) -> FliptailParameters:
    """The body (Section V.A) from the node's parameters."""
    return FliptailParameters.from_mapping({k: node.get_parameter(k).value for k in FliptailParameters.FIELDS})


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None, spin: Callable[[Any], None] | None = None) -> int:
    """The ros2/examples main(): init, spin, clean shutdown on Ctrl-C / SIGTERM / external shutdown.

    A refused configuration (a :class:`~fliptail_sim.validation.FliptailError` while the node is built)
    is one line on stderr and exit status 2; any other exception keeps its traceback.
    """
    from fliptail_sim.ros.spinning import interrupted, shutdown

    rclpy.init(args=None if args is None else list(args))
    context = rclpy.get_default_context()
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
    except FliptailError as exc:  # refused configuration: say what and exit non-zero
        print(f"fliptail: {exc}", file=sys.stderr)
        code = 2
    except Exception as exc:
        if not interrupted(exc, context):
            raise
        # a signal shut the context down while a callback was publishing: that is a shutdown, not a failure
    finally:
        if node is not None:
            node.destroy_node()
        shutdown(context)
    return code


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


class Diagnostics:
    """The node's entry on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, about once a second), as
    rqt_robot_monitor and Foxglove's diagnostics panel read it.

    ``report`` returns (level, message, values); level is DiagnosticStatus.OK, WARN or ERROR (bytes, as the
    message defines them); the values are JSON-encoded (:func:`fliptail_sim.wire.encode_values`). The entry is
    named ``fliptail: <node>``. Every entry also carries ``instance``: an id drawn when the process started, so a
    listener tells a restarted node from the one before it even while DDS still lists the old one.
    """

    def __init__(self, node: Node, report: Callable[[], tuple[bytes, str, dict[str, object]]], period: float = 1.0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        self.report = report
        self.name = f"fliptail: {node.get_name()}"
        self.hardware_id = node.get_fully_qualified_name()
        self.instance = f"{os.getpid()}-{time.time_ns():x}"
        self.key = run_key()
        self.pub = node.create_publisher(DiagnosticArray, wire.DIAGNOSTICS, wire.DIAGNOSTICS_QOS.profile())
        wall_timer(node, period, self._tick)

    def _tick(self) -> None:
        """The timer's callback: a stop that lands in it ends it quietly (as :meth:`Containment.guard` does)."""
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
