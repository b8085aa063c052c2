"""The simulator's stepping protocol as a plain object: lockstep and realtime, with no ROS.

The simulator node only turns messages into calls of a :class:`Stepper` and its ``publish``
callback into messages; unit tests drive the same object with synthetic commands and a fake clock.

Protocol
--------
lockstep : publish the state at t_k, wait for the command stamped t_k, advance one control period
    with it (zero-order hold). Deterministic for a given initial state. A state unanswered for
    0.2 s is published again (it may have preceded its reader's discovery). If no answer comes
    within ``lockstep_command_timeout`` wall seconds (a dead controller: a live one on a loaded machine can stall
    for most of a second, and a step taken without its answer would part the run from the offline loop), the plant
    runs on with zero torque at real-time pace until answers return. At ``hold_at`` (sim time) it pauses before
    publishing that state until
    the hold is moved on, or until ``hold_timeout`` wall seconds pass (then it goes on, with a warning).
realtime : advance on a wall-clock tick. A tick without the answer to the previous state is counted
    ``missing`` and holds the last command; an answer arriving after its tick is counted ``late``
    (and dropped); after ``command_timeout`` simulated seconds without a command, zero torque. The
    plant keeps pace with the wall clock as a real body does: a tick that comes more than a period
    late (a busy executor, a skipped timer period) also advances the periods it missed, with the
    command held and their states never published (``skipped``, counted ``missing`` as well). As
    in lockstep, t = 0 waits for the controller: the first state goes out again every 0.2 s until
    it is answered, and the first tick after its answer takes the first step.

Every command is checked before it can reach the plant (length, joint names, finite values, the
sender), saturated at ``torque_limit``, and every new state is checked against the
:class:`Envelope`: a non-finite value or one outside it ends the run safely (zero torque, the last
good state held, :attr:`Stepper.failure` says what diverged and when).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Literal

import numpy as np

from fliptail_sim.envelope import TORQUE_LIMIT, Envelope
from fliptail_sim.latency import LatencyHistogram
from fliptail_sim.plant import Plant
from fliptail_sim.state import position, speed
from fliptail_sim.validation import FloatArray

__all__ = ["MODES", "TORQUE_LIMIT", "Envelope", "Mode", "Stepper", "SteppingConfig", "Verdict", "saturated"]

Mode = Literal["lockstep", "realtime"]
MODES: tuple[Mode, ...] = ("lockstep", "realtime")

#: Wall seconds a lockstep state waits unanswered before it is published again.
RESEND_AFTER = 0.2
#: Lockstep: wall seconds without an answer before the plant runs on with zero torque (the simulator's
#: ``lockstep_command_timeout``). A fresh-clone CI run with two graphs on two cores saw a live controller answer
#: more than 0.5 s late, and the one step taken with zero torque parted the recorded run from the offline loop.
LOCKSTEP_COMMAND_TIMEOUT = 2.0


def saturated(tau: FloatArray, limit: float) -> FloatArray:
    """τ clipped to ±``limit`` (the simulator's ``torque_limit``), or ``tau`` itself when no entry exceeds it: what the
    simulator applies, and the offline loops that stand for it (compiled: :func:`fliptail_sim.kernels.saturate`)."""
    if max(map(abs, tau)) > limit:
        return np.clip(tau, -limit, limit)
    return tau


@dataclass(frozen=True)
class SteppingConfig:
    """How the simulator steps (see the module docstring)."""

    mode: Mode
    period_ns: int
    plant_step: float
    names: tuple[str, ...]
    duration: float = 0.0  # simulated s; 0 = until stopped
    command_timeout: float = 0.5  # realtime: sim s the last command is held before zero torque
    lockstep_command_timeout: float = LOCKSTEP_COMMAND_TIMEOUT  # lockstep: wall s without an answer before zero torque
    torque_limit: float = TORQUE_LIMIT  # N·m per joint
    hold_timeout: float = 60.0  # wall s a hold may last
    envelope: Envelope = field(default_factory=Envelope)

    @property
    def period(self) -> float:
        """The control period, s."""
        return self.period_ns * 1e-9

    @property
    def n(self) -> int:
        """Joints per chain."""
        return len(self.names)


class Verdict(str, Enum):
    """What became of a command."""

    APPLIED = "applied"  # lockstep: the plant advanced with it
    QUEUED = "queued"  # realtime: it will be applied at the next tick
    STALE = "stale"  # an answer to an earlier state (a re-sent state answered twice), dropped
    LATE = "late"  # realtime: the answer to the previous state came after its tick, dropped
    REJECTED = "rejected"  # malformed: it does not reach the plant
    FOREIGN = "foreign"  # not from the controller: it does not reach the plant
    IGNORED = "ignored"  # the run is over


COUNTERS: tuple[str, ...] = ("steps", "commands", "rejected", "foreign", "stale", "late", "missing", "skipped", "saturated",
                             "timeouts", "hold_timeouts")
#: Realtime: the share of the control rate a run must keep (sim time over wall time from t = 0, :meth:`Stepper.rate_fraction`).
PACE_MIN = 0.995
#: Realtime: wall seconds of stepping before the pace is judged (the first ticks set the grid).
PACE_AFTER = 1.0
#: Realtime: the most periods one tick catches up (the rest at the next ticks), so the executor stays responsive.
CATCH_UP_MAX = 200


class Stepper:
    """The protocol's state and transitions.

    Parameters
    ----------
    plant : the body, advanced with :meth:`Plant.advance` over one control period per step.
    state : the initial state (θ, θ', v, x_o).
    config : see :class:`SteppingConfig`.
    publish : called with the stamp (ns) whenever the state at that stamp must go out.
    clock, cpu_clock : wall and CPU time in seconds (injected for tests).
    """

    def __init__(self, plant: Plant, state: FloatArray, config: SteppingConfig, publish: Callable[[int], None],
                 clock: Callable[[], float] = time.monotonic, cpu_clock: Callable[[], float] = time.process_time,
                 average_window: float = 10.0) -> None:
        if plant.n != config.n:
            raise ValueError(f"the plant has {plant.n} joints, the configuration names {config.n}")
        self.plant = plant
        self.config = config
        self.state = np.asarray(state, dtype=float).copy()
        self.publish = publish
        self.clock = clock
        self.cpu_clock = cpu_clock
        self.n = config.n
        self.k = 0  # step counter: sim time = k · period
        self.tau: FloatArray = np.zeros(self.n)
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.hold_at = 0.0
        self.held = False
        self.started = False
        self.done = False
        self.failure: str | None = None
        self.timed_out = False
        self.timeout_began = 0.0
        self.resumed: tuple[float, float] | None = None  # set when commands return after a timeout
        self.last_valid_cmd: tuple[int, FloatArray] | None = None  # (stamp ns, τ)
        self.pending_cmd: FloatArray | None = None  # realtime: the answer to the current state
        self.latency = LatencyHistogram()  # wall s from a state's first publication to its first answer, the whole run
        self.sent_wall: dict[int, float] = {}
        self.last_answered_ns = -1
        self.wait_start = clock()
        self.last_send = 0.0
        self.hold_start = 0.0
        self.first_step_wall = self.last_step_wall = self.first_step_cpu = 0.0
        self.average_window = average_window
        self.track: deque[tuple[float, float]] = deque(maxlen=self._track_length())
        self._zero = np.zeros(self.n)

    # ------------------------------------------------------------------ time
    @property
    def stamp_ns(self) -> int:
        """The stamp of the current state, ns."""
        return self.k * self.config.period_ns

    @property
    def t(self) -> float:
        """The current sim time, s."""
        return self.k * self.config.period

    def set_average_window(self, seconds: float) -> None:
        """The window (sim s) behind :meth:`average_speed`, rounded to whole control periods."""
        self.average_window = float(seconds)
        self.track = deque(self.track, maxlen=self._track_length())

    def _track_length(self) -> int:
        return max(2, round(self.average_window / self.config.period) + 1)

    def average_speed(self) -> tuple[float, float]:
        """(x_o displacement over the window / its length, the window's length in s); NaN before two samples."""
        if len(self.track) < 2:
            return math.nan, 0.0
        (t0, x0), (t1, x1) = self.track[0], self.track[-1]
        return ((x1 - x0) / (t1 - t0), t1 - t0) if t1 > t0 else (math.nan, 0.0)

    # ------------------------------------------------------------------ start and holds
    def start(self) -> None:
        """Publish the first state (the node calls it once every reader is matched)."""
        if self.started:
            return
        self.started = True
        self.wait_start = self.clock()
        self._send()

    def hold_reached(self) -> bool:
        """Whether the lockstep run is at its hold time."""
        return self.config.mode == "lockstep" and self.hold_at > 0.0 and self.t >= self.hold_at - 1e-12

    def set_hold_at(self, t: float) -> None:
        """Move the lockstep hold (sim s, 0 = none); a hold that no longer applies goes on at once."""
        self.hold_at = float(t)
        if self.held and not self.hold_reached():
            self._release()

    def _release(self) -> None:
        self.held = False
        self.wait_start = self.clock()
        self._send()  # the state at the hold time goes out now

    # ------------------------------------------------------------------ commands
    def check_command(self, effort: Sequence[float], names: Sequence[str]) -> str | None:
        """Why a command may not reach the plant (None if it may)."""
        if len(effort) != self.n:
            return f"effort has {len(effort)} entries, the body has {self.n} joints"
        if names and list(names) != list(self.config.names):
            return f"joint names {list(names)} do not match {list(self.config.names)}"
        if not all(map(math.isfinite, effort)):  # on the message's own array: no numpy array for a few floats
            return "effort contains NaN or infinity"
        return None

    def on_command(self, stamp_ns: int, effort: Sequence[float], names: Sequence[str] = (), trusted: bool = True) -> tuple[Verdict, str]:
        """Take one command; returns what became of it and, for a refusal, why."""
        if self.done:
            return Verdict.IGNORED, "the run is over"
        if not trusted:
            self.counts["foreign"] += 1
            return Verdict.FOREIGN, "not signed by the controller"
        reason = self.check_command(effort, names)
        if reason is not None:
            self.counts["rejected"] += 1
            return Verdict.REJECTED, reason
        sent = self.sent_wall.get(stamp_ns)
        if sent is not None and stamp_ns > self.last_answered_ns:
            self.latency.add(self.clock() - sent)  # every first answer, on time or not
            self.last_answered_ns = stamp_ns
        if stamp_ns != self.stamp_ns or self.held:
            # an answer to an earlier state: a repeat (lockstep re-send) or too late (realtime)
            late = self.config.mode == "realtime" and stamp_ns == self.stamp_ns - self.config.period_ns
            self.counts["late" if late else "stale"] += 1
            if self.timed_out and self.config.mode == "lockstep" and not self.held:
                # a controller is back, but its answer came after the fall-back had run on: wait for its answer to the
                # state now out (one timeout) instead of running on, or a controller slower than the watchdog's period
                # would chase the zero-torque run for ever
                self.wait_start = self.clock()
            return (Verdict.LATE, "came after its tick") if late else (Verdict.STALE, "answers an earlier state")
        tau = np.asarray(effort, dtype=float)
        self.counts["commands"] += 1
        self.last_valid_cmd = (stamp_ns, tau)
        if self.timed_out:
            self.resumed = (self.t, self.clock() - self.timeout_began)  # sim time it resumed, wall s of zero torque
        self.timed_out = False
        if self.config.mode == "lockstep":
            self._advance(tau)
            return Verdict.APPLIED, ""
        self.pending_cmd = tau
        return Verdict.QUEUED, ""

    def saturate(self, tau: FloatArray) -> FloatArray:
        """τ clipped to ±torque_limit (counted when it was): :func:`saturated`."""
        out = saturated(tau, self.config.torque_limit)
        if out is not tau:
            self.counts["saturated"] += 1
        return out

    # ------------------------------------------------------------------ stepping
    def _advance(self, tau: FloatArray, send: bool = True) -> None:
        cfg = self.config
        tau = self.saturate(tau)
        with np.errstate(all="ignore"):
            new = self.plant.advance(self.state, tau, cfg.period, cfg.plant_step)
        why = None if cfg.envelope.inside(new, self.n) else cfg.envelope.violation(new, self.n)
        if why is not None:
            self.fail(f"at t = {self.t + cfg.period:.4f} s {why}; the run is stopped with zero torque and the state at "
                      f"t = {self.t:.4f} s held")
            return
        self.tau = tau
        self.state = new
        self.k += 1
        self.counts["steps"] += 1
        now = self.clock()
        if self.counts["steps"] == 1:
            self.first_step_wall = now
            self.first_step_cpu = self.cpu_clock()
        self.last_step_wall = now
        if cfg.duration > 0 and self.t >= cfg.duration - 1e-12:
            self._send()
            self.done = True
            return
        if self.hold_reached():
            self.held = True  # the state at this time is published when the hold moves on
            self.hold_start = now
            return
        if send:
            self._send()
        self.wait_start = now

    def fail(self, reason: str) -> None:
        """End the run safely: zero torque, state held, ``failure`` set."""
        self.failure = reason
        self.tau = self._zero.copy()
        self.done = True

    def _send(self) -> None:
        ns = self.stamp_ns
        now = self.clock()
        self.track.append((ns * 1e-9, float(position(self.state, self.n))))
        if ns not in self.sent_wall:
            self.sent_wall[ns] = now
            if len(self.sent_wall) > 2000:
                for key in sorted(self.sent_wall)[:1000]:
                    del self.sent_wall[key]
        self.publish(ns)
        self.last_send = now

    def watchdog(self) -> str | None:
        """Lockstep housekeeping (call it every few tens of ms): hold expiry, command timeout, re-send.

        Returns a line worth logging when something changed (a timeout began, a hold expired).
        """
        if self.done or not self.started:
            return None
        now = self.clock()
        if self.held:
            if now - self.hold_start > self.config.hold_timeout:
                self.counts["hold_timeouts"] += 1
                self.hold_at = 0.0
                self._release()
                return (f"the hold at t = {self.t:.3f} s lasted {self.config.hold_timeout:g} s of wall time "
                        "(hold_timeout): going on")
            return None
        waited = now - self.wait_start
        # Before the first answer the plant has not started: wait (re-sending) without a timeout.
        timeout = self.config.lockstep_command_timeout
        if self.last_valid_cmd is not None and waited > timeout:
            line = None
            if not self.timed_out:
                self.timed_out = True
                self.timeout_began = now
                self.counts["timeouts"] += 1
                line = f"no torque command for {waited:.2f} s: applying zero torque until commands return"
            # run on with zero torque at real-time pace (one period per period of wall time)
            steps = max(1, int((now - self.last_send) / self.config.period))
            for _ in range(min(steps, 20)):
                self.counts["missing"] += 1
                self._advance(self._zero)
                if self.done or self.held:
                    break
            self.wait_start = now - timeout - 1e-3  # stay in fall-back until an answer arrives
            return line
        if now - self.last_send > RESEND_AFTER:
            self._send()  # re-send: a state may precede discovery of its reader
        return None

    def tick(self, due: int | None = None) -> str | None:
        """Realtime: a control period has passed; returns a line worth logging (a timeout began).

        ``due`` is the step this tick is for: its index on the timer's grid, counted from the tick that published
        the first state (None: the next step). A tick for a step already reached (a second callback for one timer
        period) does nothing. A tick for a later step than the next (the executor was busy past one or more timer
        periods) advances to it: the first period with the answer (or the command held), the rest with it held and
        their states never published (``skipped``, and ``missing`` as well). So the plant keeps pace with the wall
        clock as a real body does.
        """
        if self.done:
            return None
        if not self.started:
            self.start()
            return None
        if self.k == 0 and self.pending_cmd is None and self.last_valid_cmd is None:
            # the loop is not closed yet (the controller's reader may match after the first state): t = 0 waits for
            # the first answer, the state going out again as in lockstep
            if self.clock() - self.last_send > RESEND_AFTER:
                self._send()
            return None
        steps = 1 if due is None else min(due - self.k, CATCH_UP_MAX)
        if steps <= 0:
            return None
        line = None
        if self.pending_cmd is not None:
            tau = self.pending_cmd
        else:
            # no answer to the state published one period ago: hold the last command until the timeout
            self.counts["missing"] += 1
            last = self.last_valid_cmd
            if last is not None and (self.stamp_ns - last[0]) * 1e-9 <= self.config.command_timeout:
                tau = last[1]
            else:
                if not self.timed_out and last is not None:
                    self.timed_out = True
                    self.timeout_began = self.clock()
                    self.counts["timeouts"] += 1
                    line = f"no torque command for {self.config.command_timeout:g} s: applying zero torque"
                tau = self._zero
        self.pending_cmd = None
        self.counts["missing"] += steps - 1
        self.counts["skipped"] += steps - 1
        for i in range(steps):
            self._advance(tau, send=i == steps - 1)
            if self.done:
                break
        return line

    # ------------------------------------------------------------------ reporting
    def steps_per_second(self) -> float:
        """Steps per wall second since the first step."""
        steps = self.counts["steps"]
        dt = self.last_step_wall - self.first_step_wall
        return (steps - 1) / dt if steps > 1 and dt > 0 else math.nan

    def cpu_per_step_us(self) -> float:
        """CPU time of this process per step since the first, µs."""
        steps = self.counts["steps"]
        return 1e6 * (self.cpu_clock() - self.first_step_cpu) / (steps - 1) if steps > 1 else math.nan

    def rate_fraction(self) -> float:
        """Simulated time over wall time, from one period before the first step (t = 0: the first state answered) to
        the last step (1 = on pace with the wall clock; NaN before a step)."""
        wall = self.last_step_wall - self.first_step_wall + self.config.period
        return self.t / wall if self.counts["steps"] and wall > 0 else math.nan

    def missing_share(self) -> float:
        """The share of steps taken without the answer to their state (``missing`` / ``steps``; 0 before any)."""
        return self.counts["missing"] / self.counts["steps"] if self.counts["steps"] else 0.0

    def realtime_shortfalls(self, missing_limit: float) -> list[str]:
        """Realtime: what the run fell short of, as lines: behind the wall clock (below :data:`PACE_MIN` of the rate
        after :data:`PACE_AFTER` s), or more than ``missing_limit`` of its steps without a command. Empty when it
        kept up, and always in lockstep (which has no rate to keep)."""
        if self.config.mode != "realtime" or self.counts["steps"] < 2:
            return []
        notes = []
        frac = self.rate_fraction()
        if self.last_step_wall - self.first_step_wall >= PACE_AFTER and frac < PACE_MIN:
            notes.append(f"behind the wall clock: {100 * frac:.1f} % of the {1 / self.config.period:g} Hz rate "
                         f"(at least {100 * PACE_MIN:g} % is kept)")
        share = self.missing_share()
        if share > missing_limit:
            notes.append(f"{100 * share:.2f} % of the steps without a command (more than the limit "
                         f"{100 * missing_limit:g} %; {self.counts['skipped']} of them skipped to keep pace)")
        return notes

    def status_values(self) -> dict[str, object]:
        """Counters, speeds and loop statistics (SI units; latencies in ms)."""
        p50, p99 = (1e3 * self.latency.percentile(q) for q in (50, 99))
        avg, window = self.average_speed()
        n = self.n
        vals: dict[str, object] = dict(self.counts)
        vals.update(
            average_speed=avg,
            average_window=window,
            mode=self.config.mode,
            steps_per_second=round(self.steps_per_second(), 2),
            rate_fraction=round(self.rate_fraction(), 5),
            missing_share=round(self.missing_share(), 6),
            cpu_per_step_us=round(self.cpu_per_step_us(), 1),
            sim_time=round(self.t, 9),
            speed=float(speed(self.state, n)),
            head_position=float(position(self.state, n)),
            latency_p50_ms=p50,
            latency_p99_ms=p99,
            fallback=self.timed_out,
            held=self.held,
            hold_at=self.hold_at,
            held_for=round(self.clock() - self.hold_start, 3) if self.held else 0.0,
            done=self.done,
            failure=self.failure or "",
        )
        return vals
