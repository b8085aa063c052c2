"""``fliptail up``'s final report when its offline reference fails: the graph's run is reported, the failure said."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from graph_helpers import PARAMS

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
    """An offline reference that leaves the envelope (seen before the offline loops saturated as the simulator does:
    MuJoCo's planar head on the speed loop's designs, where the graph's run did not) is no reason to lose the graph's
    run: the report keeps it, says why there is no reference, and prints it."""
    def diverging(*_args, **_kwargs):
        raise DivergenceError("at t = 42.9550 s θ'_1 = -839.022 rad/s left the envelope ±200 rad/s", 42.955)

    monkeypatch.setattr(up, "offline_reference", diverging)
    plan = SimpleNamespace(duration=60.0, graph=SimpleNamespace(domain=57), controller={"law": "entrainment"},
                           sim={"mu_n": 0.5}, settings={}, scenario=SimpleNamespace(steps=[]),
                           options=SimpleNamespace(offline=True, speed_loop=True, identify=False, twin=True))
    rep = up.final_report(_Monitor(), plan, [], [])  # type: ignore[arg-type]
    assert rep["average_speed_whole_cycles"] == pytest.approx(0.1) and rep["simulator"]["steps"] == 12000
    assert "offline_closed_loop_speed" not in rep and "42.9550 s" in rep["offline_failure"]
    lines = report_lines(rep, 0.005)
    assert any("offline closed loop" in line and "no reference" in line and "42.9550" in line for line in lines), lines


def test_the_offline_reference_has_the_simulators_limits():
    """``up``'s offline reference runs with the simulator's parameters as the graph does: its torque_limit saturates
    the law and its envelope stops the run (a parameter file that narrows either must not leave the reference on the
    defaults)."""
    from fliptail_control.app.config import load_parameters
    from fliptail_control.app.offline_reference import offline_run
    from fliptail_sim import wire

    settings = load_parameters(PARAMS, wire.DESIGNER_NODE)
    sim = load_parameters(PARAMS, wire.SIMULATOR_NODE)
    tr, _ = offline_run(settings, sim, 2.0)
    assert 0.02 < abs(tr.tau).max() < sim["torque_limit"]  # the default gait: never saturated
    tr, _ = offline_run(settings, {**sim, "torque_limit": 0.02}, 2.0)
    assert abs(tr.tau).max() == 0.02
    with pytest.raises(DivergenceError, match=r"left the envelope ±0\.3 rad"):
        offline_run(settings, {**sim, "theta_max": 0.3}, 2.0)



def test_the_monitor_drains_what_arrives_and_stops_when_it_is_quiet(monkeypatch):
    """The end of a run: the monitor keeps taking messages while they come (here a status per spin for 0.2 s, then none)
    and returns DRAIN_QUIET after the last one, long before DRAIN_LONGEST; a queue that never falls quiet ends at
    DRAIN_LONGEST. On a virtual clock that each spin advances by its timeout."""
    from fliptail_control.app import monitor as monitor_module
    from fliptail_control.app.monitor import DRAIN_LONGEST, DRAIN_QUIET, Monitor

    clock = SimpleNamespace(now=0.0)
    monkeypatch.setattr(monitor_module, "time", SimpleNamespace(monotonic=lambda: clock.now))

    def drained(arrivals_for: float) -> tuple[int, float]:
        m = Monitor.__new__(Monitor)  # the drain's logic only: no ROS node
        m.status, m.design = SimpleNamespace(count=0), SimpleNamespace(count=0)
        start = clock.now

        def spin_once(timeout: float = 0.05) -> None:
            clock.now += timeout
            if clock.now - start < arrivals_for:
                m.status.count += 1

        m.spin_once = spin_once  # type: ignore[method-assign]
        m.drain()
        return m.status.count, clock.now - start

    taken, took = drained(0.2)
    assert taken in (9, 10)  # one per 0.02 s spin while they came (the clock sums 0.02 s steps: 0.2 may fall short)
    assert took == pytest.approx(0.2 + DRAIN_QUIET, abs=0.03) and took < DRAIN_LONGEST
    _, took = drained(10.0)
    assert took == pytest.approx(DRAIN_LONGEST, abs=1e-9)


@pytest.mark.parametrize(("prio", "says"), [(0, "under the default scheduler"), (20, "under SCHED_FIFO 20")])
def test_a_realtime_line_names_the_scheduler_the_simulator_ran_under(prio, says):
    from fliptail_control.app.report import realtime_text

    s = {"mode": "realtime", "rate_fraction": 1.0, "missing_share": 0.0013, "skipped": 4, "realtime_missing_limit": 0.01,
         "thread_priority": prio}
    line = realtime_text(s, 0.002)
    assert line.startswith(f"realtime at 500 Hz {says}: 100.00 % of the rate kept, 0.13 % of the steps without a command")
    assert line.endswith(": kept up")
