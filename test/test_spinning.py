"""How the nodes spin (fliptail_sim.ros.spinning): every spinner delivers every message in order and
still serves services, timers and subscriptions made later; spin_node stops at done(); a signal's
trace is told apart from a failure. One process, a private localhost-only domain."""

from __future__ import annotations

import threading
import time

import pytest
import rclpy
from graph_helpers import private_domain
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Int64
from std_srvs.srv import Trigger

from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros.spinning import SPINNERS, interrupted, make_executor, spin_node

HOT, COLD, LATE = "/spin_test/hot", "/spin_test/cold", "/spin_test/late"


class Peer:
    """A second node on its own thread: publishers and a client."""

    def __init__(self, context: Context) -> None:
        self.node = rclpy.create_node("peer", context=context)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stop.is_set():
            self.ex.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.ex.shutdown()
        self.node.destroy_node()


def wait(cond, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        time.sleep(0.01)
    return bool(cond())


@pytest.mark.parametrize("spinner", SPINNERS)
def test_every_message_arrives_in_order_and_spin_stops_at_done(context, spinner):
    node = rclpy.create_node("spun", context=context)
    peer = Peer(context)
    got: list[int] = []
    node.create_subscription(Int64, HOT, lambda m: got.append(m.data), rc.STREAM_QOS)
    pub = peer.node.create_publisher(Int64, HOT, rc.STREAM_QOS)

    def burst() -> None:
        assert wait(lambda: pub.get_subscription_count() > 0)
        for k in range(500):  # a burst: several messages wait at each wake-up
            pub.publish(Int64(data=k))

    sender = threading.Thread(target=burst)
    sender.start()
    t0 = time.monotonic()
    spin_node(node, spinner, done=lambda: len(got) >= 500 or time.monotonic() - t0 > 30)
    sender.join()
    peer.close()
    node.destroy_node()
    assert got == list(range(500))


@pytest.mark.parametrize("spinner", SPINNERS)
def test_services_timers_and_later_subscriptions_are_served(context, spinner):
    node = rclpy.create_node("spun", context=context)
    peer = Peer(context)
    hot: list[int] = []
    cold: list[int] = []
    late: list[int] = []
    ticks = [0]
    node.create_subscription(Int64, HOT, lambda m: hot.append(m.data), rc.STREAM_QOS)
    node.create_subscription(Int64, COLD, lambda m: cold.append(m.data), rc.STREAM_QOS)
    node.create_service(Trigger, "/spin_test/trigger", lambda _req, res: (setattr(res, "success", True), res)[1])

    def tick() -> None:
        ticks[0] += 1
        if ticks[0] == 3:  # an entity made from a callback
            node.create_subscription(Int64, LATE, lambda m: late.append(m.data), rc.STREAM_QOS)

    rc.wall_timer(node, 0.02, tick)
    pubs = {t: peer.node.create_publisher(Int64, t, rc.STREAM_QOS) for t in (HOT, COLD, LATE)}
    client = peer.node.create_client(Trigger, "/spin_test/trigger")
    result: dict[str, object] = {}

    def drive() -> None:
        assert wait(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 20.0)
        assert client.wait_for_service(timeout_sec=10.0)
        fut = client.call_async(Trigger.Request())
        for k in range(300):  # hot traffic throughout
            pubs[HOT].publish(Int64(data=k))
            if k % 30 == 0:
                pubs[COLD].publish(Int64(data=k))
                pubs[LATE].publish(Int64(data=k))
            time.sleep(0.001)
        assert wait(fut.done, 10.0)
        result["service"] = fut.result().success
        result["ticks"] = ticks[0]

    driver = threading.Thread(target=drive)
    driver.start()
    t0 = time.monotonic()
    spin_node(node, spinner, done=lambda: ("ticks" in result and ticks[0] >= result["ticks"] + 5  # type: ignore[operator]
                                                   and len(hot) == 300 and len(late) == 10) or time.monotonic() - t0 > 40)
    driver.join()
    peer.close()
    node.destroy_node()
    assert result.get("service") is True
    assert hot == list(range(300))
    assert cold == late == list(range(0, 300, 30))
    assert ticks[0] >= result["ticks"] + 5, "the wall timer keeps firing"  # type: ignore[operator]


def test_a_signal_is_told_from_a_failure(context):
    other = Context()
    rclpy.init(context=other, domain_id=private_domain(), signal_handler_options=SignalHandlerOptions.NO)
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            try:
                raise RuntimeError("Unable to convert call argument '0' to Python object") from ki
            except RuntimeError as exc:
                assert interrupted(exc, other)  # the C++ executor's wrapping of a KeyboardInterrupt
        assert not interrupted(RuntimeError("a bug"), other, grace=0.05)  # the context is fine: a failure
        rclpy.shutdown(context=other)
        assert interrupted(RuntimeError("publisher's context is invalid"), other)  # the context went down: the shutdown
    finally:
        rclpy.try_shutdown(context=other)


def test_make_executor_refuses_an_unknown_spinner(context):
    assert make_executor("events", context) is not None
    with pytest.raises(ValueError, match="events, single_threaded"):
        make_executor("fast_lane_v2", context)


def test_shutdown_tolerates_the_signal_handler_winning_the_race(monkeypatch):
    """rclpy's signal handler shuts the context down from another thread; when that lands between try_shutdown's
    check and its call, rcl says "rcl_shutdown already called" (the traceback one fresh-clone Ctrl-C printed). That is
    a shutdown, not a failure; the same error with the context still up, or any other error, is raised."""
    from fliptail_sim.ros.spinning import shutdown

    real = rclpy.try_shutdown

    def racing(context=None):
        real(context=context)  # the handler's thread got there first
        raise RuntimeError("failed to shutdown: rcl_shutdown already called on the given context")

    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    monkeypatch.setattr(rclpy, "try_shutdown", racing)
    shutdown(ctx)
    assert not ctx.ok()

    def failing(context=None):
        raise RuntimeError("failed to shutdown: rcl_shutdown already called on the given context")

    ctx2 = Context()
    rclpy.init(context=ctx2, signal_handler_options=SignalHandlerOptions.NO)
    monkeypatch.setattr(rclpy, "try_shutdown", failing)
    try:
        with pytest.raises(RuntimeError, match="already called"):
            shutdown(ctx2)  # the context is still up: a real failure
    finally:
        monkeypatch.setattr(rclpy, "try_shutdown", real)
        real(context=ctx2)
