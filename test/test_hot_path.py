"""What took work off the simulator's hot path (issue 21): its trail (fliptail_sim/trail.py) and its message, read back
as fliptail up's monitor reads it; the whole-run latency histogram; the publications that wait for the slack."""

from __future__ import annotations

import numpy as np
import pytest

from fliptail_sim.trail import Trail, trail_columns
from fliptail_sim.validation import ConfigError


def _feed(trail: Trail, steps: range, period_ns: int = 5_000_000) -> None:
    for k in steps:
        trail.add(k * period_ns, 0.1 * k, np.full(2, float(k)), np.full(2, -float(k)))


def test_the_trail_keeps_the_last_seconds_in_order_and_a_resend_once():
    trail = Trail(2, 0.005, 0.05)  # 0.05 s at 5 ms: 11 rows (both ends of the span)
    assert trail.rows().shape == (0, 6)
    _feed(trail, range(4))
    assert trail.rows()[:, 0].tolist() == pytest.approx([0.0, 0.005, 0.010, 0.015])
    _feed(trail, range(4, 30))
    trail.add(29 * 5_000_000, 9.9, np.zeros(2), np.zeros(2))  # a lockstep re-send of the last state replaces it
    rows = trail.rows()
    assert len(rows) == 11
    assert rows[:, 0] == pytest.approx(0.005 * np.arange(19, 30))
    assert rows[:-1, 1] == pytest.approx(0.1 * np.arange(19, 29)) and rows[-1, 1] == 9.9
    assert rows[:-1, 2:4] == pytest.approx(np.repeat(np.arange(19.0, 29.0)[:, None], 2, axis=1))
    assert rows[:-1, 4:] == pytest.approx(-rows[:-1, 2:4])


def test_a_resized_trail_keeps_what_fits_and_a_zero_trail_keeps_nothing():
    trail = Trail(2, 0.005, 0.05)
    _feed(trail, range(30))
    trail.resize(0.02)  # 5 rows: the newest 5
    assert trail.rows()[:, 0] == pytest.approx(0.005 * np.arange(25, 30))
    trail.resize(0.1)  # grows: the 5 stay, new rows follow
    _feed(trail, range(30, 33))
    assert trail.rows()[:, 0] == pytest.approx(0.005 * np.arange(25, 33))
    trail.resize(0.0)
    _feed(trail, range(33, 40))
    assert len(trail.rows()) == 0
    with pytest.raises(ConfigError, match="trail_seconds"):
        trail.resize(-1.0)


def test_the_trail_message_reads_back_column_by_column_and_a_foreign_array_is_refused():
    pytest.importorskip("std_msgs")
    from std_msgs.msg import Float64MultiArray

    from fliptail_sim.ros.trail_message import trail_message, trail_rows

    trail = Trail(3, 0.005, 1.0)
    rng = np.random.default_rng(3)
    kept = rng.normal(size=(50, 8))
    for k, r in enumerate(kept):
        trail.add(k * 5_000_000, r[1], r[2:5], r[5:])
    back = trail_rows(trail_message(trail.rows(), 3))
    assert back.t == pytest.approx(0.005 * np.arange(50))
    assert np.array_equal(back.v, kept[:, 1]) and np.array_equal(back.theta, kept[:, 2:5])
    assert np.array_equal(back.tau, kept[:, 5:])
    assert trail_columns(3) == ["t", "v", "theta_1", "theta_2", "theta_3", "tau_1", "tau_2", "tau_3"]
    with pytest.raises(ValueError, match="not a trail"):
        trail_rows(Float64MultiArray(data=[1.0, 2.0]))


def test_the_latency_histogram_gives_the_percentiles_of_every_sample_to_its_bin_width():
    """Against numpy's percentile of the same samples (a lognormal spread of 0.1-10 ms, and a tail)."""
    from fliptail_sim.latency import BINS_PER_DECADE, LatencyHistogram

    rng = np.random.default_rng(11)
    samples = np.concatenate((rng.lognormal(np.log(5e-4), 0.6, 20_000), [0.2, 3.0]))
    h = LatencyHistogram()
    assert np.isnan(h.percentile(50))
    for x in samples:
        h.add(float(x))
    half_bin = 10 ** (0.5 / BINS_PER_DECADE) - 1  # 0.58 %
    for q in (1, 50, 90, 99, 99.9):
        assert h.percentile(q) == pytest.approx(np.percentile(samples, q), rel=2 * half_bin)
    assert h.count == len(samples)


def test_a_deferred_publication_waits_for_the_slack_and_a_missed_slack_runs_at_the_next_tick():
    from fliptail_sim.ros.diagnostics import SlackTimer

    runs: list[int] = []
    now = SlackTimer(lambda: runs.append(1), deferred=False)
    now.tick()
    assert runs == [1] and not now.in_slack()
    runs.clear()
    slack = SlackTimer(lambda: runs.append(1), deferred=True)
    assert not slack.in_slack() and runs == []  # nothing due
    slack.tick()
    assert runs == []  # due, not run
    assert slack.in_slack() and runs == [1]
    assert not slack.in_slack() and runs == [1]  # once per tick
    slack.tick()
    slack.tick()  # no slack for a whole period: it runs at this tick
    assert runs == [1, 1] and not slack.in_slack()
