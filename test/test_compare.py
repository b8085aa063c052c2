"""`fliptail compare` (issue 20, item 5): both controllers over the map's worlds at equal speed, against the floor."""

from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from fliptail_control.offline.compare import CompareSettings, pairs, run_compare, summarize_compare
from fliptail_control.offline.robustness import MapSettings
from fliptail_control.theory.least_power import average_power
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim.fliptail import FliptailParameters


@pytest.fixture(scope="module")
def rows():
    c = CompareSettings(MapSettings(duration=40.0, grid=(3, 3), samples=1, chunk=10), models=("bilinear",))
    with ThreadPoolExecutor(1) as ex:
        return run_compare(c, ex)


def test_every_world_by_both_controllers_at_equal_speed(rows):
    """Every world by law (12) and by tracking, the grid's also by law (12) of the efficient design."""
    assert len(rows) == 2 * 10 + 9 and {r["controller"] for r in rows} == {"entrainment", "tracking", "efficient"}
    assert {r["kind"] for r in rows if r["controller"] == "efficient"} == {"grid"}
    both = [p for p in pairs(rows).values() if p["entrainment"]["at_speed"] and p["tracking"]["at_speed"]]
    assert len(both) == 10  # the bilinear worlds of this range all swim the target under both, the loop on
    for p in both:
        assert abs(p["entrainment"]["average_speed"] / p["tracking"]["average_speed"] - 1) < 0.02


def test_the_floor_is_below_every_run_and_tracking_costs_its_gait(rows):
    """No run at the target speed needs less than the least-power harmonic gait of its world at its speed; in the
    nominal world the tracked gait's power is the harmonic formula's for the command in force (an independent
    computation, theory/least_power.average_power) and about 3.3 × the floor (the issue's figures: 43.9 / 13.3 mW)."""
    for r in rows:
        if r["at_speed"]:
            assert r["power_ratio_to_floor"] > 1.0, r
    nominal = summarize_compare(rows)["bilinear"]["nominal"]
    tracked = nominal["tracking"]
    d = natural_oscillation(FliptailParameters().model(), tracked["v_cmd"], tracked["alpha"])
    assert tracked["kappa_eff"] == pytest.approx(5.0, rel=0.02)
    assert tracked["mean_power_mw"] == pytest.approx(1e3 * average_power(FliptailParameters().model(), d.z, d.omega),
                                                     rel=0.03)
    assert tracked["power_ratio_to_floor"] == pytest.approx(43.9 / 13.3, rel=0.03)
    # the gait of law (12) in its own model sits at the body's natural frequency (the conjecture's resonance)
    assert nominal["entrainment"]["world_natural_frequency_ratio"] == pytest.approx(1.0, abs=0.02)
    # the efficient design's column: at the target, at the power the frequency-domain search predicts for it
    # (22.11 mW at 0.3 m/s, 1.66 × the floor: theory/efficient.py's (P), an independent computation)
    eff = nominal["efficient"]
    assert eff["at_speed"] and eff["kappa_eff"] == pytest.approx(5.0, rel=0.02)
    assert eff["mean_power_mw"] == pytest.approx(22.11, rel=0.03)
    assert eff["power_ratio_to_floor"] == pytest.approx(22.11 / 13.298, rel=0.03)


def test_compare_command_writes_its_files_and_refuses_bad_input(tmp_path):
    out = tmp_path / "cmp"
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "compare", "--grid", "2", "2", "--samples", "0",
                        "--duration", "20", "--models", "bilinear", "--out", str(out), "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    doc = json.loads(p.stdout)
    assert sorted(x.name for x in out.iterdir()) == ["compare.csv", "compare.png", "report.md", "summary.json"]
    assert {c["controller"] for c in doc["world_change"]} == {"entrainment", "tracking", "efficient"}
    report = (out / "report.md").read_text()
    assert "| bilinear | law (12) |" in report and "| bilinear | law (12), efficient design |" in report
    rows = np.genfromtxt(out / "compare.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert rows.size == 8 + 4
    for args, words in ((("--models", "mujoco"), "--models must be one of"),
                        (("--tracking-bandwidth", "0"), "--tracking-bandwidth must be"),
                        (("--grid", "0", "3"), "--grid")):
        bad = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "compare", *args, "--out", str(tmp_path / "x")],
                             capture_output=True, text=True, timeout=120)
        assert bad.returncode == 2 and words in bad.stderr and "Traceback" not in bad.stderr, (args, bad.stderr)
        assert not (tmp_path / "x").exists()  # refused before anything is written
