"""The stream codec (fliptail_sim.cdr) against rclpy's own serialization, both ways.

The expected messages come from rclpy (``serialize_message``/``deserialize_message``, its C type support), not from
the code under test. Byte equality is not asked: rclpy leaves its alignment padding uninitialised and may add
trailing bytes, so every writer is checked by rclpy reading it back, and every reader by reading what rclpy wrote.
"""

from __future__ import annotations

import random

import numpy as np
import pytest

rclpy_serialization = pytest.importorskip("rclpy.serialization")
from geometry_msgs.msg import TwistStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from fliptail_sim import cdr, wire  # noqa: E402
from fliptail_sim.ros import plumbing as rc  # noqa: E402

serialize, deserialize = rclpy_serialization.serialize_message, rclpy_serialization.deserialize_message


def cases(count: int, seed: int = 7):
    """Random joint states: every alignment of frame id and names, empty and full arrays, large stamps."""
    rng = random.Random(seed)
    for _ in range(count):
        n = rng.randint(0, 7)
        names = ["j" * rng.randint(0, 6) + str(i) for i in range(n)]
        frame = "f" * rng.randint(0, 9)
        arrays = [[rng.uniform(-5, 5) for _ in range(rng.choice([0, n, rng.randint(0, 4)]))] for _ in range(3)]
        yield rng.randint(0, 10**12), frame, names, arrays


def joint_state(ns: int, frame: str, names: list[str], arrays: list[list[float]]) -> JointState:
    m = JointState()
    m.header.stamp = rc.stamp_from_ns(ns)
    m.header.frame_id = frame
    m.name = names
    m.position, m.velocity, m.effort = arrays
    return m


def test_joint_state_writer_is_read_back_by_rclpy() -> None:
    for ns, frame, names, arrays in cases(400):
        raw = cdr.JointStateWriter(names).serialize(ns, np.array(arrays[0]), arrays[1], arrays[2], frame)
        assert deserialize(raw, JointState) == joint_state(ns, frame, names, arrays)


def test_joint_state_reader_reads_rclpy() -> None:
    for ns, frame, names, arrays in cases(400, seed=8):
        n = len(names)
        got = cdr.parse_joint_state(serialize(joint_state(ns, frame, names, arrays)))
        assert (got.stamp_ns, got.frame_id, got.names) == (ns, frame, names)
        assert [list(got.position), list(got.velocity), list(got.effort)] == arrays
        sizes = (len(arrays[0]), len(arrays[1]), len(arrays[2]))
        for reader in (cdr.JointStateReader(names, len(frame), sizes), cdr.JointStateReader(names, len(frame) + 1),
                       cdr.JointStateReader(["other"] * n, len(frame), sizes)):  # its own layout, and two others
            assert reader.read(serialize(joint_state(ns, frame, names, arrays))) == got


def test_twist_and_clock_both_ways() -> None:
    rng = random.Random(3)
    for _ in range(200):
        ns, frame, vx = rng.randint(0, 10**12), "w" * rng.randint(0, 9), rng.uniform(-2, 2)
        v = TwistStamped()
        v.header.stamp = rc.stamp_from_ns(ns)
        v.header.frame_id = frame
        v.twist.linear.x = vx
        assert deserialize(cdr.TwistWriter(frame).serialize(ns, vx), TwistStamped) == v
        assert cdr.parse_twist_stamped(serialize(v)) == (ns, vx)
        c = Clock()
        c.clock = rc.stamp_from_ns(ns)
        assert deserialize(cdr.clock_bytes(ns), Clock) == c


def test_the_nodes_stream_messages() -> None:
    """What the simulator publishes (names joint_1..n, frame world) and the controller's signed command."""
    names = wire.joint_names(5)
    th, dth, tau = np.linspace(-1, 1, 5), np.linspace(2, -2, 5), np.full(5, 0.01)
    raw = cdr.JointStateWriter(names).serialize(5_000_000, th, dth, tau)
    assert deserialize(raw, JointState) == joint_state(5_000_000, "", names, [th.tolist(), dth.tolist(), tau.tolist()])
    sig = wire.sign_command(b"k" * 16, 5_000_000, tau.tolist())
    assert len(sig) == wire.SIGNATURE_LENGTH
    cmd = cdr.JointStateReader(names, wire.SIGNATURE_LENGTH, (0, 0, 5)).read(
        cdr.JointStateWriter(names).serialize(5_000_000, (), (), tau, sig))
    assert wire.signature_ok(b"k" * 16, cmd.stamp_ns, cmd.effort, cmd.frame_id)


def test_a_reader_takes_its_own_layout_at_fixed_offsets(monkeypatch) -> None:
    """The messages of the layout a reader is made for never need the general parser; the rest all do."""
    names = wire.joint_names(5)
    state = cdr.JointStateReader(names)
    command = cdr.JointStateReader(names, wire.SIGNATURE_LENGTH, (0, 0, 5))
    writer = cdr.JointStateWriter(names)
    own_state = writer.serialize(7, np.ones(5), np.ones(5), np.ones(5))
    own_command = writer.serialize(7, (), (), np.ones(5), "s" * wire.SIGNATURE_LENGTH)
    expected = cdr.parse_joint_state(own_state), cdr.parse_joint_state(own_command)
    general = []
    monkeypatch.setattr(cdr, "parse_joint_state", lambda raw: general.append(raw) or expected[0])
    assert (state.read(own_state), command.read(own_command)) == expected and general == []
    for other in (writer.serialize(7, np.ones(4), np.ones(5), np.ones(5)), own_command):
        state.read(other)
    assert len(general) == 2


@pytest.mark.parametrize("raw, why", [
    (b"", "not little-endian CDR"),
    (b"\x00\x00\x00\x00" + bytes(16), "not little-endian CDR"),  # big endian
    (b"\x00\x01\x00\x00" + bytes(8) + b"\xff\xff\x00\x00" + bytes(4), "bad frame_id"),
])
def test_malformed_bytes_are_refused_with_the_reason(raw: bytes, why: str) -> None:
    with pytest.raises(cdr.CdrError, match=why):
        cdr.parse_joint_state(raw)
    with pytest.raises(cdr.CdrError):
        cdr.parse_twist_stamped(raw)


def test_truncated_messages_are_refused() -> None:
    full = serialize(joint_state(1, "world", wire.joint_names(3), [[0.1] * 3, [0.2] * 3, [0.3] * 3]))
    for cut in range(0, len(full) - 3, 3):  # rclpy may add up to 4 trailing bytes a reader never needs
        if cut < len(full) - 8:
            with pytest.raises(cdr.CdrError):
                cdr.parse_joint_state(full[:cut])
    twist = serialize(TwistStamped())
    with pytest.raises(cdr.CdrError):
        cdr.parse_twist_stamped(twist[:30])
