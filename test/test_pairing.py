"""The controller's pairing of the state streams and its redesign barrier, ROS-free (issue 17, item 2)."""

from __future__ import annotations

from fliptail_control.policy.pairing import DEPTH, Pairing

MS = 1_000_000


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def make(due: float = 0.0):
    answered: list[tuple[str, float]] = []
    clock = Clock()
    return Pairing(lambda s, v: answered.append((s, v)), 5.0, due, clock), answered, clock


def test_a_state_is_answered_once_both_halves_are_in_whichever_comes_first():
    p, answered, _ = make()
    p.on_state(5 * MS, "a")
    assert answered == []
    p.on_velocity(5 * MS, 0.3)
    p.on_velocity(10 * MS, 0.31)
    p.on_state(10 * MS, "b")
    p.on_velocity(15 * MS, 0.32)  # its state never comes: nothing
    assert answered == [("a", 0.3), ("b", 0.31)]


def test_unpaired_halves_are_bounded():
    p, answered, _ = make()
    for k in range(DEPTH + 50):
        p.on_state(k * MS, k)
    p.on_velocity(0, 0.1)  # the oldest was dropped
    p.on_velocity((DEPTH + 49) * MS, 0.2)
    assert answered == [(DEPTH + 49, 0.2)]
    assert p.dropped == 50


def test_a_reader_one_stream_ahead_by_less_than_its_depth_loses_nothing_and_says_what_it_lost():
    # the designer's watch: the velocity stream 1,166 halves ahead of the joint states (DDS delivery under load, the
    # lockstep plant not waiting for this reader) was past the default depth, and its loop's measurement went without
    # them; a pairing as deep as the streams' history pairs every one
    answered: list[tuple[int, float]] = []
    deep = Pairing(lambda s, v: answered.append((s, v)), 1.0, depth=2000)
    for k in range(1500):
        deep.on_velocity(k * MS, 0.3)
    for k in range(1500):
        deep.on_state(k * MS, k)
    assert len(answered) == 1500 and deep.dropped == 0
    shallow, _, _ = make()
    for k in range(DEPTH + 7):
        shallow.on_velocity(k * MS, 0.3)
    assert shallow.dropped == 7
    # velocities kept after their states were answered are not losses when they go
    for k in range(DEPTH + 7):
        shallow.on_state(k * MS, k)
    for k in range(DEPTH + 7, 3 * DEPTH):
        shallow.on_velocity(k * MS, 0.3)
        shallow.on_state(k * MS, k)
    assert shallow.dropped == 7  # (the 7 states left without their velocity wait among the unpaired)


def test_the_barrier_parks_the_state_at_the_redesign_until_the_gains_come():
    p, answered, clock = make(due=0.010)
    p.on_velocity(5 * MS, 0.3)
    p.on_state(5 * MS, "before")
    p.on_velocity(10 * MS, 0.3)
    p.on_state(10 * MS, "at")  # stamped at the redesign: parked
    clock.now = 1.0
    p.on_state(10 * MS, "at again")  # a re-send keeps its first wait
    assert answered == [("before", 0.3)] and p.parked is not None and p.parked[3] == 0.0
    p.set_barrier(0.020)  # the new gains, naming the next redesign
    assert answered == [("before", 0.3), ("at", 0.3)] and p.parked is None


def test_a_barrier_nobody_answers_times_out_once():
    p, answered, clock = make(due=0.010)
    p.on_velocity(10 * MS, 0.3)
    p.on_state(10 * MS, "at")
    clock.now = 4.9
    assert p.watch() is None and answered == []
    clock.now = 5.1
    line = p.watch()
    assert line is not None and "within 5 s" in line and answered == [("at", 0.3)]
    assert p.barrier_timeouts == 1 and p.gains_due_at == 0.0 and p.watch() is None
