"""``fliptail reach`` (issue 18, item 3 in part): the steady speed of fixed designs over κ_eff × α in a world."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fliptail_control.offline.reach import ReachSettings, reach_map, write_reach
from fliptail_sim import FliptailParameters

MODEL = FliptailParameters()


def test_in_the_model_itself_every_design_swims_its_design_speed(tmp_path):
    """Theorem 4.1: on the model, the closed loop of each design swims at its v_o (Fig. 7's intersection), which the
    averaging theory computes independently of any simulation; sampled at 200 Hz, to 1.5 %."""
    rmap = reach_map(MODEL, MODEL, ReachSettings(grid=(4, 3), kappa_range=(2.0, 10.0), alpha_range=(0.8, 1.6)))
    swimming = [c for c in rmap.cells if math.isfinite(c.speed)]
    assert len(swimming) == 12
    assert all(abs(c.speed / c.v_design - 1) < 0.015 for c in swimming), [(c.speed, c.v_design) for c in swimming]
    best = rmap.best
    assert best is not None and best.speed == max(c.speed for c in swimming)
    assert best.kappa_eff == 10.0 and best.alpha == 1.6  # stiffer and wider is faster on the model (Fig. 7)
    doc = write_reach(tmp_path, rmap)
    assert (tmp_path / "reach.csv").read_text().count("\n") == 13 and (tmp_path / "reach.png").stat().st_size > 0
    assert json.loads((tmp_path / "reach.json").read_text())["best"]["speed"] == doc["best"]["speed"]


def test_the_slow_exact_world_of_the_issue_swims_at_most_about_0_228(slow_exact_reach):
    """The issue's own grid of fixed designs in the exact body at μ_n = 0.25 (no loop, 40 s, 200 Hz, κ_eff 1-10 ×
    α 0.6-1.8 rad) found at most 0.228 m/s at κ_eff 4.25, α 1.8 rad: the map finds the same water as slow."""
    rmap = slow_exact_reach
    best = rmap.best
    assert best is not None and abs(best.speed / 0.228 - 1) < 0.03, best
    assert best.alpha == 1.8 and 3.0 <= best.kappa_eff <= 5.0
    assert any(c.diverged_at_s is not None for c in rmap.cells)  # some designs leave the envelope there: marked


def test_the_command_says_how_fast_the_world_swims(tmp_path):
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "reach", "--world", "mu_n=0.75", "--grid", "3", "2",
                        "--out", str(tmp_path), "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "this world swims at most" in p.stdout and "reach.png" in p.stdout


def test_a_fast_gait_that_wanders_is_not_the_fastest_periodic_one():
    """The default exact map's Monte Carlo world 37, where the loop held κ_eff 10, α 1.36 rad at 0.2728 m/s and reach
    over α up to α_max finds 0.3043 at α 2.8: that gait's one-period means wander. An independent run of it (160 s,
    one-period means over windows of its design period from t = 0) swam 0.3045 over 20-40 s with means from 0.2985 to
    0.3156, 3.6 % off, against 0.2728 to 0.2729 at α 1.358. reach marks it: not periodic, and the fastest periodic gait
    of the two is α 1.4."""
    from fliptail_control.offline.robustness import MapSettings, make_cases, world_of

    (case,) = [c for c in make_cases(MapSettings(model="nonlinear")) if c.kind == "monte_carlo" and c.index == 37]
    rmap = reach_map(MODEL, world_of(MODEL, case.factors),
                     ReachSettings(model="nonlinear", grid=(1, 2), kappa_range=(10.0, 10.5), alpha_range=(1.4, 2.8)))
    calm, wide = rmap.cells
    assert wide.speed == pytest.approx(0.3043, rel=0.01) and wide.speed > calm.speed
    assert 0.025 < wide.wander < 0.05 and not wide.periodic
    assert calm.periodic and calm.wander < 0.01
    assert rmap.best is wide and rmap.best_periodic is calm


@pytest.mark.parametrize("from_end", [True, False])
def test_window_means_are_the_means_of_consecutive_windows_in_time_order(from_end):
    """The one home of "the means of consecutive windows" (reach's wander, the twin's periods, bench_wandering's
    10-period means): on v = 1 + 2 t sampled unevenly, the mean over [a, b] is 1 + (a + b) exactly."""
    from fliptail_control.analysis.steady_state import window_means

    t = np.sort(np.concatenate([[0.0, 10.0], np.random.default_rng(3).uniform(0.0, 10.0, 400)]))
    got = window_means(t, 1.0 + 2.0 * t, 1.5, 4, from_end=from_end)
    starts = [4.0, 5.5, 7.0, 8.5] if from_end else [0.0, 1.5, 3.0, 4.5]
    np.testing.assert_allclose(got, [1.0 + (a + a + 1.5) for a in starts], rtol=1e-12)
