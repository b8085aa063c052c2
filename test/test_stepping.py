"""The stepping protocol (fliptail_sim.stepping.Stepper) driven with synthetic commands and a fake clock: no DDS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fliptail_sim.stepping import LOCKSTEP_COMMAND_TIMEOUT, RESEND_AFTER, Envelope, Stepper, SteppingConfig, Verdict

N = 2
NAMES = ("joint_1", "joint_2")
PERIOD_NS = 5_000_000  # 5 ms


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class RecordingPlant:
    """θ' += τ·duration, x_o += v·duration: what was applied can be read back exactly from ``applied``."""

    n = N

    def __init__(self, blow_up_at: int | None = None, theta_jump: float = 0.0) -> None:
        self.applied: list[np.ndarray] = []
        self.blow_up_at = blow_up_at
        self.theta_jump = theta_jump

    def derivative(self, state, tau):  # pragma: no cover - the protocol only advances
        raise NotImplementedError

    def advance(self, state, tau, duration, step):
        self.applied.append(np.array(tau, dtype=float))
        new = state.copy()
        new[N : 2 * N] += np.asarray(tau) * duration
        new[:N] += self.theta_jump
        new[2 * N + 1] += state[2 * N] * duration
        if self.blow_up_at is not None and len(self.applied) >= self.blow_up_at:
            new[1] = math.nan
        return new


def make(mode="lockstep", plant=None, **cfg):
    clock = FakeClock()
    published: list[int] = []
    plant = plant or RecordingPlant()
    config = SteppingConfig(mode=mode, period_ns=PERIOD_NS, plant_step=PERIOD_NS * 1e-9, names=NAMES, **cfg)
    state = np.array([0.0, 0.0, 0.0, 0.0, 0.2, 0.0])  # θ, θ', v = 0.2 m/s, x_o
    st = Stepper(plant, state, config, published.append, clock=clock, cpu_clock=lambda: 0.0, average_window=0.02)
    return st, plant, published, clock


def test_lockstep_answers_advance_one_period_each():
    st, plant, published, _ = make()
    st.start()
    assert published == [0]
    for k in range(3):
        verdict, _ = st.on_command(k * PERIOD_NS, [0.1 * (k + 1), -0.1], NAMES)
        assert verdict is Verdict.APPLIED
    assert published == [0, PERIOD_NS, 2 * PERIOD_NS, 3 * PERIOD_NS]
    np.testing.assert_array_equal(np.array(plant.applied), [[0.1, -0.1], [0.2, -0.1], [0.30000000000000004, -0.1]])
    assert st.counts["steps"] == st.counts["commands"] == 3
    assert st.t == pytest.approx(0.015)


def test_stale_and_duplicate_answers_do_not_advance():
    st, plant, _, _ = make()
    st.start()
    st.on_command(0, [0.0, 0.0])
    assert st.on_command(0, [0.3, 0.3])[0] is Verdict.STALE  # the same state answered twice (a re-send)
    assert st.on_command(7 * PERIOD_NS, [0.3, 0.3])[0] is Verdict.STALE  # a stamp never published
    assert len(plant.applied) == 1 and st.counts["stale"] == 2


@pytest.mark.parametrize("effort,names,why", [
    ([0.0], NAMES, "effort has 1 entries, the body has 2 joints"),
    ([0.0, math.nan], NAMES, "NaN or infinity"),
    ([math.inf, 0.0], (), "NaN or infinity"),
    ([0.0, 0.0], ("a", "b"), "joint names ['a', 'b'] do not match"),
    ([], (), "effort has 0 entries"),
])
def test_malformed_commands_never_reach_the_plant(effort, names, why):
    st, plant, published, _ = make()
    st.start()
    verdict, reason = st.on_command(0, effort, names)
    assert verdict is Verdict.REJECTED and why in reason
    assert plant.applied == [] and st.counts["rejected"] == 1 and published == [0]


def test_untrusted_commands_are_foreign_and_ignored():
    st, plant, _, _ = make()
    st.start()
    verdict, _ = st.on_command(0, [0.1, 0.1], NAMES, trusted=False)
    assert verdict is Verdict.FOREIGN and plant.applied == [] and st.counts["foreign"] == 1


def test_torques_saturate_at_the_limit():
    st, plant, _, _ = make(torque_limit=0.05)
    st.start()
    st.on_command(0, [0.2, -0.01])
    np.testing.assert_array_equal(plant.applied[0], [0.05, -0.01])
    assert st.counts["saturated"] == 1
    np.testing.assert_array_equal(st.tau, [0.05, -0.01])  # what the next state reports as applied


