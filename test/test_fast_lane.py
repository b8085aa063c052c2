"""The fast lane (``ros_common.FastLane``) that the simulator, controller and ``up`` monitor spin on.

In one process on a private, localhost-only domain: every hot message arrives, in order, and the
node's other work (a service, a timer, a subscription off the lane, one created later) is still served.
"""

from __future__ import annotations

import sys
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
from fliptail_sim.ros import spinning

HOT, COLD, LATE = "/lane_test/hot", "/lane_test/cold", "/lane_test/late"


@pytest.fixture
def context(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=private_domain(), signal_handler_options=SignalHandlerOptions.NO)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def by_executor() -> bool:
    """Whether the running callback was dispatched by the executor (``FastLane.drain``) rather than the lane itself."""
    f = sys._getframe(1)
    while f is not None:
        if f.f_code.co_name == "drain" and "ros_common" in f.f_code.co_filename:
            return True
        f = f.f_back
    return False


def spin_lane(lane: rc.FastLane, cond, timeout: float = 20.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        lane.spin_once(0.05)
    return bool(cond())


def matched(pub, lane: rc.FastLane, count: int = 1) -> bool:
    return spin_lane(lane, lambda: pub.get_subscription_count() >= count, 10.0)


def test_every_hot_message_arrives_in_order(context):
    node = rclpy.create_node("lane", context=context)
    source = rclpy.create_node("source", context=context)
    got: list[int] = []
    drained = [0]

    def on_hot(m: Int64) -> None:
        got.append(m.data)
        drained[0] += by_executor()

    node.create_subscription(Int64, HOT, on_hot, rc.STREAM_QOS)
    pub = source.create_publisher(Int64, HOT, rc.STREAM_QOS)
    with spinning.FastLane(node, (HOT,)) as lane:
        assert matched(pub, lane)
        for k in range(500):  # a burst: several messages wait in the subscription at each wake-up
            pub.publish(Int64(data=k))
        assert spin_lane(lane, lambda: len(got) >= 500)
    assert got == list(range(500))
    assert drained[0] <= 3, "hot messages are the lane's (the executor takes one only if it runs just as one arrives)"
    source.destroy_node()
    node.destroy_node()


def test_services_timers_and_other_subscriptions_are_still_served(context):
    node = rclpy.create_node("lane", context=context)
    peer = rclpy.create_node("peer", context=context)
    hot: list[int] = []
    cold: list[int] = []
    late: list[int] = []
    late_drained = [0]
    ticks = [0]

    def on_late(m: Int64) -> None:
        late.append(m.data)
        late_drained[0] += by_executor()

    node.create_subscription(Int64, HOT, lambda m: hot.append(m.data), rc.STREAM_QOS)
    node.create_subscription(Int64, COLD, lambda m: cold.append(m.data), rc.STREAM_QOS)
    node.create_service(Trigger, "/lane_test/trigger", lambda _req, res: (setattr(res, "success", True), res)[1])

    def tick() -> None:
        ticks[0] += 1
        if ticks[0] == 3:  # an entity made from a callback: the lane takes it up
            node.create_subscription(Int64, LATE, on_late, rc.STREAM_QOS)

    rc.wall_timer(node, 0.02, tick)
    pubs = {t: peer.create_publisher(Int64, t, rc.STREAM_QOS) for t in (HOT, COLD, LATE)}
    client = peer.create_client(Trigger, "/lane_test/trigger")
    peer_ex = SingleThreadedExecutor(context=context)
    peer_ex.add_node(peer)
    stop = threading.Event()

    def peer_spin() -> None:
        while not stop.is_set():
            peer_ex.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=peer_spin, daemon=True)
    thread.start()
    try:
        with spinning.FastLane(node, (HOT, LATE)) as lane:
            assert matched(pubs[HOT], lane) and matched(pubs[COLD], lane)
            assert spin_lane(lane, lambda: pubs[LATE].get_subscription_count() > 0), "the subscription made in a timer"
            assert client.wait_for_service(timeout_sec=10.0)
            fut = client.call_async(Trigger.Request())
            for k in range(300):  # hot traffic throughout
                pubs[HOT].publish(Int64(data=k))
                if k % 30 == 0:
                    pubs[COLD].publish(Int64(data=k))
                    pubs[LATE].publish(Int64(data=k))
                lane.spin_once(0.001)
            ticks_before = ticks[0]
            assert spin_lane(lane, lambda: len(hot) == 300 and len(cold) == 10 and len(late) == 10 and fut.done())
            assert spin_lane(lane, lambda: ticks[0] >= ticks_before + 5), "the wall timer keeps firing"
    finally:
        stop.set()
        thread.join(timeout=5)
        peer_ex.shutdown()
    assert fut.result().success
    assert hot == list(range(300))
    assert cold == late == list(range(0, 300, 30))
    assert late_drained[0] <= 3, "the subscription made later is on the lane"
    peer.destroy_node()
    node.destroy_node()


def test_shared_executor_and_done(context):
    """With a caller's executor the node stays usable by it, and leaves it on close; ``spin_until`` stops at ``done``."""
    node = rclpy.create_node("lane", context=context)
    ex = SingleThreadedExecutor(context=context)
    fired = [0]
    rc.wall_timer(node, 0.01, lambda: fired.__setitem__(0, fired[0] + 1))
    with spinning.FastLane(node, (HOT,), executor=ex) as lane:
        lane.spin_until(lambda: fired[0] >= 5)
        assert 5 <= fired[0] <= 6  # stopped at done(), not spinning on
        before = fired[0]
        rclpy.spin_once(node, executor=ex, timeout_sec=1.0)  # the caller's own spin still reaches the node
        assert fired[0] == before + 1
    assert node not in ex.get_nodes()
    ex.shutdown()
    node.destroy_node()
