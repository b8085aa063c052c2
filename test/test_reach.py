"""``fliptail reach`` (issue 18, item 3 in part): the steady speed of fixed designs over κ_eff × α in a world."""

from __future__ import annotations

import json
import math
import subprocess
import sys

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
