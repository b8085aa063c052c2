"""Analysis of a recorded run: any rosbag2 bag (MCAP or sqlite3) with the stack's topics.

Per segment between target changes (the designer's latched ``natural_oscillation`` messages):
average speed against the target, speed ripple, oscillation frequency, each joint's amplitude
and phase against the designed natural oscillation, time to settle within 1 %, torque RMS and
peak, the states no command answered, and the loop latency as the simulator measures it (wall
clock, from its ``~/status`` in the bag).

The bag's own times do not measure the latency. A recorder on /clock stamps a message with the sim time of the last
/clock it has read when its callback runs: that time moves in steps of the simulator's ``clock_period`` (20 ms), and
the recorder drains its subscriptions in turns, so a command can be written tens of callbacks after its state. In
lockstep, where several ms of sim time pass per ms of wall time, that showed as a command "420 ms behind its state" in
bag time, which the loop cannot be (each state waits for its command). What the bag does tell exactly is whether every
state was answered: a command carries its state's stamp.
"""

from __future__ import annotations

import math
import struct
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fliptail_control.analysis.steady_state import (
    dominant_frequency,
    fit_harmonic,
    profile_errors,
    settle_time,
    whole_cycle_mean,
    window_mean,
)
from fliptail_control.runs.errors import BagError
from fliptail_sim import wire
from fliptail_sim.validation import FliptailError

JOINT_STATES, HEAD_VELOCITY, TORQUE_COMMAND, DESIGN, STATUS = (wire.JOINT_STATES, wire.HEAD_VELOCITY, wire.TORQUE_COMMAND,
                                                                 wire.DESIGN, wire.SIM_STATUS)


def _stamp(h: Any) -> float:
    return wire.seconds_from_stamp(h.stamp)


@dataclass
class RunData:
    """The signals of a run, on the sim-time axis of the state stamps."""

    t: np.ndarray  # state stamps, s
    theta: np.ndarray  # (k, n) rad
    dtheta: np.ndarray
    tau: np.ndarray  # applied torque, N·m
    tv: np.ndarray  # head-velocity stamps
    v: np.ndarray  # m/s
    cmd_stamp: np.ndarray  # stamps of the commands (= the answered state's)
    designs: list[tuple[float, dict]] = field(default_factory=list)  # (sim time it took effect, design summary)
    status: list[tuple[float, dict]] = field(default_factory=list)  # (sim time, simulator status)
    names: list[str] = field(default_factory=list)

    def speed_loop(self) -> np.ndarray:
        """(sim time, target, v_cmd, measured) of every design message the speed loop sent; empty without the loop."""
        rows = [(t, d["target_speed"], d.get("v_cmd", d.get("v_o")), (d.get("speed_loop") or {}).get("measured_speed", math.nan))
                for t, d in self.designs if (d.get("speed_loop") or {}).get("enabled")]
        return np.array(rows, dtype=float) if rows else np.zeros((0, 4))

    @property
    def n(self) -> int:
        """Joints per chain."""
        return int(self.theta.shape[1]) if self.theta.ndim == 2 else 0


#: The message type each topic of the stack must have in a bag.
EXPECTED_TYPES = {t.name: t.msgtype for t in wire.STACK_TOPICS}


def load_run(bag: Path | str) -> RunData:
    """Read a bag with rosbags (no ROS needed); messages are deserialized with the Jazzy typestore.

    Raises BagError (one line: what the directory is not, or what it lacks) for a path that is not a
    readable rosbag2 bag of the stack: missing, not a bag, truncated or garbled storage or metadata, a
    listed split that is missing, a topic of the stack recorded with another type, no states.
    """
    from rosbags.highlevel.anyreader import AnyReaderError
    from rosbags.rosbag2.errors import ReaderError
    from rosbags.serde.errors import SerdeError
    from rosbags.typesys.base import TypesysError

    path = Path(bag)
    if not path.exists():
        raise BagError(f"no bag at {path}")
    if not path.is_dir():
        raise BagError(f"{path} is not a rosbag2 bag (a bag is a directory with metadata.yaml)")
    try:
        return _load_run(path)
    except (AnyReaderError, ReaderError, SerdeError, TypesysError, OSError, UnicodeDecodeError, KeyError, IndexError,
            ValueError, OverflowError, struct.error, EOFError, MemoryError) as exc:  # what garbled bytes make a reader raise
        if isinstance(exc, BagError):
            raise
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise BagError(f"{path} is not a readable rosbag2 bag: {text[:300]}") from exc


