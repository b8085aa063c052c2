"""The fliptail console script, run as a user would."""

import json
import subprocess
import sys

import pytest

CLI = [sys.executable, "-m", "fliptail_control.cli"]


def run(*args, check=True):
    p = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
    if check and p.returncode != 0:
        raise AssertionError(p.stderr)
    return p


def test_design_json():
    out = json.loads(run("design", "--speed", "0.3", "--kappa", "5", "--json").stdout)
    for key in ("period_s", "omega", "rho_o", "lambda_o", "phases_deg", "amplitudes_deg", "alpha_exact", "alpha_fbar"):
        assert key in out
    assert out["period_s"] == pytest.approx(1.22, abs=0.01)
    assert out["alpha_fbar"] == pytest.approx(1.25, abs=0.01)
    assert len(out["phases_deg"]) == 5


def test_design_table_row_and_body_options():
    text = run("design", "--speed", "0.1", "--kappa", "1", "--alpha", "0.52").stdout
    assert "2.116" in text and "period" in text
    out = json.loads(run("design", "--json", "--links", "8", "--link-mass", "0.02", "--half-length", "0.03",
                         "--mu-n", "0.5", "--mu-t", "0.01", "--speed", "0.1").stdout)
    assert len(out["amplitudes_deg"]) == 8


def test_design_refuses_bad_input():
    p = run("design", "--speed", "0.7", check=False)
    assert p.returncode == 2 and "not reachable" in p.stderr and "at most" in p.stderr
    p = run("design", "--kappa", "0", check=False)
    assert p.returncode == 2 and "kappa" in p.stderr
    p = run("design", "--speed", "nan", check=False)
    assert p.returncode == 2 and "speed" in p.stderr


def test_paper_writes_figures_and_json(tmp_path):
    text = run("paper", "--out", str(tmp_path), "--json").stdout
    assert "Table I" in text and "Fig. 7" in text
    for name in ("fig2.png", "fig7.png", "paper.json"):
        assert (tmp_path / name).stat().st_size > 1000
    data = json.loads((tmp_path / "paper.json").read_text())
    got = [r["intersection_fbar"] for r in data["fig7"]]
    assert got == pytest.approx([0.16, 0.22, 0.26, 0.28, 0.30], abs=0.01)
    assert data["table_i"][0]["period_s"] == pytest.approx(1.22, abs=0.01)


def test_simulate_prints_speed_beside_target():
    out = json.loads(run("simulate", "--duration", "30", "--control-rate", "0", "--plant-step", "0.002", "--json").stdout)
    assert out["average_speed"] == pytest.approx(out["target_speed"], abs=2e-3)
