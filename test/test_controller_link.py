"""The designer's line to the controller (fliptail_control.ros.controller_link): an error inside the link's own spin
is reported and the link goes on answering (a link whose thread ended on it left every later push "not answered").
One process, a private localhost-only domain."""

from __future__ import annotations

import threading
import time

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from fliptail_control.ros.controller_link import ControllerLink
from fliptail_sim import wire


@pytest.fixture
def controller(context):
    """A stand-in for the controller: a node of its name whose parameter services take any parameter."""
    ns, name = wire.CONTROLLER_NODE.rsplit("/", 1)
    node = Node(name, namespace=ns, context=context, allow_undeclared_parameters=True)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    yield node
    stop.set()
    thread.join(timeout=5)
    ex.shutdown()
    node.destroy_node()


def test_an_error_in_the_links_spin_is_reported_and_the_link_goes_on(context, controller):
    errors: list[tuple[str, BaseException]] = []
    link = ControllerLink(context, on_error=lambda where, exc: errors.append((where, exc)))
    try:
        real, faults = link.executor.spin_once, [RuntimeError("an injected fault")]

        def spin_once(timeout_sec: float | None = None) -> None:
            if faults:
                raise faults.pop()
            real(timeout_sec=timeout_sec)

        link.executor.spin_once = spin_once  # type: ignore[method-assign]
        end = time.monotonic() + 10
        while not errors and time.monotonic() < end:
            time.sleep(0.01)
        assert [(w, str(e)) for w, e in errors] == [("the designer's line to the controller", "an injected fault")]
        assert link._thread.is_alive()
        params = [Parameter("v_o", value=0.25).to_parameter_msg()]
        assert link.push(params, timeout=10.0) is None
        assert controller.get_parameter("v_o").value == 0.25
    finally:
        link.close()
