"""The recorder node: raw subscriptions written unchanged into a rosbag2 bag (rosbags).

Timestamps are the node's clock: simulated time when the graph runs on /clock (use_sim_time).
Messages that arrive before the first /clock (the latched design, say) are held and written at the
first simulated instant, so the bag starts at its first data, not at t = 0. Each topic carries the
QoS its publishers offer (``offered_qos_profiles``, as ``ros2 bag record`` writes them).
On Ctrl-C or SIGTERM it first writes what has already arrived (the backlog its subscriptions hold: a run that ends
leaves the last second of a fast stream there on a loaded machine), until nothing new came for DRAIN_QUIET or
DRAIN_MAX has passed (a second signal ends it at once), then closes the bag; after SIGKILL everything up to the last
closed split (one second of wall time by default) reads back (see :mod:`fliptail_control.runs.bag_writer`).
"""

from __future__ import annotations

import sys
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from fliptail_control.runs.bag_writer import STORAGES, SplitBagWriter
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros import spinning
from fliptail_sim.validation import ConfigError


def get_message(msgtype: str) -> type:
    """The Python class of ``pkg/msg/Name`` (what rosidl_runtime_py does; not on the pip path)."""
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


#: After a stop request: the recorder stops once nothing new arrived for this long (wall s) ...
DRAIN_QUIET = 0.25
#: ... or this long after the request at the latest (within the 5 s fliptail up allows before it escalates).
DRAIN_MAX = 3.0


#: rosbag2's spelling of an infinite duration (rmw's RMW_DURATION_INFINITE as sec/nsec)
INFINITE = QosTime(2147483647, 4294967295)