def _load_run(bag: Path) -> RunData:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    t: list[float] = []
    th: list[np.ndarray] = []
    dth: list[np.ndarray] = []
    tau: list[np.ndarray] = []
    tv: list[float] = []
    v: list[float] = []
    cs: list[float] = []
    sl: list[float] = []
    designs: list[tuple[float, dict[str, Any]]] = []
    status: list[tuple[float, dict[str, Any]]] = []
    names: list[str] = []
    with AnyReader([Path(bag)], default_typestore=ts) as reader:
        conns = [c for c in reader.connections if c.topic in (JOINT_STATES, HEAD_VELOCITY, TORQUE_COMMAND, DESIGN, STATUS)]
        if not any(c.topic == JOINT_STATES for c in conns):
            raise BagError(f"{bag} has no {JOINT_STATES} topic: not a fliptail run")
        for c in conns:
            if c.msgtype != EXPECTED_TYPES[c.topic]:
                raise BagError(f"{bag} records {c.topic} as {c.msgtype}, not {EXPECTED_TYPES[c.topic]}: not a fliptail run")
        for conn, logtime, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == JOINT_STATES:
                t.append(_stamp(msg.header))
                sl.append(logtime * 1e-9)
                th.append(np.asarray(msg.position, dtype=np.float64))
                dth.append(np.asarray(msg.velocity, dtype=np.float64))
                tau.append(np.asarray(msg.effort, dtype=np.float64))
                if not names:
                    names = list(msg.name)
            elif conn.topic == HEAD_VELOCITY:
                tv.append(_stamp(msg.header))
                v.append(msg.twist.linear.x)
            elif conn.topic == TORQUE_COMMAND:
                cs.append(_stamp(msg.header))
            elif conn.topic == DESIGN:
                designs.append((logtime * 1e-9, wire.decode_values(msg.values)))
            else:
                status.append((logtime * 1e-9, wire.decode_values(msg.values)))
    if not t:
        raise BagError(f"{bag} holds no {JOINT_STATES} message")
    # The descriptions carry no stamp: each took effect at the sim time of the first state recorded after it (by the
    # bag's own log times, whatever clock they are on: sim time as fliptail records, or wall time as ros2 bag does).
    by_log = np.argsort(np.asarray(sl), kind="stable")
    logs, stamps = np.asarray(sl)[by_log], np.asarray(t)[by_log]

    def sim_time(logtime: float) -> float:
        i = int(np.searchsorted(logs, logtime, side="left"))
        return float(stamps[min(i, stamps.size - 1)])

    designs = [(sim_time(lt), d) for lt, d in designs]
    status = [(sim_time(lt), s) for lt, s in status]
    # one message per stamp: lockstep re-sends a state (same stamp, same content) until it is answered
    order = np.unique(np.asarray(t), return_index=True)[1]
    vorder = np.unique(np.asarray(tv), return_index=True)[1]
    return RunData(
        t=np.asarray(t)[order], theta=np.asarray(th)[order], dtheta=np.asarray(dth)[order], tau=np.asarray(tau)[order],
        tv=np.asarray(tv)[vorder], v=np.asarray(v)[vorder], cmd_stamp=np.asarray(cs),
        designs=designs, status=status, names=names,
    )


