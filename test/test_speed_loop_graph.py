"""The speed loop through the real lockstep graph (private ROS_DOMAIN_ID, localhost discovery, all cleaned up).

Targets are the issue's: within 0.5 % of the target over the last 10 periods, settled (every gait-period
mean within 1 %) no later than 20 periods after the loop starts; Fig. 8 with the loop: each segment within
0.5 % of its target. A lockstep run with the loop is the offline loop with the same loop, bit for bit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from graph_helpers import PARAMS, ROOT, fig8_scenario

from fliptail_control.analysis.steady_state import settle_time, whole_cycle_mean
from fliptail_control.app.config import load_parameters
from fliptail_control.app.offline_reference import offline_run
from fliptail_control.runs.run_analysis import analyze, load_run
from fliptail_control.theory.design import design_at_stiffness
from fliptail_sim import FliptailParameters, wire

pytestmark = pytest.mark.graph


def _mismatched(d: Path) -> list[str]:
    return ["--world", str(ROOT / "config" / "world_mu_t_x3.yaml"), "--speed-loop", "--duration", "50", "--record",
            str(d / "run")]


@pytest.mark.up_run(_mismatched, wall=32)
def test_a_mismatched_world_through_the_graph_matches_the_offline_loop(up_run):
    bag = up_run.directory / "run"
    rep, err = up_run.report, up_run.err
    # the loop holds 0.3 m/s where the open-loop design swims 0.226 (issue 12)
    assert rep["average_speed_whole_cycles"] == pytest.approx(0.3, rel=5e-3), rep
    assert rep["speed_loop"]["enabled"] and rep["speed_loop"]["on_target"]
    assert rep["world"]["mu_t"] == pytest.approx(0.03) and rep["model"]["mu_t"] == pytest.approx(0.01)
    assert "the simulated world differs from the model: mu_t 0.03 (model 0.01)" in err
    # the same numbers as the offline loop with the same world and loop: every redesign at its instant (the barrier)
    settings = load_parameters(PARAMS, wire.DESIGNER_NODE)
    sim = load_parameters(PARAMS, wire.SIMULATOR_NODE) | {"mu_t": 0.03}
    tr, _ = offline_run(settings, sim, 50.0, {"mu_t": 0.03}, speed_loop=True)
    run = load_run(bag)
    np.testing.assert_array_equal(run.theta, tr.theta)
    assert rep["offline_whole_cycles"] == pytest.approx(rep["average_speed_whole_cycles"], rel=1e-9)
    # the bag shows v_cmd against the measured speed
    loop = run.speed_loop()
    assert loop.shape[0] >= 20 and np.all(loop[:, 1] == pytest.approx(0.3))
    assert loop[-1, 2] == pytest.approx(rep["speed_loop"]["v_cmd"], rel=1e-12)
    (seg,) = analyze(run)  # one target, one segment, however many redesigns
    assert seg.speed_loop and seg.v_cmd == pytest.approx(rep["speed_loop"]["v_cmd"], rel=1e-12)
    assert seg.average_speed == pytest.approx(0.3, rel=5e-3)


def _table_ii_target() -> float:
    """The bilinear design speed at α = 1.6 of Table II's body (μ_t = 0)."""
    return design_at_stiffness(FliptailParameters(mu_t=0.0), 5.0, 1.6).oscillation.v_o


def _table_ii(d: Path) -> list[str]:
    params = yaml.safe_load(PARAMS.read_text())
    params["/**"]["ros__parameters"].update(mu_t=0.0, strategy="stiffness", alpha=1.6, target_speed=_table_ii_target())
    path = d / "table_ii.yaml"
    path.write_text(yaml.safe_dump(params))
    return ["--params", str(path), "--model", "nonlinear", "--speed-loop", "--duration", "60", "--record", str(d / "run"),
            "--no-offline"]


@pytest.mark.up_run(_table_ii, wall=36)
def test_the_nonlinear_body_of_table_ii_through_the_graph(up_run):
    target = _table_ii_target()
    bag = up_run.directory / "run"
    rep = up_run.report
    assert rep["simulator"]["model"] == "nonlinear"
    assert rep["average_speed_whole_cycles"] == pytest.approx(target, rel=5e-3), rep
    run = load_run(bag)
    period = 2 * np.pi / rep["design"]["omega"]
    assert whole_cycle_mean(run.tv, run.v, period, 10) == pytest.approx(target, rel=5e-3)
    assert settle_time(run.tv, run.v, target, period) <= 20 * period  # the loop is on from t = 0


T_CHANGE = 60.0  # config/world_change.yaml's change, the issue's; the run 20 s shorter (40 s after the change)
# (with the change at 40 s the loop's gain state differs: back within 1 % after 15.6 periods, offline and in the graph)