def _qos_time(d: Duration) -> QosTime:
    ns = int(d.nanoseconds)
    if ns <= 0:
        return QosTime(0, 0)
    if ns >= 2147483647 * 10**9:
        return INFINITE
    return QosTime(ns // 10**9, ns % 10**9)


def offered_qos(profile: QoSProfile) -> Qos:
    """A publisher's QoS (from graph discovery) as rosbags writes it into ``offered_qos_profiles``."""
    return Qos(QosHistory(int(profile.history)), int(profile.depth), QosReliability(int(profile.reliability)),
               QosDurability(int(profile.durability)), _qos_time(profile.deadline), _qos_time(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), _qos_time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


class RecorderNode(Node):
    """The recorder: the stack's topics into a rosbag2 bag (MCAP or sqlite3), each with its offered QoS."""
    def __init__(self) -> None:
        super().__init__(wire.RECORDER, namespace=wire.NS)
        self.containment = rc.Containment(self)
        rc.contain_parameter_services(self, self.containment)
        text = ParameterDescriptor  # the read-only parameters without a range or choices: a description alone
        self.declare_parameter("bag", "", text(description="the bag directory to write (required)", read_only=True))
        self.declare_parameter("storage", "mcap", rc.choice_descriptor(STORAGES, "storage plugin of the bag", True))
        self.declare_parameter("topics", [""], text(description="topics to record; empty: every topic of the stack",
                                                    read_only=True))
        self.declare_parameter("split_seconds", 1.0, rc.float_range(0.05, 3600.0, "wall seconds per split file (what a "
                                                                    "SIGKILL can lose at most)", True))
        self.declare_parameter("overwrite", False, text(description="replace an existing bag directory", read_only=True))
        self.spinner = rc.declare_spinner(self)
        g = self.get_parameter
        bag = str(g("bag").value)
        if not bag:
            raise ConfigError("the recorder needs a bag directory: -p bag:=DIR")
        self.writer = SplitBagWriter(bag, str(g("storage").value), float(g("split_seconds").value), bool(g("overwrite").value))
        wanted = [t for t in g("topics").value if t] or [t.name for t in wire.STACK_TOPICS]
        self.topics = wanted
        known = {t.name: (t.msgtype, t.latched, t.qos.reliable) for t in wire.STACK_TOPICS}
        self.pending = {t: known.get(t) for t in wanted}
        self.early: list[tuple[str, bytes]] = []  # arrived before the clock knew the time
        self.qos_known: set[str] = set()
        self.count = 0
        self._drain: spinning.QuietWatch | None = None  # once a stop was requested
        rc.wall_timer(self, 0.2, self._tick)
        self._tick()
        self.get_logger().info(f"recording {len(wanted)} topics into {bag} ({self.writer.storage})")

    def _subscribe(self, topic: str, msgtype: str, latched: bool, reliable: bool) -> None:
        """Subscribe as ``ros2 bag record`` adapts: reliable only if every publisher is (a reliable reader does not
        match a best-effort writer, /clock for one), transient local for latched topics."""
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        self.writer.add_topic(topic, msgtype)
        cls = get_message(msgtype)

        def on_msg(data: bytes, topic: str = topic) -> None:
            if topic not in self.qos_known:  # the first message: its publishers are discovered by now
                self._learn_qos(topic)
            now = self.get_clock().now().nanoseconds
            if now == 0:  # on sim time before the first /clock: the time is not known yet
                self.early.append((topic, data))
            else:
                self._flush_early(now)
                self.writer.write(topic, now, data)
            self.count += 1

        self.create_subscription(cls, topic, self.containment.guard(f"recording {topic}", on_msg), qos, raw=True)

    def _learn_qos(self, topic: str) -> None:
        """Write the QoS the topic's publishers offer into the bag (before its first message)."""
        profiles = [offered_qos(p.qos_profile) for p in self.get_publishers_info_by_topic(topic)]
        if not profiles and topic in wire.TOPICS_BY_NAME:  # not discovered (yet): what the stack's publisher offers
            profiles = [offered_qos(wire.TOPICS_BY_NAME[topic].qos.profile())]
        self.writer.set_offered_qos(topic, profiles)
        self.qos_known.add(topic)

    def _flush_early(self, now: int) -> None:
        for topic, data in self.early:
            self.writer.write(topic, now, data)
        self.early.clear()

    def _tick(self) -> None:
        """Subscribe to topics as their types become known; rotate the open split."""
        if any(v is None for v in self.pending.values()):
            known = dict(self.get_topic_names_and_types())
            for topic, info in list(self.pending.items()):
                if info is None and topic in known:
                    pubs = self.get_publishers_info_by_topic(topic)
                    latched = any(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
                    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
                    self.pending[topic] = (known[topic][0], latched, reliable)
        for topic, info in list(self.pending.items()):
            if info is not None:
                self._subscribe(topic, *info)
                del self.pending[topic]
        now = self.get_clock().now().nanoseconds
        if self.early and now != 0:
            self._flush_early(now)
        self.writer.maybe_rotate()

    def drained(self) -> bool:
        """Whether a stop was requested and what had arrived is written (see the module docstring)."""
        stop = spinning.stop_requested()
        if stop is None:
            return False
        first, how_many = stop
        if self._drain is None:
            self._drain = spinning.QuietWatch(first, DRAIN_QUIET, DRAIN_MAX)
        return self._drain.done(self.count, time.monotonic()) or how_many > 1

    def destroy_node(self) -> None:
        """Close the bag (it stays readable however the run ended), then the node."""
        self._flush_early(max(1, self.get_clock().now().nanoseconds))  # never a clock: at its first instant
        self.writer.close()
        print(f"[recorder] closed {self.writer.path} with {self.count} messages", file=sys.stderr)  # the context may be gone
        super().destroy_node()


def _spin(node: RecorderNode) -> None:
    spinning.spin_node(node, node.spinner, done=node.drained)


def main(args: list[str] | None = None) -> int:
    """Run the recorder node (``ros2 run fliptail recorder``): a stop writes what had arrived, then closes the bag."""
    return rc.run_node(RecorderNode, args, _spin, drain_on_stop=True)


if __name__ == "__main__":
    raise SystemExit(main())
