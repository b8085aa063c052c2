"""How the nodes spin: rclpy's SingleThreadedExecutor, rclpy's EventsExecutor, or the fast lane.

The simulator, controller and recorder take the choice as a read-only parameter ``spinner``
(``benchmarks/bench_graph.py`` measures each against a bare rclpy echo in one run).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor, TimeoutException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.subscription import Subscription

SPINNERS: tuple[str, ...] = ("fast_lane", "events", "single_threaded")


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


def make_executor(spinner: str, context: Context | None = None) -> Executor:
    """A new executor: rclpy's EventsExecutor (``events``) or SingleThreadedExecutor (``single_threaded``)."""
    if spinner == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if spinner == "single_threaded":
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"no executor called {spinner!r}; choose one of events, single_threaded")


def interrupted(exc: BaseException, context, grace: float = 1.0) -> bool:
    """Whether ``exc`` is the trace of a shutdown signal rather than a failure.

    rclpy's signal handler raises KeyboardInterrupt in the main thread (SIGINT) and shuts the context
    down from a second thread shortly after. A KeyboardInterrupt that lands inside the C++ executor's
    call into Python comes out as a RuntimeError ("Unable to convert call argument"), and a publish
    into the closing context as an RCLError. Either is the shutdown when the context is down, or goes
    down within ``grace`` seconds.
    """
    e: BaseException | None = exc
    while e is not None:
        if isinstance(e, KeyboardInterrupt):
            return True
        e = e.__cause__ or e.__context__
    end = time.monotonic() + grace
    while context.ok() and time.monotonic() < end:
        time.sleep(0.01)
    return not context.ok()


def spin_node(node: Node, spinner: str, hot: Sequence[str] = (), done: Callable[[], bool] = lambda: False) -> None:
    """Spin ``node`` until ``done()`` or shutdown, with the chosen spinner (``hot``: the fast lane's topics)."""
    if spinner == "fast_lane":
        with FastLane(node, hot) as lane:
            lane.spin_until(done)
        return
    ex = make_executor(spinner, node.context)
    ex.add_node(node)
    try:
        while rclpy.ok(context=node.context) and not done():
            try:
                ex.spin_once(timeout_sec=0.05)
            except Exception as exc:
                if interrupted(exc, node.context):
                    return  # a signal arrived while a callback ran: that is the shutdown, not a failure
                raise
    finally:
        ex.shutdown()
