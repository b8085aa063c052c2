"""The stream messages as bytes: sensor_msgs/JointState, geometry_msgs/TwistStamped and rosgraph_msgs/Clock
written to and read from their serialized form (XCDR1, little endian), as ``rclpy.serialization`` does.

Why: on this machine rclpy spends about 60-100 µs of CPU publishing a JointState *object* (the conversion into a C
message and the typed write) and 35 µs publishing the same message already serialized; a raw subscription takes a
message in about 40 µs where a typed one takes 100-140 µs (two-process micro-benchmarks, in the README's "The graph at
a robot's rates"; ``benchmarks/bench_controller.py`` sets the controller's path beside rclpy's message path).
The state, velocity and command streams cross the graph once per control period, so the simulator, the controller
and the monitor publish and read these bytes with ``publish(bytes)`` and ``create_subscription(..., raw=True)``. What
goes on the wire, and into a bag, is the same CDR either way; the tests compare every writer and reader here with
rclpy's own ``serialize_message``/``deserialize_message``.

Layout after the 4-byte encapsulation header (offsets are relative to its end, each field aligned to its size):
``std_msgs/Header`` is int32 sec, uint32 nanosec, string frame_id (uint32 length counting the NUL, the bytes, NUL).
A ``sequence<string>`` is a uint32 count then each string; a ``sequence<double>`` is a uint32 count then the doubles
aligned to 8. A TwistStamped's Twist is six doubles (linear x, y, z, angular x, y, z) aligned to 8. No ROS import.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = ["CdrError", "JointStateReader", "JointStateReading", "JointStateWriter", "TwistWriter", "clock_bytes",
           "parse_joint_state", "parse_twist_stamped"]

#: The encapsulation header: CDR (XCDR1), little endian, no options.
ENCAPSULATION = b"\x00\x01\x00\x00"
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_NUL = b"\x00"


class CdrError(ValueError):
    """The bytes are not a well-formed little-endian CDR message of the expected type."""


def _string(data: bytes, at: int) -> bytes:
    """A CDR string written at offset ``at`` (relative to the header's end): padding to 4, length, bytes, NUL."""
    pad = -at & 3
    return b"\x00" * pad + _U32.pack(len(data) + 1) + data + _NUL


def _header(stamp_ns: int, frame_id: bytes) -> bytes:
    """The encapsulation and a std_msgs/Header: 12 + len(frame_id) + 1 bytes of message."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return ENCAPSULATION + _STAMP.pack(sec, nanosec) + _U32.pack(len(frame_id) + 1) + frame_id + _NUL


class JointStateWriter:
    """sensor_msgs/JointState with fixed joint names, serialized in a few µs.

    The names block is built once for each alignment it can start at (the frame id before it has any length).
    ``serialize`` takes the three arrays as float64 numpy arrays or sequences (an empty one is an empty field).
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        encoded = [s.encode() for s in self.names]
        self._names: dict[int, bytes] = {}
        for start in range(4):  # the offset mod 4 the sequence's count is written at (it is padded to 4 first)
            block = bytearray(b"\x00" * (-start & 3))
            block += _U32.pack(len(encoded))
            for s in encoded:
                block += _string(s, start + len(block))
            self._names[start] = bytes(block)

    def serialize(self, stamp_ns: int, position: Sequence[float] | np.ndarray, velocity: Sequence[float] | np.ndarray,
                  effort: Sequence[float] | np.ndarray, frame_id: str = "") -> bytes:
        """The message's bytes, as ``rclpy.serialization.serialize_message`` writes them."""
        head = _header(stamp_ns, frame_id.encode())
        parts = [head, self._names[(len(head) - 4) & 3]]
        at = len(head) - 4 + len(parts[1])
        for values in (position, velocity, effort):
            count = len(values)
            pad = -at & 3
            parts.append(b"\x00" * pad + _U32.pack(count))
            at += pad + 4
            if count:
                pad = -at & 7
                data = np.asarray(values, dtype="<f8").tobytes()
                parts.append(b"\x00" * pad + data)
                at += pad + len(data)
        return b"".join(parts)


class TwistWriter:
    """geometry_msgs/TwistStamped in a fixed frame carrying only ``twist.linear.x`` (the head velocity v)."""

    def __init__(self, frame_id: str) -> None:
        self.frame = frame_id.encode()
        at = 8 + 4 + len(self.frame) + 1
        self._pad = b"\x00" * (-at & 7)
        self._rest = struct.Struct("<5d").pack(0.0, 0.0, 0.0, 0.0, 0.0)

    def serialize(self, stamp_ns: int, vx: float) -> bytes:
        """The message's bytes, as ``rclpy.serialization.serialize_message`` writes them."""
        return _header(stamp_ns, self.frame) + self._pad + struct.pack("<d", vx) + self._rest


def clock_bytes(stamp_ns: int) -> bytes:
    """rosgraph_msgs/Clock at ``stamp_ns``."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return ENCAPSULATION + _STAMP.pack(sec, nanosec)


class JointStateReading(NamedTuple):
    """A sensor_msgs/JointState read from its CDR: stamp (ns), frame, names and the three arrays."""

    stamp_ns: int
    frame_id: str
    names: list[str]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def parse_joint_state(raw: bytes | memoryview) -> JointStateReading:
    """Read a JointState's serialized form (see the module docstring) in a few µs instead of about fourteen.

    Raises :class:`CdrError` for bytes that are not one: a refusal says which part was wrong.
    """
    buf = bytes(raw)
    end = len(buf)
    if end < 16 or buf[0] != 0 or buf[1] != 1:
        raise CdrError("not little-endian CDR")
    unpack = struct.unpack_from
    sec, nanosec, length = unpack("<iII", buf, 4)  # stamp, then frame_id's length (already 4-aligned)
    pos = 16
    if length == 0 or pos + length > end:
        raise CdrError("bad frame_id")
    frame_id = buf[pos : pos + length - 1].decode("utf-8", "replace")
    pos += length
    pos += -(pos - 4) & 3
    if pos + 4 > end:
        raise CdrError("truncated")
    (count,) = unpack("<I", buf, pos)
    pos += 4
    if count > 1 << 16:
        raise CdrError("bad name sequence")
    names = []
    for _ in range(count):
        pos += -(pos - 4) & 3
        if pos + 4 > end:
            raise CdrError("truncated")
        (length,) = unpack("<I", buf, pos)
        pos += 4
        if length == 0 or pos + length > end:
            raise CdrError("bad name")
        names.append(buf[pos : pos + length - 1].decode("utf-8", "replace"))
        pos += length
    arrays: list[tuple[float, ...]] = []
    for _ in range(3):  # position, velocity, effort
        pos += -(pos - 4) & 3
        if pos + 4 > end:
            raise CdrError("truncated")
        (count,) = unpack("<I", buf, pos)
        pos += 4
        if count:
            pos += -(pos - 4) & 7
        if count > 1 << 20 or pos + 8 * count > end:
            raise CdrError("bad double sequence")
        arrays.append(unpack(f"<{count}d", buf, pos))
        pos += 8 * count
    return JointStateReading(sec * 1_000_000_000 + nanosec, frame_id, names, *arrays)


class JointStateReader:
    """Reads the JointStates one publisher sends: fixed joint names, a frame id of one length, arrays of fixed sizes
    (``sizes``: position, velocity, effort; a state has n of each, a torque command only n efforts).

    Such a message has one layout, so it is read with one precompiled ``struct`` at fixed offsets (about 2 µs); any
    other message (other names, another frame length, arrays of other sizes) goes through :func:`parse_joint_state`,
    which reads or refuses anything. Both return the same :class:`JointStateReading`.
    """

    def __init__(self, names: Sequence[str], frame_length: int = 0, sizes: tuple[int, int, int] | None = None) -> None:
        self.names = list(names)
        self.sizes = sizes if sizes is not None else (len(self.names),) * 3
        writer = JointStateWriter(names)
        p, v, e = (np.zeros(k) for k in self.sizes)
        template = writer.serialize(0, p, v, e, "x" * frame_length)
        self.size = len(template)
        self._frame_end = 16 + frame_length + 1
        self._head = template[12:16]  # the frame id's length
        self._names_block = writer._names[(self._frame_end - 4) & 3]
        self._arrays_at = self._frame_end + len(self._names_block)
        fmt, at, self._slices = ["<"], self._arrays_at, []
        index = 0
        for k in self.sizes:
            pad = -(at - 4) & 3
            fmt.append(f"{pad}xI" if pad else "I")
            at += pad + 4
            pad = -(at - 4) & 7 if k else 0
            fmt.append((f"{pad}x" if pad else "") + f"{k}d")
            at += pad + 8 * k
            self._slices.append((index, slice(index + 1, index + 1 + k)))
            index += 1 + k
        self._arrays = struct.Struct("".join(fmt))

    def read(self, raw: bytes | memoryview) -> JointStateReading:
        """The message (:class:`CdrError` for bytes that are not a JointState)."""
        buf = bytes(raw)
        fe = self._frame_end
        if (len(buf) >= self.size and buf[:2] == ENCAPSULATION[:2] and buf[12:16] == self._head
                and buf[fe : self._arrays_at] == self._names_block):
            v = self._arrays.unpack_from(buf, self._arrays_at)
            (c0, s0), (c1, s1), (c2, s2) = self._slices
            if (v[c0], v[c1], v[c2]) == self.sizes:
                sec, nanosec = _STAMP.unpack_from(buf, 4)
                return JointStateReading(sec * 1_000_000_000 + nanosec, buf[16 : fe - 1].decode("utf-8", "replace"),
                                         self.names, v[s0], v[s1], v[s2])
        return parse_joint_state(buf)


def parse_twist_stamped(raw: bytes | memoryview) -> tuple[int, float]:
    """(stamp ns, twist.linear.x) of a TwistStamped's serialized form; :class:`CdrError` if it is not one."""
    buf = bytes(raw)
    end = len(buf)
    if end < 16 or buf[0] != 0 or buf[1] != 1:
        raise CdrError("not little-endian CDR")
    sec, nanosec, length = struct.unpack_from("<iII", buf, 4)
    pos = 16 + length
    pos += -(pos - 4) & 7
    if length == 0 or pos + 48 > end:
        raise CdrError("truncated TwistStamped")
    (vx,) = struct.unpack_from("<d", buf, pos)
    return sec * 1_000_000_000 + nanosec, vx
