"""The wire contract of the stack: node, topic and joint names, QoS profiles, stamps, the status codec.

Everything that crosses DDS or lands in a bag is named here once; the nodes, the recorder, the
analysis of bags, the graph client and the tests all read it from this module. It imports no
rclpy at module level (the analysis of recorded runs uses it without ROS): :meth:`QosSpec.profile`
builds the rclpy profile when a node asks for it.

Messages (common_interfaces only)
---------------------------------
* state ``sensor_msgs/JointState`` on :data:`JOINT_STATES`: names joint_1..joint_n, position θ
  (rad), velocity θ' (rad/s), effort = the torque applied (N·m), stamp = sim time t_k;
* head velocity ``geometry_msgs/TwistStamped`` on :data:`HEAD_VELOCITY`: linear.x = v (m/s);
* command ``sensor_msgs/JointState`` on :data:`TORQUE_COMMAND`: effort = τ, stamp = the stamp of
  the state it answers;
* descriptions ``diagnostic_msgs/DiagnosticStatus``: values are ``key`` → JSON text
  (:func:`encode_values` / :func:`decode_values`).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import struct
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

NS = "/fliptail"
SIMULATOR = "simulator"
CONTROLLER = "controller"
DESIGNER = "designer"
RECORDER = "recorder"

SIMULATOR_NODE = f"{NS}/{SIMULATOR}"
CONTROLLER_NODE = f"{NS}/{CONTROLLER}"
DESIGNER_NODE = f"{NS}/{DESIGNER}"
RECORDER_NODE = f"{NS}/{RECORDER}"

JOINT_STATES = f"{NS}/joint_states"
HEAD_VELOCITY = f"{NS}/head_velocity"
TORQUE_COMMAND = f"{NS}/torque_command"
CLOCK = "/clock"
DESIGN = f"{DESIGNER_NODE}/natural_oscillation"
SIM_STATUS = f"{SIMULATOR_NODE}/status"
MARKERS = f"{SIMULATOR_NODE}/markers"
#: The simulator's last states, once at the end of a run (fliptail_sim.trail; latched, not recorded by default: a bag
#: has the streams it repeats).
SIM_TRAIL = f"{SIMULATOR_NODE}/trail"
DIAGNOSTICS = "/diagnostics"

#: The frame the head position and the markers are expressed in.
WORLD_FRAME = "world"
#: The frame that moves with the head (x along the swimming direction from the head), for the markers.
FOLLOW_FRAME = "fliptail_follow"


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as data: KEEP_LAST ``depth``, reliable or best effort, volatile or transient local."""

    depth: int
    reliable: bool = True
    transient_local: bool = False

    def profile(self) -> QoSProfile:
        """The rclpy profile."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if self.reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if self.transient_local else DurabilityPolicy.VOLATILE,
        )


#: State and command streams: RELIABLE so that lockstep never loses the message it waits for, and
#: a deep history (10 s at 200 Hz) so that a slower reader (recorder, monitor) loses nothing either:
#: with KEEP_LAST a reliable writer drops what its slowest reader has not acknowledged past the depth.
STREAM_QOS = QosSpec(depth=2000)
#: Latched descriptions (design, status): a late joiner gets the last one.
LATCHED_QOS = QosSpec(depth=1, transient_local=True)
#: Visualisation: a viewer that falls behind skips frames.
MARKER_QOS = QosSpec(depth=10)
#: /diagnostics as diagnostic_updater publishes it (reliable, volatile, a short history).
DIAGNOSTICS_QOS = QosSpec(depth=10)
#: /clock as the ROS 2 client libraries publish and read it (rclcpp's ClockQoS, rclpy's TimeSource): best effort,
#: keep last 1. A reader that misses a tick only needs the next one.
CLOCK_QOS = QosSpec(depth=1, reliable=False)


@dataclass(frozen=True)
class TopicSpec:
    """A topic of the stack: its message type (``pkg/msg/Name``) and the QoS its publisher offers."""

    name: str
    msgtype: str
    qos: QosSpec

    @property
    def latched(self) -> bool:
        """This QoS with transient-local durability (a late reader gets the last message)."""
        return self.qos.transient_local


#: Every topic the stack publishes, as the recorder records them by default.
STACK_TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(JOINT_STATES, "sensor_msgs/msg/JointState", STREAM_QOS),
    TopicSpec(HEAD_VELOCITY, "geometry_msgs/msg/TwistStamped", STREAM_QOS),
    TopicSpec(TORQUE_COMMAND, "sensor_msgs/msg/JointState", STREAM_QOS),
    TopicSpec(DESIGN, "diagnostic_msgs/msg/DiagnosticStatus", LATCHED_QOS),
    TopicSpec(SIM_STATUS, "diagnostic_msgs/msg/DiagnosticStatus", LATCHED_QOS),
    TopicSpec(MARKERS, "visualization_msgs/msg/MarkerArray", MARKER_QOS),
    TopicSpec(CLOCK, "rosgraph_msgs/msg/Clock", CLOCK_QOS),
    TopicSpec(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS),
)
TOPICS_BY_NAME: dict[str, TopicSpec] = {t.name: t for t in STACK_TOPICS}


def joint_names(n: int) -> list[str]:
    """joint_1 .. joint_n (joint 1 at the head)."""
    return [f"joint_{i + 1}" for i in range(n)]


class Stamp(Protocol):
    """A builtin_interfaces/Time of rclpy or of rosbags."""
    sec: int
    nanosec: int


def ns_from_stamp(t: Stamp) -> int:
    """Nanoseconds of a builtin_interfaces/Time (rclpy or rosbags message)."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def seconds(ns: int) -> float:
    """Sim time in seconds of a time in nanoseconds: the one conversion every node and the offline loop use,
    so that a time computed from a stamp and from a step count is the same float."""
    return ns * 1e-9


