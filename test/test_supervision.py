"""Supervision of the graph by ``fliptail up`` (issue 10): respawns keep the design in force, a killed controller
means zero torque within the command timeout and the loop re-entrains, a run that diverges or ends early
exits non-zero, and Ctrl-C at any moment stops everything without a traceback.

Private ROS_DOMAIN_ID, localhost discovery, every process cleaned up.
"""

from __future__ import annotations

import json
import os
import random
import re
import signal
import time

import pytest
import yaml
from graph_helpers import PARAMS, Procs, graph_pids

from fliptail_control.analysis.steady_state import gait_period_means, settle_time
from fliptail_control.runs.run_analysis import load_run
from fliptail_sim.stepping import LOCKSTEP_COMMAND_TIMEOUT

pytestmark = pytest.mark.graph

#: The respawn test's lockstep wait (wall s), well below the file's LOCKSTEP_COMMAND_TIMEOUT.
WAIT = 0.5
assert WAIT < LOCKSTEP_COMMAND_TIMEOUT


def _up(procs: Procs, *args: str):
    return procs.up(*args)


def _pid(procs: Procs, module: str) -> int:
    end = time.monotonic() + 30
    while time.monotonic() < end:
        pids = graph_pids(procs.domain, module)
        if len(pids) == 1:
            return pids[0]
        time.sleep(0.1)
    raise AssertionError(f"no single {module} process")


def test_respawns_keep_the_design_in_force_and_reentrain(procs, tmp_path):
    """--respawn controller,designer: kill each; zero torque within the command timeout, the design in force survives
    both restarts, and once the restarted controller answers with it the body re-entrains as law (12) does offline
    from the same recorded state (within a period)."""
    bag = tmp_path / "run"
    duration = 180.0  # the controller is killed near t = 75 s (t = 140 s while every look at the simulator was a
    # `fliptail status` process); its restart and re-entrainment take about 40 s of sim time
    # a lockstep wait shorter than a respawn (an interpreter's start, 1-3 s here), so that the zero-torque interval
    # this test judges always happens: with the file's 2 s a quick restart answered in time and left none
    params = yaml.safe_load(PARAMS.read_text())
    params["/fliptail/simulator"]["ros__parameters"]["lockstep_command_timeout"] = WAIT
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    up = _up(procs, "--duration", str(duration), "--respawn", "controller,designer", "--no-offline", "--record", str(bag),
             "--json", "--params", str(tmp_path / "params.yaml"))
    procs.wait_sim_time(15.0)
    ok = procs.cli("set-speed", "0.22", "--json")
    assert ok.returncode == 0, ok.stderr
    predicted = json.loads(ok.stdout)["design"]["predicted_speed"]
    procs.wait_sim_time(float(procs.sim()["sim_time"]) + 20.0)
    # the designer dies and comes back: it takes up the design in force (0.22), it does not push its file's 0.3
    old = _pid(procs, "fliptail_control.ros.designer_node")
    os.kill(old, signal.SIGKILL)
    end = time.monotonic() + 60
    while time.monotonic() < end and graph_pids(procs.domain, "designer_node") in ([], [old]):
        time.sleep(0.05)
    (new,) = graph_pids(procs.domain, "designer_node")
    seen = procs.design_count()  # what comes from now on is the new designer's (the dead one's last is long delivered)
    while time.monotonic() < end and procs.design_count() <= seen:
        time.sleep(0.05)
    design = procs.design()
    assert procs.design_count() > seen and new != old, "the respawned designer published no design"
    assert design.get("target_speed") == pytest.approx(0.22), design
    # the controller dies and comes back: zero torque meanwhile, then the designer pushes the design in force to it
    t_kill = float(procs.sim()["sim_time"])
    # lockstep runs at several times real time and each status call takes a second or two: room for the restarts
    assert t_kill < duration - 60.0, f"the controller was killed at t = {t_kill} s, too late to judge its restart"
    os.kill(_pid(procs, "fliptail_control.ros.controller_node"), signal.SIGKILL)
    out, err = up.communicate(timeout=900)
    assert up.returncode == 0, err[-3000:]
    rep = json.loads(out)
    assert rep["target_speed"] == pytest.approx(0.22)
    waited = [float(x) for x in re.findall(r"no torque command for ([0-9.]+) s: applying zero torque", err)]
    # lockstep_command_timeout (WAIT), checked every 50 ms: on a quiet machine WAIT; the bound only catches a broken
    # watchdog (a loaded 2-core machine showed 0.61 s for 0.5, 1.01 s in a fresh-clone CI run while the respawned
    # controller's interpreter started beside five busy processes, and 2.2 s in another, the simulator starved of
    # the cores that long; the stepping unit tests check the rule to the step)
    assert waited and WAIT <= waited[-1] <= WAIT + 3.0, waited
    back = re.findall(r"torque commands are back at t = ([0-9.]+) s after ([0-9.]+) s of zero torque", err)
    assert back, err[-3000:]
    t_back = float(back[-1][0])
    assert t_back > t_kill
    assert "the controller exited with status -9: respawned" in err and "the designer exited with status -9: respawned" in err
    run = load_run(bag)
    period = 2 * 3.141592653589793 / rep["design"]["omega"]
    after = run.tv >= t_back
    # from the first command of the design in force (the restarted controller answers with its file's gains until the
    # designer's push reaches it, a wall-time delay: 7-10 s of sim time on a loaded box), the graph re-entrains as
    # law (12) does offline from the recorded state there: the same gains from the same state (lockstep = offline)
    t_in, offline = _reentrain_offline(run, t_back, duration, predicted)
    after = run.tv >= t_in
    settled = settle_time(run.tv[after], run.v[after], predicted, period)
    assert settled <= offline + period, (settled, offline, period, t_kill, t_back, t_in,
                                         gait_period_means(run.tv[after], run.v[after], period)[-8:])
    print(f"\n  respawn: zero torque {waited[-1]:.2f} s after the controller's last state; the design in force answered "
          f"{t_in - t_back:.2f} s after the commands came back; re-entrained (every gait-period mean within 1 %) "
          f"{settled:.1f} s = {settled / period:.1f} periods after that (law (12) offline from that state: "
          f"{offline / period:.1f} periods)")


