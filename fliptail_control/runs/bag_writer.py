"""A rosbag2 writer that survives being killed: split files, each closed and listed as it goes.

rosbags writes one storage file and its metadata.yaml on close; a killed recorder would leave no
readable bag. Here every split (``split_seconds`` of wall time, 1 s by default) is written as a
complete rosbags bag in ``BAG/.inprogress/``, then its storage file is moved into ``BAG/`` and
``BAG/metadata.yaml`` is rewritten (atomically, via a temporary file) to list every closed split.
After a SIGKILL the bag holds everything up to the last closed split; the split that was open
is left in ``.inprogress`` (rosbag2 ignores it). Ctrl-C and SIGTERM close the open split first.

The result is an ordinary multi-file rosbag2 bag (version 9), MCAP by default (what Jazzy's
``ros2 bag record`` writes and Foxglove opens) or sqlite3, readable by rosbags, ``ros2 bag``
and this package's analysis.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Writer

from fliptail_control.runs.errors import BagError
from fliptail_sim.validation import ConfigError, positive

STORAGES = ("mcap", "sqlite3")


class BagExistsError(ConfigError):
    """The bag directory exists and overwriting was not asked for."""


@dataclass
class _Split:
    index: int
    writer: Writer
    connections: dict[str, Connection]
    opened: float


class SplitBagWriter:
    """Write serialized messages into a rosbag2 bag made of closed splits."""

    def __init__(self, path: Path | str, storage: str = "mcap", split_seconds: float = 1.0, overwrite: bool = False) -> None:
        from rosbags.typesys import Stores, get_typestore

        if storage not in STORAGES:
            raise ConfigError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        split_seconds = positive("split_seconds", split_seconds, "s", ConfigError)
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise BagExistsError(f"{self.path} exists; refusing to overwrite it (ask for overwrite to replace it)")
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)
        (self.path / ".inprogress").mkdir()
        self.storage = storage
        self.split_seconds = float(split_seconds)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.topics: dict[str, str] = {}  # topic -> msgtype, in registration order
        self.qos: dict[str, list[Qos]] = {}  # topic -> offered QoS profiles
        self.files: list[dict[str, Any]] = []
        self.counts: dict[str, int] = {}
        self.split: _Split | None = None
        self.next_index = 0
        self.last_ns = -1
        self.closed = False
        self._write_metadata()

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        """Register a topic; ``offered_qos`` are its publishers' QoS profiles, written to the bag as ``ros2 bag
        record`` does (``offered_qos_profiles``), so that a replay offers latched topics as latched again."""
        if topic in self.topics:
            if self.topics[topic] != msgtype:
                raise BagError(f"{topic} is already recorded as {self.topics[topic]}, not {msgtype}")
            return
        if msgtype not in self.typestore.types:
            raise BagError(f"unknown message type {msgtype} (not in the ROS 2 Jazzy typestore)")
        self.topics[topic] = msgtype
        self.qos[topic] = list(offered_qos)
        self.counts[topic] = 0

    def set_offered_qos(self, topic: str, offered_qos: Sequence[Qos]) -> None:
        """The topic's offered QoS profiles from now on (the open split keeps what its connection was written with)."""
        if topic not in self.topics:
            raise BagError(f"topic {topic} was not added to the bag")
        self.qos[topic] = list(offered_qos)

    def _open_split(self) -> _Split:
        from rosbags.rosbag2 import StoragePlugin, Writer

        name = f"{self.path.name}_{self.next_index}"
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        w = Writer(self.path / ".inprogress" / name, version=9, storage_plugin=plugin)
        w.open()
        self.split = _Split(self.next_index, w, {}, time.monotonic())
        self.next_index += 1
        return self.split

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message of a registered topic."""
        if self.closed:
            raise RuntimeError("the bag is closed")
        msgtype = self.topics.get(topic)
        if msgtype is None:
            raise BagError(f"topic {topic} was not added to the bag")
        sp = self.split or self._open_split()
        conn = sp.connections.get(topic)
        if conn is None:
            conn = sp.writer.add_connection(topic, msgtype, typestore=self.typestore, offered_qos_profiles=self.qos[topic])
            sp.connections[topic] = conn
        # strictly increasing log times: /clock is decimated, so many messages share a receive time, and
        # readers merge the split files by log time; one nanosecond apart keeps the arrival order
        ts = max(int(timestamp_ns), self.last_ns + 1)
        self.last_ns = ts
        sp.writer.write(conn, ts, data)
        self.counts[topic] += 1
        self.maybe_rotate()

    def maybe_rotate(self) -> None:
        """Close the open split if it is older than ``split_seconds`` (call it from a wall timer too)."""
        if self.split is not None and time.monotonic() - self.split.opened >= self.split_seconds:
            self._close_split()

    def _close_split(self) -> None:
        sp, self.split = self.split, None
        if sp is None:
            return
        sp.writer.close()
        tmpdir = sp.writer.path
        meta: dict[str, Any] = yaml.safe_load((tmpdir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        for rel in meta["relative_file_paths"]:
            (tmpdir / rel).replace(self.path / rel)
        self.files.append({"meta": meta})
        shutil.rmtree(tmpdir, ignore_errors=True)
        self._write_metadata()

    def _write_metadata(self) -> None:
        metas = [f["meta"] for f in self.files]
        starts = [m["starting_time"]["nanoseconds_since_epoch"] for m in metas if m["message_count"]]
        ends = [m["starting_time"]["nanoseconds_since_epoch"] + m["duration"]["nanoseconds"] for m in metas if m["message_count"]]
        start = min(starts) if starts else 0
        topics: dict[str, dict[str, Any]] = {}
        for m in metas:
            for t in m["topics_with_message_count"]:
                name = t["topic_metadata"]["name"]
                entry = topics.setdefault(name, {"topic_metadata": t["topic_metadata"], "message_count": 0})
                entry["message_count"] += t["message_count"]
        info = {
            "version": 9,
            "storage_identifier": self.storage,
            "relative_file_paths": [p for m in metas for p in m["relative_file_paths"]],
            "duration": {"nanoseconds": (max(ends) - start) if ends else 0},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(m["message_count"] for m in metas),
            "topics_with_message_count": list(topics.values()),
            "compression_format": "",
            "compression_mode": "",
            "files": [f for m in metas for f in m["files"]],
            "custom_data": {"writer": "fliptail recorder (split files)"},
            "ros_distro": "jazzy",
        }
        tmp = self.path / "metadata.yaml.tmp"
        with tmp.open("w") as fh:
            yaml.safe_dump({"rosbag2_bagfile_information": info}, fh, default_flow_style=False, sort_keys=False)
        tmp.replace(self.path / "metadata.yaml")

    def close(self) -> None:
        """Close the open split and finalise metadata.yaml (idempotent)."""
        if self.closed:
            return
        self._close_split()
        shutil.rmtree(self.path / ".inprogress", ignore_errors=True)
        self.closed = True
