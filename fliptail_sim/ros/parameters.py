"""Parameters: descriptors with ranges and choices, the refusal of malformed requests, the body (Section V.A), the spinner."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from fliptail_sim.fliptail import BODY_RANGES, MAX_LINKS, FliptailParameters
from fliptail_sim.ros.containment import Containment
from fliptail_sim.validation import ConfigError, choice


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


def declare_thread_priority(node: Node) -> tuple[int, int]:
    """The read-only ``thread_priority`` parameter (:mod:`fliptail_sim.ros.priority`), applied to the node's process:
    (the priority asked, the priority in force: 0 when none was asked or the system refused it, and a WARN says why)."""
    from fliptail_sim.ros.priority import PRIORITY_RANGE, apply_thread_priority, process_threads

    value = int(node.declare_parameter("thread_priority", 0, int_range(
        *PRIORITY_RANGE, "0: the default scheduler; 1-99: SCHED_FIFO at this priority for every thread of the process "
        "(the control pair on a robot; needs CAP_SYS_NICE or an RLIMIT_RTPRIO at least this)", True)).value)
    refused = apply_thread_priority(value)
    if refused is not None:
        node.get_logger().warning(refused)
        return value, 0
    if value:
        node.get_logger().info(f"SCHED_FIFO at priority {value} for the {len(process_threads())} threads of the process")
    return value, value


def priority_note(asked: int, in_force: int) -> str | None:
    """The /diagnostics note (a WARN) of a ``thread_priority`` the system refused, or None."""
    return f"thread_priority {asked} refused by the system: the default scheduler" if asked != in_force else None


def declare_body(node: Node, writable: tuple[str, ...] = ()) -> FliptailParameters:
    """Declare the body parameters of Section V.A (read-only but those in ``writable``) and build the body from
    them."""
    d = FliptailParameters()
    ro = True
    node.declare_parameter("n", d.n, int_range(2, MAX_LINKS, "links per chain n (Section V.A)", ro))
    text = {"m_o": "link mass m_o, kg", "l_o": "half link length l_o, m", "mu_n": "normal drag μ_n, N·s/m (0.5 reproduces Table I)",
            "mu_t": "tangential drag μ_t, N·s/m", "kappa": "body stiffness κ, k_o = 2.5e-4 κ N·m/rad"}
    for name, (lo, hi, _unit) in BODY_RANGES.items():
        node.declare_parameter(name, getattr(d, name), float_range(lo, hi, text[name], name not in writable))
    return body_from_node(node)


def body_from_node(node: Node) -> FliptailParameters:
    """The body (Section V.A) from the node's parameters."""
    return FliptailParameters.from_mapping({k: node.get_parameter(k).value for k in FliptailParameters.FIELDS})