@dataclass
class SegmentReport:
    """What one segment of a recorded run swam: speed, frequency, shape errors, latency."""
    start: float
    end: float
    target_speed: float | None
    designed_speed: float | None
    average_speed: float
    speed_ripple_pp: float  # max − min of v over the window, m/s
    speed_ripple_std: float
    frequency_hz: float
    designed_frequency_hz: float | None
    amplitudes_deg: list[float]
    phases_deg: list[float]
    amplitude_error_pct: list[float] | None
    phase_error_deg: list[float] | None
    settle_time_s: float  # after the segment start, every gait-period mean within 1 % of the final
    torque_rms: list[float]
    torque_peak: list[float]
    states: int  # joint states in the segment
    unanswered: int  # of them, those no command in the bag carries the stamp of
    latency_wall_p50_ms: float | None
    latency_wall_p99_ms: float | None
    window_s: float
    v_cmd: float | None = None  # the design speed in force at the end (the speed loop's, when it ran)
    kappa_eff: float | None = None
    alpha: float | None = None
    speed_loop: bool = False
    world_identified: dict | None = None  # the bilinear model that fits the segment's last 20 s (theory.identification)
    energy: dict | None = None  # analysis.energy.EnergyReport over the same window


def identify_segment(run: RunData, t0: float, t1: float, design: dict | None) -> dict | None:
    """The world identified from a segment's states, head velocities (matched by stamp) and applied torques: the
    effort a state carries is the torque applied over the period before it, so the torque from t_k is the effort at
    t_(k+1). None when the segment's data cannot support an estimate."""
    from fliptail_control.theory.identification import identify_samples
    from fliptail_sim.fliptail import FliptailParameters

    body = (design or {}).get("body")
    try:
        geometry = FliptailParameters.from_mapping(body) if isinstance(body, dict) else FliptailParameters(n=run.n)
    except (KeyError, TypeError, FliptailError):
        return None
    sel = np.nonzero((run.t >= t0) & (run.t <= t1))[0][:-1]  # each state with the next one's effort
    if sel.size < 50 or geometry.n != run.n:
        return None
    j = np.searchsorted(run.tv, run.t[sel])
    j = np.clip(j, 0, max(run.tv.size - 1, 0))
    keep = np.abs(run.tv[j] - run.t[sel]) < 1e-9 if run.tv.size else np.zeros(sel.size, dtype=bool)
    sel, j = sel[keep], j[keep]
    if sel.size < 50:
        return None
    e = identify_samples(geometry, run.t[sel], run.theta[sel], run.dtheta[sel], run.v[j], run.tau[sel + 1])
    return None if e is None else e.summary()


def segment_energy(run: RunData, t0: float, t1: float, design: dict | None, period: float, periods: int) -> dict | None:
    """The energy measures (:func:`fliptail_control.analysis.energy.recorded_energy`) over a segment's last whole
    periods; None when the bag cannot support them (no body, too short, states missing)."""
    from fliptail_control.analysis.energy import recorded_energy
    from fliptail_sim.fliptail import FliptailParameters

    body = (design or {}).get("body")
    sel = (run.t >= t0) & (run.t <= t1)
    selv = (run.tv >= t0) & (run.tv <= t1)
    try:
        geometry = FliptailParameters.from_mapping(body) if isinstance(body, dict) else FliptailParameters(n=run.n)
        if geometry.n != run.n:
            return None
        return recorded_energy(geometry, run.t[sel], run.theta[sel], run.tau[sel], run.tv[selv], run.v[selv], period,
                               periods).as_dict()
    except (KeyError, TypeError, FliptailError):
        return None


def moving_average(t: np.ndarray, y: np.ndarray, window: float) -> tuple[np.ndarray, np.ndarray]:
    """Trailing average of y over ``window`` seconds, at the samples whose window is covered."""
    c = np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])
    i0 = np.searchsorted(t, t - window + 1e-12)
    ok = t - t[0] >= window - 1e-9
    idx = np.nonzero(ok)[0]
    return t[idx], (c[idx] - c[i0[idx]]) / (t[idx] - t[i0[idx]])


