"""How the nodes spin: rclpy's EventsExecutor (the default) or its SingleThreadedExecutor.

The simulator, controller and recorder take the choice as a read-only parameter ``spinner``;
``benchmarks/bench_graph.py`` measures each against a bare rclpy echo in one run. The
EventsExecutor (``rclpy.experimental``, shipped with rclpy since Jazzy) dispatches from C++ and
takes each ready message at once; the SingleThreadedExecutor rebuilds its wait set in Python at
every wake-up. The README ("How the nodes spin") gives the measured figures.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

SPINNERS: tuple[str, ...] = ("events", "single_threaded")
#: Set when a Ctrl-C landed inside a contained callback (:meth:`fliptail_sim.ros.plumbing.Containment.guard`): the
#: spin ends as it would on the KeyboardInterrupt itself.
_INTERRUPTED = threading.Event()


#: Monotonic times of the SIGINT/SIGTERM a node that drains on a stop has taken (:func:`note_stop`).
_STOPS: list[float] = []


def note_stop(_signum: int = 0, _frame: object = None) -> None:
    """A signal handler for a node that finishes its work before it stops (``run_node(..., drain_on_stop=True)``):
    note the request; the node's spin decides when it is done (:func:`stop_requested`)."""
    _STOPS.append(time.monotonic())


def stop_requested() -> tuple[float, int] | None:
    """(the monotonic time of the first stop request, how many came), or None while none came."""
    return (_STOPS[0], len(_STOPS)) if _STOPS else None


class QuietWatch:
    """The end of a drain: whether a node has taken nothing new (its ``mark``, a count of what arrived, unchanged) for
    ``quiet`` s since it last changed, or ``longest`` s have passed since ``started`` (monotonic seconds). The recorder
    drains its backlog this way on a stop request, ``fliptail up``'s monitor its queue at the end of a run."""

    def __init__(self, started: float, quiet: float, longest: float) -> None:
        self.started, self.quiet, self.longest = started, quiet, longest
        self._mark: object = None
        self._since = started

    def done(self, mark: object, now: float) -> bool:
        """Whether the drain is over at ``now``, the node's count being ``mark``."""
        if mark != self._mark:
            self._mark, self._since = mark, now
        return now - self._since >= self.quiet or now - self.started >= self.longest


def note_interrupt() -> None:
    """A contained callback took a KeyboardInterrupt: end the spin (:func:`spin_node`) at its next turn."""
    _INTERRUPTED.set()


def interrupt_noted() -> bool:
    """Whether a contained callback took a KeyboardInterrupt in this process."""
    return _INTERRUPTED.is_set()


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


def shutdown(context: Context | None = None) -> None:
    """``rclpy.try_shutdown`` for the moment after a signal. rclpy's handler shuts the context down from a second
    thread; when it does so between try_shutdown's check and its call, rcl answers "rcl_shutdown already called"
    (an RCLError). The context is down then, which is all that was asked; any other failure, or one that leaves the
    context up, is raised."""
    ctx = context if context is not None else rclpy.get_default_context()
    try:
        rclpy.try_shutdown(context=ctx)
    except Exception as exc:
        if ctx.ok() or "already called" not in str(exc):
            raise


def spin_node(node: Node, spinner: str, done: Callable[[], bool] = lambda: False) -> None:
    """Spin ``node`` until ``done()`` or shutdown with the chosen spinner (one of :data:`SPINNERS`)."""
    ex = make_executor(spinner, node.context)
    ex.add_node(node)
    try:
        while rclpy.ok(context=node.context) and not done() and not _INTERRUPTED.is_set():
            try:
                ex.spin_once(timeout_sec=0.05)
            except Exception as exc:
                if interrupted(exc, node.context):
                    return  # a signal arrived while a callback ran: that is the shutdown, not a failure
                raise
    finally:
        ex.shutdown()