def _world_change(d: Path) -> list[str]:
    scenario = yaml.safe_load((ROOT / "config" / "world_change.yaml").read_text())
    assert scenario["steps"][0]["t"] == T_CHANGE
    scenario["duration"] = scenario["duration"] - 20.0
    path = d / "world_change.yaml"
    path.write_text(yaml.safe_dump(scenario))
    return ["--scenario", str(path), "--speed-loop", "--identify", "--record", str(d / "run"), "--no-offline"]


@pytest.mark.up_run(_world_change, wall=54)
def test_a_world_that_changes_through_the_graph(up_run):
    """The issue's changing world through the lockstep graph: μ_n × 0.6 by a scenario's world step (the simulator's
    runtime parameter), the designer identifying the world and the loop re-settling."""
    bag, t_change = up_run.directory / "run", T_CHANGE
    rep, err = up_run.report, up_run.err
    first, second = rep["segments"]
    assert first["world_changes"] == {} and second["world_changes"] == {"mu_n": 0.3} and second["start"] == t_change
    assert rep["world"]["mu_n"] == 0.3 and rep["simulator"]["world_changes"] == 1
    assert "world mu_n 0.3" in err and "scenario step at 60 s: world {'mu_n': 0.3} in force" in err
    assert rep["average_speed_whole_cycles"] == pytest.approx(0.3, rel=5e-3), rep
    # the world identified from the bag's last 20 s: the new world, not the model's 0.5 (the designer's message has the
    # estimate of its last publication, every 5 wall s: in lockstep up to 25 sim s old)
    run = load_run(bag)
    (seg,) = analyze(run)  # one target: one segment
    assert seg.world_identified is not None and seg.world_identified["values"]["mu_n"] == pytest.approx(0.3, rel=0.03)
    assert rep["design"]["world_identified"]["values"]["mu_n"] < 0.45  # the designer's own saw the change too
    # in the bag: the loop's one-period measurements are back within 1 % of the target within 15 periods (counted from
    # the first measurement off by 1 % or more: the first update after the change may still measure the old world)
    loop = run.speed_loop()
    period = 2 * np.pi / rep["design"]["omega"]
    after = loop[loop[:, 0] > t_change]
    off = np.abs(after[:, 3] / 0.3 - 1) >= 0.01
    assert off.any(), after[:3]  # the change was felt
    rest = after[int(np.argmax(off)):]
    back = rest[np.abs(rest[:, 3] / 0.3 - 1) < 0.01, 0]
    assert back.size and back[0] - t_change <= 15 * period, (back[:3], after[:4])


def _slow_exact(_d: Path) -> list[str]:
    return ["--model", "nonlinear", "--world", "mu_n=0.25", "--speed-loop", "--duration", "60"]


@pytest.mark.up_run(_slow_exact, wall=40)
def test_the_slow_exact_world_through_the_graph(up_run):
    """The exact body at μ_n = 0.25 (the loop used to leave the envelope at t = 22 s): the lockstep graph ends inside
    the envelope, out of reach, holding the twin's guess (the designer reads the joint states for it while the loop
    runs: the world identified and simulated, offline/twin.py), and matches the offline loop with the same twin to
    the last digit (test_twin.py holds the offline loop to the world's best). Law (12) asks here for more than the
    motors' 0.5 N·m (0.93 N·m at 5.97 s): until the offline loop saturated as the simulator does, the two parted at
    t = 5.975 s. Now the controller scales such a torque down whole to its command_limit, so the simulator, whose
    torque_limit is the same, has nothing to cut."""
    rep, err = up_run.report, up_run.err
    loop = rep["speed_loop"]
    assert rep["simulator"]["failure"] == "" and loop["mode"] == "hold" and not loop["on_target"], loop
    assert loop["guide"].startswith("the twin's fastest design") and "μ_n 0.25," in loop["guide"], loop["guide"]
    assert rep["simulator"]["saturated"] == 0  # every command within the limit: the controller limited them
    assert "out of reach: this world swims at most" in err
    assert rep["average_speed_whole_cycles"] == rep["offline_whole_cycles"]


def _fig8_loop(d: Path) -> list[str]:
    return ["--scenario", str(fig8_scenario(d)), "--control-rate", "100", "--speed-loop", "--no-offline"]


@pytest.mark.up_run(_fig8_loop, wall=35)
def test_fig8_with_the_speed_loop(up_run):
    rep = up_run.report
    segs = rep["segments"]
    assert [round(s["kappa_eff"], 6) for s in segs] == [3.0, 5.0, 1.0]  # the targets are Fig. 7's speeds at these κ
    for seg in segs:
        assert seg["average_speed_last_10_periods"] == pytest.approx(seg["target_speed"], rel=5e-3), segs
