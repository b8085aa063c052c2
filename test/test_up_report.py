"""``fliptail up``'s final report when its offline reference fails: the graph's run is reported, the failure said."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from fliptail_control.app import up
from fliptail_control.app.report import report_lines
from fliptail_sim.validation import DivergenceError


class _Monitor:
    """What final_report reads of the monitor, for a run that reached its end."""

    t, average = 60.0, 0.1
    design_values = staticmethod(lambda: {"target_speed": 0.3})
    values = staticmethod(lambda: {"steps": 12000, "failure": ""})
    whole_cycle_average = staticmethod(lambda periods: 0.1)
    joint_errors = staticmethod(lambda: None)
    energy = staticmethod(lambda body: None)


def test_an_offline_reference_that_leaves_the_envelope_does_not_lose_the_graphs_report(monkeypatch):
    """Past a chaotic break (MuJoCo's planar head on the speed loop's designs) the offline loop can leave the envelope
    where the graph's run did not: the report keeps the run, says why there is no reference, and prints it."""
    def diverging(*_args, **_kwargs):
        raise DivergenceError("at t = 42.9550 s θ'_1 = -839.022 rad/s left the envelope ±200 rad/s", 42.955)

    monkeypatch.setattr(up, "offline_reference", diverging)
    plan = SimpleNamespace(duration=60.0, graph=SimpleNamespace(domain=57), controller={"law": "entrainment"},
                           sim={"mu_n": 0.5}, settings={}, scenario=SimpleNamespace(steps=[]),
                           options=SimpleNamespace(offline=True, speed_loop=True, identify=False))
    rep = up.final_report(_Monitor(), plan, [], [])  # type: ignore[arg-type]
    assert rep["average_speed_whole_cycles"] == pytest.approx(0.1) and rep["simulator"]["steps"] == 12000
    assert "offline_closed_loop_speed" not in rep and "42.9550 s" in rep["offline_failure"]
    lines = report_lines(rep, 0.005)
    assert any("offline closed loop" in line and "no reference" in line and "42.9550" in line for line in lines), lines
