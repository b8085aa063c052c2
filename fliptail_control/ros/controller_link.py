"""The designer's line to the controller: its ``set_parameters_atomically`` (one gain set, applied whole) and its
``get_parameters`` (the gains in force), answered while the designer waits inside one of its own callbacks."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python

from fliptail_control.theory.law import GAIN_NAMES
from fliptail_sim import wire

CONTROLLER_SET = f"{wire.CONTROLLER_NODE}/set_parameters_atomically"
#: Wall seconds after which an unanswered read of the gains in force is sent again (a read may be repeated; a set is not).
GET_RESEND = 0.5


class ControllerLink:
    """The designer's line to the controller's ``set_parameters_atomically``: a node and an executor of its own
    on a thread, so that the designer can wait for the answer inside one of its own callbacks."""

    def __init__(self, context: Context, on_error: Callable[[str, BaseException], None] | None = None) -> None:
        # on the wall clock whatever the parameter file says (``/**`` sets use_sim_time): a node with sim time
        # subscribes /clock, and in lockstep /clock comes several hundred times a wall second; the link only calls
        # services, and waking its executor for every tick cost the designer 16 % of a core
        self.node = Node("designer_link", namespace=wire.NS, context=context,
                         parameter_overrides=[Parameter("use_sim_time", value=False)])
        self.client = self.node.create_client(SetParametersAtomically, CONTROLLER_SET)
        self.getter = self.node.create_client(GetParameters, f"{wire.CONTROLLER_NODE}/get_parameters")
        self._on_error = on_error
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="designer_link", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        """Spin the link's node until :meth:`close`. An error inside a spin is handed to ``on_error`` and the spinning
        goes on: a thread that ended on it would leave the link deaf, every push "not answered" from then on, until the
        designer was restarted (without ``on_error`` the error is raised, and the thread ends)."""
        while not self._stop.is_set() and self.node.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception as exc:
                if not self.node.context.ok() or self._stop.is_set():
                    return
                if self._on_error is None:
                    raise
                self._on_error("the designer's line to the controller", exc)
                time.sleep(0.05)  # an error that repeats at every spin must not take a core

    def ready(self) -> bool:
        """Whether the controller's set service is discovered."""
        return bool(self.client.service_is_ready())

    def push(self, params: list[Any], timeout: float) -> str | None:
        """Send one atomic set; None on success, else the reason."""
        if not self.client.wait_for_service(timeout_sec=timeout):
            return f"the controller ({CONTROLLER_SET}) is not reachable; nothing was changed"
        done = threading.Event()
        fut = self.client.call_async(SetParametersAtomically.Request(parameters=params))
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            fut.cancel()
            return f"the controller did not answer within {timeout:g} s; nothing was changed"
        res = fut.result().result
        return None if res.successful else f"the controller refused the gains: {res.reason}"

    def gains_in_force(self, timeout: float) -> dict[str, object] | None:
        """The controller's gain parameters (None when it does not answer within ``timeout``). An unanswered read is
        sent again every GET_RESEND s: a controller that answers the first request of a new client before it has
        matched the client's reply reader loses the answer (rmw_fastrtps "failed to send response"; a respawned designer
        then took its file's design for the one in force)."""
        end = time.monotonic() + timeout
        if not self.getter.wait_for_service(timeout_sec=timeout):
            return None
        names = [k for k in GAIN_NAMES if k != "n"]
        while (left := end - time.monotonic()) > 0.0:
            done = threading.Event()
            fut = self.getter.call_async(GetParameters.Request(names=names))
            fut.add_done_callback(lambda _f, done=done: done.set())
            if done.wait(min(left, GET_RESEND)):
                res = fut.result()
                if res is None or len(res.values) != len(names):
                    return None
                return {k: parameter_value_to_python(v) for k, v in zip(names, res.values, strict=True)}
            self.getter.remove_pending_request(fut)
        return None

    def close(self) -> None:
        """Stop the thread and destroy the link's node."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
