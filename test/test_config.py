"""What the entry script reads before it starts anything: scenarios, parameter files, the ROS environment."""

from __future__ import annotations

import pytest

from fliptail_control.app.config import (
    Scenario,
    ScenarioStep,
    check_steps_fit,
    domain_id,
    graph_environment,
    load_parameters,
    load_scenario,
    pop_due,
)
from fliptail_sim.validation import ConfigError


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_steps_sharing_a_time_are_due_together_in_file_order(tmp_path):
    sc = load_scenario(write(tmp_path, """
duration: 50
steps:
  - {t: 20.0, alpha: 1.0}
  - {t: 0.0, strategy: stiffness}
  - {t: 20.0, target_kappa_eff: 3.0}
  - {t: 40.0, kappa_eff: 5.0}
"""))
    assert [s.t for s in sc.steps] == [0.0, 20.0, 20.0, 40.0]
    pending = list(sc.steps)
    assert [s.values for s in pop_due(pending, 0.0)] == [{"strategy": "stiffness"}]
    assert pop_due(pending, 19.999) == []
    assert [s.values for s in pop_due(pending, 20.0)] == [{"alpha": 1.0}, {"target_kappa_eff": 3.0}]  # both, in file order
    assert [s.values for s in pending] == [{"target_kappa_eff": 5.0}]  # the older spelling kappa_eff, read as the new


@pytest.mark.parametrize("text,why", [
    ("steps: [", "not valid YAML"),
    ("- 1\n- 2\n", "must be a mapping"),
    ("42\n", "must be a mapping"),
    ("", "an empty file"),
    ("steps: {t: 1}\n", "steps must be a list"),
    ("steps:\n  - {kappa_eff: 3}\n", "has no time t"),
    ("steps:\n  - {t: -1, kappa_eff: 3}\n", "t must be a finite number in [0"),
    ("steps:\n  - {t: 1, speed: 3}\n", "sets speed; a step may set"),
    ("steps:\n  - {t: 1, kappa_eff: -3}\n", "kappa_eff must be a finite number > 0"),
    ("steps:\n  - {t: 1}\n", "sets nothing"),
    ("duration: [1, 2]\nsteps: []\n", "duration must be a number"),
    ("duration: 0\nsteps: []\n", "duration must be a finite number > 0"),
    ("durations: 10\n", "unknown keys durations"),
])
def test_malformed_scenarios_are_refused_in_one_line(tmp_path, text, why):
    with pytest.raises(ConfigError, match=None) as e:
        load_scenario(write(tmp_path, text))
    assert why in str(e.value) and "\n" not in str(e.value)


def test_missing_scenario_and_directory(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="is not a file"):
        load_scenario(tmp_path)


def test_a_step_after_the_end_is_refused():
    sc = Scenario(None, [ScenarioStep(0.0, {"alpha": 1.0}), ScenarioStep(400.0, {"alpha": 1.1})])
    check_steps_fit(sc, 500.0)
    with pytest.raises(ConfigError, match="t = 400 s come at or after the end of the run"):
        check_steps_fit(sc, 300.0)


def test_parameter_files(tmp_path):
    p = write(tmp_path, "/**:\n  ros__parameters: {a: 1, b: 2}\n/fliptail/designer:\n  ros__parameters: {b: 3}\n")
    assert load_parameters(p, "/fliptail/designer") == {"a": 1, "b": 3}
    assert load_parameters(p, "/fliptail/simulator") == {"a": 1, "b": 2}
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_parameters(write(tmp_path, ": : :\n  - [", "bad.yaml"), "/x")
    with pytest.raises(ConfigError, match="ros__parameters"):
        load_parameters(write(tmp_path, "/**: 3\n", "bad2.yaml"), "/x")


def test_one_domain_rule():
    assert domain_id({}) == 0  # ROS's default when unset
    assert domain_id({"ROS_DOMAIN_ID": " 17 "}) == 17
    assert domain_id({"ROS_DOMAIN_ID": "17"}, 42) == 42  # --domain-id isolates a run
    assert domain_id({"ROS_DOMAIN_ID": ""}) == 0
    for bad in ("abc", "-1", "233", "1.5"):
        with pytest.raises(ConfigError, match=r"ROS_DOMAIN_ID must be a whole number in 0\.\.232"):
            domain_id({"ROS_DOMAIN_ID": bad})
    with pytest.raises(ConfigError, match="--domain-id"):
        domain_id({}, 300)


def test_discovery_off_is_refused_at_once():
    """Issue 22, item 3: with OFF (static peers or not) the children cannot hear each other; up says so, exit 2."""
    for extra in ({}, {"ROS_STATIC_PEERS": "127.0.0.1"}):
        with pytest.raises(ConfigError, match="OFF: with discovery off the graph's own nodes cannot discover each other"):
            graph_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "off", "ROS_DOMAIN_ID": "5", **extra})


def test_up_with_discovery_off_says_so_in_one_line(tmp_path):
    import os
    import subprocess
    import sys
    import time

    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")} | {"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF",
                                                                               "ROS_STATIC_PEERS": "127.0.0.1"}
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "up", "--domain-id", "59", "--duration", "5"], env=env,
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "ROS_AUTOMATIC_DISCOVERY_RANGE=OFF" in p.stderr, p.stderr
    assert time.monotonic() - t0 < 20


def test_no_design_names_what_did_not_arrive_and_why():
    from fliptail_control.app.up import no_design_reason

    why = no_design_reason(30.0, {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "127.0.0.1",
                                  "ROS_DOMAIN_ID": "59"})
    assert "published no design" in why and "within 30 s" in why and "ROS_STATIC_PEERS=127.0.0.1" in why and "\n" not in why


def test_discovery_is_never_widened():
    g = graph_environment({})
    assert g.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and g.env["ROS_DOMAIN_ID"] == "0"
    g = graph_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    assert g.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and "narrowed to LOCALHOST" in g.warnings[0]
    g = graph_environment({"ROS_STATIC_PEERS": "10.0.0.7"}, 9)
    assert g.env["ROS_STATIC_PEERS"] == "10.0.0.7" and g.domain == 9
    assert any("ROS_STATIC_PEERS=10.0.0.7" in w for w in g.warnings)