def _segments(run: RunData) -> list[tuple[float, float, dict | None]]:
    """(start, end, the design in force at the end) of every stretch between target changes.

    A design message that keeps the target (a speed loop redesign) stays in its segment.
    """
    end = float(run.t[-1])
    ds = sorted(run.designs, key=lambda d: d[0])
    if not ds:
        return [(float(run.t[0]), end, None)]
    starts: list[tuple[float, dict]] = []
    for t0, d in ds:
        if starts and d.get("target_speed") == starts[-1][1].get("target_speed"):
            starts[-1] = (starts[-1][0], d)  # the same target: the segment goes on, with the newer design in force
        else:
            starts.append((t0, d))
    out: list[tuple[float, float, dict | None]] = []
    for i, (t0, d) in enumerate(starts):
        t1 = starts[i + 1][0] if i + 1 < len(starts) else end
        t0 = max(t0, float(run.t[0]))
        if t1 > t0:
            out.append((t0, t1, d))
    return out


def _number(d: dict | None, *keys: str) -> float | None:
    """The first of ``keys`` the design message holds, as a number (a bag of another version may lack it)."""
    for k in keys:
        if d and isinstance(d.get(k), (int, float)):
            return float(d[k])
    return None


def analyze(run: RunData, periods: int = 10) -> list[SegmentReport]:
    """Per-segment reports of a recorded run, each over the last ``periods`` whole periods of its segment."""
    reports = []
    for t0, t1, d in _segments(run):
        sel = (run.t >= t0) & (run.t <= t1)
        selv = (run.tv >= t0) & (run.tv <= t1)
        t, th, tau = run.t[sel], run.theta[sel], run.tau[sel]
        tv, v = run.tv[selv], run.v[selv]
        if t.size < 10 or tv.size < 10:
            continue
        omega0 = float(d["omega"]) if d else dominant_frequency(t, th[:, -1], 1.0)
        period = 2 * math.pi / omega0
        window = min(periods * period, t[-1] - t[0])
        w = t >= t[-1] - window
        omega = dominant_frequency(t[w], th[w, -1], omega0)  # measured on the window only (steady state)
        wv = tv >= tv[-1] - window
        avg = whole_cycle_mean(tv, v, period, window / period)  # whole ripple cycles: exact whatever the gait's period
        if math.isnan(avg):
            avg = window_mean(tv, v, float(tv[-1]), window)
        fit = fit_harmonic(t[w], th[w], omega)
        amp_err = ph_err = None
        if d:
            a, p = profile_errors(fit, np.radians(d["amplitudes_deg"]), np.radians(d["phases_deg"]))
            amp_err, ph_err = a.tolist(), p.tolist()
        # the states no command answers (a command carries its state's stamp; lockstep re-sends are one stamp)
        stamps = np.unique(np.round(run.t[(run.t >= t0) & (run.t <= t1)] * 1e9).astype(np.int64))
        answered = np.isin(stamps, np.round(run.cmd_stamp * 1e9).astype(np.int64))
        st = [s for ts_, s in run.status if t0 <= ts_ <= t1 + 1.0]
        last = st[-1] if st else {}

        def wall(key: str, last: dict = last) -> float | None:
            try:
                return float(last[key])
            except (KeyError, TypeError, ValueError):
                return None

        reports.append(SegmentReport(
            start=t0, end=t1,
            target_speed=float(d["target_speed"]) if d else None,
            designed_speed=float(d["predicted_speed"]) if d else None,
            average_speed=avg,
            speed_ripple_pp=float(np.ptp(v[wv])), speed_ripple_std=float(np.std(v[wv])),
            frequency_hz=omega / (2 * math.pi), designed_frequency_hz=omega0 / (2 * math.pi) if d else None,
            amplitudes_deg=np.degrees(fit.amplitudes).tolist(), phases_deg=np.degrees(fit.phases).tolist(),
            amplitude_error_pct=amp_err, phase_error_deg=ph_err,
            settle_time_s=settle_time(tv, v, avg, period),
            torque_rms=np.sqrt(np.mean(tau[w] ** 2, axis=0)).tolist(), torque_peak=np.max(np.abs(tau[w]), axis=0).tolist(),
            states=int(stamps.size), unanswered=int(stamps.size - np.count_nonzero(answered)),
            latency_wall_p50_ms=wall("latency_p50_ms"), latency_wall_p99_ms=wall("latency_p99_ms"),
            window_s=float(window),
            v_cmd=_number(d, "v_cmd", "v_o"), kappa_eff=_number(d, "kappa_eff"), alpha=_number(d, "alpha"),
            speed_loop=bool((d.get("speed_loop") or {}).get("enabled")) if d else False,
            world_identified=identify_segment(run, t0, t1, d),
            energy=segment_energy(run, t0, t1, d, period, periods),
        ))
    return reports