def test_hold_pauses_before_publishing_and_resumes_when_moved_on():
    st, _, published, _ = make()
    st.set_hold_at(2 * PERIOD_NS * 1e-9)
    st.start()
    st.on_command(0, [0.0, 0.0])
    st.on_command(PERIOD_NS, [0.0, 0.0])
    assert st.held and published == [0, PERIOD_NS]  # the state at the hold time is not out yet
    assert st.on_command(2 * PERIOD_NS, [0.0, 0.0])[0] is Verdict.STALE  # an answer to a state nobody saw
    st.set_hold_at(0.0)
    assert not st.held and published[-1] == 2 * PERIOD_NS
    assert st.on_command(2 * PERIOD_NS, [0.0, 0.0])[0] is Verdict.APPLIED


def test_a_hold_expires_after_hold_timeout():
    st, _, published, clock = make(hold_timeout=1.0)
    st.set_hold_at(PERIOD_NS * 1e-9)
    st.start()
    st.on_command(0, [0.0, 0.0])
    assert st.held
    clock.now += 0.9
    assert st.watchdog() is None and st.held
    clock.now += 0.2
    line = st.watchdog()
    assert line is not None and "hold_timeout" in line
    assert not st.held and st.hold_at == 0.0 and published[-1] == PERIOD_NS and st.counts["hold_timeouts"] == 1


def test_lockstep_timeout_runs_on_with_zero_torque_until_commands_return():
    st, plant, _, clock = make(lockstep_command_timeout=0.5)
    st.start()
    st.on_command(0, [0.1, 0.1])
    clock.now += 0.4
    assert st.watchdog() is None and not st.timed_out
    clock.now += 0.2  # 0.6 s without an answer
    line = st.watchdog()
    assert "zero torque" in line and st.timed_out and st.counts["timeouts"] == 1
    zero_steps = st.counts["missing"]
    assert zero_steps >= 1 and all(not a.any() for a in plant.applied[1:])
    assert st.on_command(st.stamp_ns, [0.2, 0.2])[0] is Verdict.APPLIED
    assert not st.timed_out
    np.testing.assert_array_equal(plant.applied[-1], [0.2, 0.2])


def test_a_controller_slower_than_the_watchdog_takes_back_a_zero_torque_run():
    # a restarted controller on a loaded machine answers each state 60 ms after it went out, the watchdog runs every
    # 50 ms: before, every answer found the fall-back one watchdog further on (stale) and the run stayed at zero torque
    st, plant, published, clock = make(lockstep_command_timeout=0.3)
    st.start()
    st.on_command(0, [0.1, 0.1])
    clock.now += 0.35
    assert "zero torque" in (st.watchdog() or "") and st.timed_out
    for _ in range(10):
        asked = published[-1]
        clock.now += 0.05
        st.watchdog()
        clock.now += 0.01
        verdict, _ = st.on_command(asked, [0.2, 0.2])
        if verdict is Verdict.APPLIED:
            break
        assert verdict is Verdict.STALE
    assert not st.timed_out and verdict is Verdict.APPLIED
    np.testing.assert_array_equal(plant.applied[-1], [0.2, 0.2])
    # a controller that answered once and then died again: the fall-back runs on after one more timeout
    clock.now += 0.31
    assert "zero torque" in (st.watchdog() or "") and st.timed_out


def test_lockstep_waits_its_own_timeout_not_the_realtime_hold():
    # command_timeout is realtime's (sim s a command is held); a lockstep plant waits lockstep_command_timeout wall s
    st, _, _, clock = make(command_timeout=0.01)
    st.start()
    st.on_command(0, [0.1, 0.1])
    clock.now += 0.6  # a live controller late on a loaded machine: still waited for
    assert st.watchdog() is None and not st.timed_out and st.counts["missing"] == 0
    assert st.config.lockstep_command_timeout == LOCKSTEP_COMMAND_TIMEOUT
    clock.now += LOCKSTEP_COMMAND_TIMEOUT
    assert "zero torque" in (st.watchdog() or "") and st.timed_out


def test_lockstep_resends_an_unanswered_state():
    st, _, published, clock = make()
    st.start()
    clock.now += RESEND_AFTER + 0.01
    st.watchdog()
    assert published == [0, 0]  # the same state again: its reader may have matched after it went out


def test_realtime_ticks_hold_the_last_command_then_zero():
    st, plant, published, _ = make(mode="realtime", command_timeout=2 * PERIOD_NS * 1e-9)
    st.tick()  # starts: the first state
    assert published == [0]
    assert st.on_command(0, [0.1, 0.2])[0] is Verdict.QUEUED
    st.tick()  # applies it
    np.testing.assert_array_equal(plant.applied[-1], [0.1, 0.2])
    st.tick()  # no answer to stamp 1: missing, the last command held
    np.testing.assert_array_equal(plant.applied[-1], [0.1, 0.2])
    assert st.counts["missing"] == 1
    assert st.on_command(PERIOD_NS, [0.5, 0.5])[0] is Verdict.LATE  # the answer to the previous state, after its tick
    st.tick()
    line = st.tick()  # past the timeout: zero torque
    assert line is not None and "zero torque" in line
    np.testing.assert_array_equal(plant.applied[-1], [0.0, 0.0])
    assert st.counts["late"] == 1 and st.counts["timeouts"] == 1


