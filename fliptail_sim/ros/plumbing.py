"""ROS plumbing the nodes share, in one import (``from fliptail_sim.ros import plumbing as rc``): endpoints and QoS
(:mod:`.endpoints`), parameters (:mod:`.parameters`), containment (:mod:`.containment`), diagnostics
(:mod:`.diagnostics`) and running a node (:mod:`.running`).

Names, QoS and the status codec are the wire contract's (:mod:`fliptail_sim.wire`).
"""

from __future__ import annotations

from fliptail_sim.ros.containment import Containment, Throttle, warn_throttled
from fliptail_sim.ros.diagnostics import Diagnostics, run_key, signed_values
from fliptail_sim.ros.endpoints import LATCHED_QOS, STREAM_QOS, publisher, stamp_from_ns, subscription, wall_timer
from fliptail_sim.ros.parameters import (
    body_from_node,
    choice_descriptor,
    contain_parameter_services,
    declare_body,
    declare_spinner,
    declare_thread_priority,
    float_range,
    int_range,
    parameter_refusal,
    priority_note,
)
from fliptail_sim.ros.running import run_node

__all__ = ["LATCHED_QOS", "STREAM_QOS", "Containment", "Diagnostics", "Throttle", "body_from_node", "choice_descriptor",
           "contain_parameter_services", "declare_body", "declare_spinner",
           "declare_thread_priority", "float_range", "int_range", "parameter_refusal", "priority_note",
           "publisher", "run_key", "run_node", "signed_values", "stamp_from_ns", "subscription", "wall_timer", "warn_throttled"]