def format_reports(reports: list[SegmentReport]) -> str:
    """The segment reports as text."""
    lines = []
    for i, r in enumerate(reports):
        tgt = "—" if r.target_speed is None else f"{r.target_speed:.4f}"
        lines.append(f"segment {i + 1}: {r.start:.2f}..{r.end:.2f} s (averages over the last {r.window_s:.1f} s)")
        lines.append(f"  speed     average {r.average_speed:.4f} m/s   target {tgt} m/s   ripple {r.speed_ripple_pp:.4f} m/s p-p"
                     f" ({r.speed_ripple_std:.4f} std)   settled within 1 % after {r.settle_time_s:.1f} s")
        if r.v_cmd is not None and r.kappa_eff is not None and r.alpha is not None:
            lines.append(f"  design    v_cmd {r.v_cmd:.4f} m/s, κ_eff {r.kappa_eff:.4g}, α {r.alpha:.4f} rad"
                         + ("   (speed loop on: v_cmd is what it settled on)" if r.speed_loop else ""))
        df = "" if r.designed_frequency_hz is None else f"   designed {r.designed_frequency_hz:.4f} Hz"
        lines.append(f"  frequency {r.frequency_hz:.4f} Hz{df}")
        lines.append("  joint     " + " ".join(f"{k + 1:>8d}" for k in range(len(r.amplitudes_deg))))
        lines.append("  amp deg   " + " ".join(f"{x:8.2f}" for x in r.amplitudes_deg))
        if r.amplitude_error_pct is not None and r.phase_error_deg is not None:
            lines.append("  amp err % " + " ".join(f"{x:+8.2f}" for x in r.amplitude_error_pct))
            lines.append("  phase err " + " ".join(f"{x:+8.2f}" for x in r.phase_error_deg))
        lines.append("  τ rms mN·m" + " ".join(f"{1e3 * x:8.3f}" for x in r.torque_rms))
        lines.append("  τ peak    " + " ".join(f"{1e3 * x:8.3f}" for x in r.torque_peak))
        wall = ("not in the bag (no simulator status)" if r.latency_wall_p50_ms is None
                else f"p50 {r.latency_wall_p50_ms:.3f} ms, p99 {r.latency_wall_p99_ms:.3f} ms (the simulator's, wall clock)")
        answered = ("every state answered" if r.unanswered == 0 else f"{r.unanswered} of the states unanswered")
        lines.append(f"  commands  {answered} ({r.states} states); latency {wall}")
        if r.energy is not None:
            from fliptail_control.analysis.energy import energy_lines

            lines.extend("  " + line for line in energy_lines(r.energy, torques=False))
        w = r.world_identified
        if w is not None:
            vals, std = w["values"], w["std"]
            lines.append("  world     identified " + ", ".join(f"{k} {vals[k]:.4g} ± {std[k]:.2g}" for k in vals)
                         + f"   (fit residual {100 * w['residual']:.2g} %)")
    return "\n".join(lines)


def reports_json(reports: list[SegmentReport]) -> list[dict]:
    """The segment reports as JSON-ready dicts."""
    return [asdict(r) for r in reports]