def test_realtime_waits_for_the_first_answer_then_keeps_pace_with_late_ticks():
    """t = 0 is the first answered state; a tick for a later step than the next catches up (command held, states not
    published, counted skipped and missing); a second tick for a step already reached does nothing."""
    st, plant, published, clock = make(mode="realtime")
    st.tick()  # starts: the first state
    st.tick(1)  # no answer yet: the loop is not closed, no step and nothing missing
    clock.now += RESEND_AFTER + 0.01
    st.tick(1)  # still none: state 0 goes out again
    assert st.k == 0 and published == [0, 0] and st.counts["missing"] == 0
    st.on_command(0, [0.1, 0.2])
    st.tick(1)
    assert st.k == 1 and published[-1] == PERIOD_NS
    st.on_command(PERIOD_NS, [0.3, 0.4])
    st.tick(4)  # three timer periods late: steps 2 and 3 are taken with the command held, unpublished
    assert st.k == 4 and published[-1] == 4 * PERIOD_NS and 2 * PERIOD_NS not in published and 3 * PERIOD_NS not in published
    assert [list(a) for a in plant.applied[1:]] == [[0.3, 0.4]] * 3
    assert st.counts["skipped"] == 2 and st.counts["missing"] == 2
    st.tick(4)  # a second callback for the period just taken
    assert st.k == 4 and len(plant.applied) == 4


def test_realtime_shortfalls_name_the_pace_and_the_missing_share():
    st, _, _, clock = make(mode="realtime")
    st.tick()
    st.on_command(0, [0.0, 0.0])
    for k in range(1, 401):  # 2 s of ticks, each 10 % late on the wall clock: the run keeps 1/1.1 of the rate
        clock.now += 1.1 * PERIOD_NS * 1e-9
        st.tick(k)
        if k % 2:
            st.on_command(k * PERIOD_NS, [0.0, 0.0])  # every other state answered: half the steps without one
    assert st.rate_fraction() == pytest.approx(1 / 1.1, rel=1e-3)
    assert st.missing_share() == pytest.approx(0.5, abs=0.01)
    notes = st.realtime_shortfalls(0.01)
    assert len(notes) == 2 and "behind the wall clock: 90.9 %" in notes[0] and "without a command" in notes[1]
    assert st.realtime_shortfalls(0.6)[0].startswith("behind")
    lock, _, _, _ = make()
    assert lock.realtime_shortfalls(0.0) == []


def test_the_run_ends_at_its_duration():
    st, _, published, _ = make(duration=2 * PERIOD_NS * 1e-9)
    st.start()
    st.on_command(0, [0.0, 0.0])
    st.on_command(PERIOD_NS, [0.0, 0.0])
    assert st.done and st.failure is None and published[-1] == 2 * PERIOD_NS
    assert st.on_command(2 * PERIOD_NS, [0.0, 0.0])[0] is Verdict.IGNORED


def test_a_non_finite_state_stops_the_run_safely():
    st, _, published, _ = make(plant=RecordingPlant(blow_up_at=2))
    st.start()
    st.on_command(0, [0.1, 0.1])
    good = st.state.copy()
    st.on_command(PERIOD_NS, [0.1, 0.1])
    assert st.done and "θ_2 became nan" in st.failure and "t = 0.0100 s" in st.failure
    np.testing.assert_array_equal(st.state, good)  # the last good state is held
    assert not st.tau.any() and published == [0, PERIOD_NS]  # the bad state never went out
    assert st.on_command(PERIOD_NS, [0.1, 0.1])[0] is Verdict.IGNORED


def test_leaving_the_envelope_stops_the_run():
    st, _, _, _ = make(plant=RecordingPlant(theta_jump=0.4), envelope=Envelope(theta_max=1.0))
    st.start()
    for k in range(3):
        st.on_command(k * PERIOD_NS, [0.0, 0.0])
    assert st.done and "θ_1 = 1.2 rad left the envelope ±1 rad" in st.failure and st.counts["steps"] == 2


def test_average_speed_is_displacement_over_the_window():
    st, _, _, _ = make()
    st.start()
    for k in range(10):
        st.on_command(k * PERIOD_NS, [0.0, 0.0])
    avg, window = st.average_speed()
    assert window == pytest.approx(0.02) and avg == pytest.approx(0.2)
    st.set_average_window(0.01)
    assert st.average_speed()[1] == pytest.approx(0.01)


def test_status_values_carry_the_counters():
    st, _, _, _ = make()
    st.start()
    st.on_command(0, [math.nan, 0.0])
    vals = st.status_values()
    assert vals["rejected"] == 1 and vals["steps"] == 0 and vals["mode"] == "lockstep" and vals["held"] is False