def _reentrain_offline(run, t_back: float, duration: float, predicted: float) -> tuple[float, float]:
    """The first recorded instant from ``t_back`` on whose command is law (12) of the design in force (target 0.22,
    the designer's library call on the parameter file's settings) at the recorded state, and the seconds that law
    takes offline to re-entrain (settle_time) from that state."""
    import numpy as np

    from fliptail_control.app.config import load_parameters
    from fliptail_control.offline.closed_loop import simulate
    from fliptail_control.policy.requests import DEFAULTS, SETTINGS, design_from_values
    from fliptail_sim import BilinearPlant, FliptailParameters, wire

    settings = load_parameters(PARAMS, wire.DESIGNER_NODE)
    body = FliptailParameters.from_mapping(settings)
    d = design_from_values(body, {k: {**DEFAULTS, **settings, "target_speed": 0.22}[k] for k in SETTINGS})
    assert d.predicted_speed == pytest.approx(predicted, rel=1e-9)  # the design the designer put in force
    law = d.law()

    def state(k: int) -> np.ndarray:
        j = int(np.argmin(np.abs(run.tv - run.t[k])))
        return np.concatenate([run.theta[k], run.dtheta[k], [run.v[j], 0.0]])

    # a state's effort is the torque applied up to it: the command answering state k is the effort of state k + 1
    k = next((k for k in range(int(np.searchsorted(run.t, t_back)), run.t.size - 1)
              if np.allclose(run.tau[k + 1], law.torque_at(state(k)), rtol=1e-9, atol=1e-12)), None)
    assert k is not None, "no command of the design in force after the controller's restart"
    tr = simulate(BilinearPlant(d.model), law, state(k), duration - float(run.t[k]), 5e-3, 5e-3)
    return float(run.t[k]), settle_time(tr.t, tr.v, predicted, d.oscillation.period)


def test_a_diverging_run_and_an_early_end_exit_nonzero(procs, tmp_path):
    params = yaml.safe_load(PARAMS.read_text())
    params["/fliptail/simulator"]["ros__parameters"]["theta_max"] = 0.3  # the default gait's tail swings ±0.95 rad
    path = tmp_path / "tight.yaml"
    path.write_text(yaml.safe_dump(params))
    up = _up(procs, "--params", str(path), "--duration", "60", "--no-offline")
    _, err = up.communicate(timeout=300)
    assert up.returncode == 3, err[-2000:]
    assert "fliptail up: the simulation diverged: at t = " in err and "left the envelope ±0.3 rad" in err
    procs.procs.pop("up")
    up = _up(procs, "--duration", "1000", "--no-offline")
    procs.wait_sim_time(3.0)
    os.kill(_pid(procs, "fliptail_sim.ros.simulator_node"), signal.SIGTERM)
    _, err = up.communicate(timeout=120)
    assert up.returncode == 1 and "before the requested 1000 s" in err, err[-2000:]


def test_ctrl_c_at_any_moment_is_clean(procs):
    """SIGINT to fliptail up at random moments (its interpreter starting, its modules importing, the nodes starting,
    running): exit 130, no traceback anywhere, no node left.

    Before the interpreter's own SIGINT handler is in place the signal ends the process by its default action
    (status -2 here, 130 to a shell, no output), and nothing has been started yet. With the PyPI ROS wheels that
    window is longer than an interpreter's start: their ``ros_wheels_bootstrapper.pth`` re-executes the interpreter
    from site (strace: an execve about 0.6 s in, 1-2.5 s on a loaded machine, and the new image installs its handler
    0.4 s later). That ending is accepted when it printed nothing and left no node."""
    rng = random.Random(7)
    for k in range(6):
        up = _up(procs, "--duration", "300", "--no-offline")
        time.sleep(rng.uniform(0.2, 2.0) if k < 2 else rng.uniform(1.5, 7.0))
        up.send_signal(signal.SIGINT)
        _, err = up.communicate(timeout=60)
        assert up.returncode == 130 or (up.returncode == -signal.SIGINT and err == ""), (k, up.returncode, err[-3000:])
        assert "Traceback" not in err, err[max(0, err.find("Traceback") - 2000):]  # from before the first traceback on
        assert graph_pids(procs.domain, "_node") == []
        procs.procs.pop("up")