def seconds_from_stamp(t: Stamp) -> float:
    """Sim time in seconds of a builtin_interfaces/Time."""
    return seconds(ns_from_stamp(t))


def sec_nanosec(ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a time in nanoseconds."""
    return ns // 1_000_000_000, ns % 1_000_000_000


class KeyValueLike(Protocol):
    """A diagnostic_msgs/KeyValue of rclpy or of rosbags."""
    key: str
    value: str


def encode_value(value: object) -> str:
    """JSON text of a status value; NaN and infinity as the JSON strings "NaN", "Infinity"."""
    return json.dumps(_json_safe(value), allow_nan=False)


def _json_safe(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return _json_safe(value.item())
    return value


_SPECIAL = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def decode_value(text: str) -> Any:
    """The value of a status entry: JSON (with "NaN"/"Infinity" back to floats); plain text as is."""
    try:
        value = json.loads(text)
    except ValueError:
        return text
    return _SPECIAL.get(value, value) if isinstance(value, str) else value


def encode_values(values: Mapping[str, object]) -> list[tuple[str, str]]:
    """(key, JSON text) pairs for a DiagnosticStatus's ``values``."""
    return [(str(k), encode_value(v)) for k, v in values.items()]


def decode_values(values: Iterable[KeyValueLike]) -> dict[str, Any]:
    """A DiagnosticStatus's ``values`` (rclpy or rosbags message) as a dict (without its signature)."""
    return {kv.key: decode_value(kv.value) for kv in values if kv.key != STATUS_SIGNATURE}


# ---------------------------------------------------------------------------- command signatures

#: The environment variable that carries a run's command key (hex); ``fliptail up`` draws one per run.
COMMAND_KEY_ENV = "FLIPTAIL_COMMAND_KEY"
SIGNATURE_PREFIX = "hmac-sha256:"
#: Hex digits of the HMAC a command's signature keeps (16 bytes).
SIGNATURE_DIGITS = 32
#: Characters of a command's signature (the prefix and its hex digits).
SIGNATURE_LENGTH = len(SIGNATURE_PREFIX) + SIGNATURE_DIGITS


def command_key(environ: Mapping[str, str]) -> bytes | None:
    """The run's command key from the environment, or None when commands are not signed."""
    raw = environ.get(COMMAND_KEY_ENV, "").strip()
    if not raw:
        return None
    try:
        key = bytes.fromhex(raw)
    except ValueError:
        raise ValueError(f"{COMMAND_KEY_ENV} must be hexadecimal, got {len(raw)} characters that are not") from None
    if len(key) < 16:
        raise ValueError(f"{COMMAND_KEY_ENV} must hold at least 16 bytes (32 hex digits), got {len(key)}")
    return key


def sign_command(key: bytes, stamp_ns: int, effort: Iterable[float]) -> str:
    """The signature a command carries in its ``header.frame_id``: HMAC-SHA256 of its stamp and efforts (16 bytes, hex).

    A command is a JointState whose frame is otherwise meaningless; the signature lets the simulator apply only the
    controller's commands where DDS cannot say who published a message (rclpy's message info on Jazzy carries no
    publisher id). On a full ROS install DDS security (SROS2 access control) does the same job at the transport.
    """
    values = list(effort)
    payload = struct.pack(f"<q{len(values)}d", stamp_ns, *values)
    return SIGNATURE_PREFIX + hmac.new(key, payload, hashlib.sha256).hexdigest()[:SIGNATURE_DIGITS]


def signature_ok(key: bytes, stamp_ns: int, effort: Iterable[float], frame_id: str) -> bool:
    """Whether ``frame_id`` is the command's signature with ``key``."""
    return hmac.compare_digest(sign_command(key, stamp_ns, effort), frame_id)


# ---------------------------------------------------------------------------- status signatures

#: The key of the value that signs a DiagnosticStatus of the graph (its last value).
STATUS_SIGNATURE = "signature"


def sign_status(key: bytes, name: str, message: str, pairs: Iterable[tuple[str, str]]) -> str:
    """HMAC-SHA256 (16 bytes, hex) of a DiagnosticStatus's name, message and (key, value) pairs, in order.

    The nodes of a run sign what they publish about themselves (the simulator's ``~/status``, the designer's
    ``~/natural_oscillation``, every ``/diagnostics`` entry) with the run's key, so that ``fliptail status`` reports
    only what the graph's own nodes published: DDS cannot say who published a message.
    """
    h = hmac.new(key, digestmod=hashlib.sha256)
    for part in (name, message, *(f"{k}\x1f{v}" for k, v in pairs)):
        h.update(part.encode("utf-8", "surrogatepass") + b"\x1e")
    return SIGNATURE_PREFIX + h.hexdigest()[:SIGNATURE_DIGITS]


def signed_pairs(key: bytes | None, name: str, message: str, pairs: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """``pairs`` with their signature appended (unchanged without a key)."""
    return pairs if key is None else [*pairs, (STATUS_SIGNATURE, sign_status(key, name, message, pairs))]


def status_signed(key: bytes, status: Any) -> bool:
    """Whether a DiagnosticStatus carries a valid signature of ``key`` as its last value."""
    values = list(status.values)
    if not values or values[-1].key != STATUS_SIGNATURE:
        return False
    expected = sign_status(key, status.name, status.message, [(kv.key, kv.value) for kv in values[:-1]])
    return hmac.compare_digest(expected, values[-1].value)


def run_key_path(domain: int, environ: Mapping[str, str] | None = None) -> Path:
    """Where ``fliptail up`` leaves its run's key for the clients of the same user (mode 0600 in a 0700 folder)."""
    env = os.environ if environ is None else environ
    base = env.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()
    return Path(base) / f"fliptail-{os.getuid()}" / f"domain-{int(domain)}.key"


def write_run_key(domain: int, key_hex: str) -> Path:
    """Leave the run's key where :func:`read_run_key` finds it; returns the file."""
    path = run_key_path(domain)
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(path.parent, 0o700)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(f"{os.getpid()} {key_hex}\n")  # the pid: a file left by a run that was killed is not taken
    return path


def read_run_key(domain: int, environ: Mapping[str, str] | None = None) -> bytes | None:
    """The key of the run on ``domain``: the environment's (:data:`COMMAND_KEY_ENV`), else the one ``up`` left; None
    when neither is there (or the file is not this user's alone)."""
    env = os.environ if environ is None else environ
    key = command_key(env)
    if key is not None:
        return key
    path = run_key_path(domain, env)
    try:
        st = path.stat()
        if st.st_uid != os.getuid() or st.st_mode & 0o077:
            return None
        pid, key_hex = path.read_text().split()
        os.kill(int(pid), 0)  # the run that left it is still there
        return command_key({COMMAND_KEY_ENV: key_hex})
    except (OSError, ValueError):
        return None


def remove_run_key(domain: int, key_hex: str) -> None:
    """Remove the key file ``up`` left, if it still holds this run's key."""
    path = run_key_path(domain)
    try:
        if path.read_text().split()[-1:] == [key_hex]:
            path.unlink()
    except OSError:
        pass
