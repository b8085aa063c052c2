"""The recorder node: raw subscriptions written unchanged into a rosbag2 bag (rosbags).

Timestamps are the node's clock: simulated time when the graph runs on /clock (use_sim_time).
It closes the bag on Ctrl-C and SIGTERM; after SIGKILL everything up to the last closed split
(one second of wall time by default) reads back (see :mod:`fliptail_control.runs.bag_writer`).
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from fliptail_control.runs.bag_writer import SplitBagWriter
from fliptail_sim import wire
from fliptail_sim.ros import plumbing as rc
from fliptail_sim.ros import spinning
from fliptail_sim.validation import ConfigError


def get_message(msgtype: str) -> type:
    """The Python class of ``pkg/msg/Name`` (what rosidl_runtime_py does; not on the pip path)."""
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__(wire.RECORDER, namespace=wire.NS)
        self.containment = rc.Containment(self)
        rc.contain_parameter_services(self, self.containment)
        self.declare_parameter("bag", "")
        self.declare_parameter("storage", "mcap")
        self.declare_parameter("topics", [""])
        self.declare_parameter("split_seconds", 1.0)
        self.declare_parameter("overwrite", False)
        self.spinner = rc.declare_spinner(self)
        g = self.get_parameter
        bag = str(g("bag").value)
        if not bag:
            raise ConfigError("the recorder needs a bag directory: -p bag:=DIR")
        self.writer = SplitBagWriter(bag, str(g("storage").value), float(g("split_seconds").value), bool(g("overwrite").value))
        wanted = [t for t in g("topics").value if t] or [t.name for t in wire.STACK_TOPICS]
        self.topics = wanted
        known = {t.name: (t.msgtype, t.latched) for t in wire.STACK_TOPICS}
        self.pending = {t: known.get(t) for t in wanted}
        self.count = 0
        rc.wall_timer(self, 0.2, self._tick)
        self._tick()
        self.get_logger().info(f"recording {len(wanted)} topics into {bag} ({self.writer.storage})")

    def _subscribe(self, topic: str, msgtype: str, latched: bool) -> None:
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        self.writer.add_topic(topic, msgtype)
        cls = get_message(msgtype)

        def on_msg(data: bytes, topic: str = topic) -> None:
            self.writer.write(topic, self.get_clock().now().nanoseconds, data)
            self.count += 1

        self.create_subscription(cls, topic, self.containment.guard(f"recording {topic}", on_msg), qos, raw=True)

    def _tick(self) -> None:
        """Subscribe to topics as their types become known; rotate the open split."""
        if any(v is None for v in self.pending.values()):
            known = dict(self.get_topic_names_and_types())
            for topic, info in list(self.pending.items()):
                if info is None and topic in known:
                    pubs = self.get_publishers_info_by_topic(topic)
                    latched = any(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
                    self.pending[topic] = (known[topic][0], latched)
        for topic, info in list(self.pending.items()):
            if info is not None:
                self._subscribe(topic, *info)
                del self.pending[topic]
        self.writer.maybe_rotate()

    def destroy_node(self) -> None:
        self.writer.close()
        print(f"[recorder] closed {self.writer.path} with {self.count} messages", file=sys.stderr)  # the context may be gone
        super().destroy_node()


def _spin(node: RecorderNode) -> None:
    spinning.spin_node(node, node.spinner)


def main(args: list[str] | None = None) -> int:
    return rc.run_node(RecorderNode, args, _spin)


if __name__ == "__main__":
    raise SystemExit(main())
