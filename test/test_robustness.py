"""Batched closed loops and the robustness map (issue 13): each batch member equals the single run of simulate()'s
Python loop (law.torque and plant.advance once per control period), bit for bit (loop off and on, worlds apart
from the model, bilinear and nonlinear bodies in one batch, members in SIMD lanes, a coarser record), a diverging
member is stopped and named while the others go on, the entrainment criterion, and `fliptail robustness` on local
processes and on a Dask local cluster."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from fliptail_control.offline.batch import simulate_batch
from fliptail_control.offline.closed_loop import Trajectory, simulate
from fliptail_control.offline.robustness import MEASURES, MapSettings, entrained, make_cases
from fliptail_control.theory.design import design_amplitude
from fliptail_control.theory.design_path import design_path
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_sim import BilinearPlant, FliptailParameters
from fliptail_sim.plant import random_initial_state
from fliptail_sim.stepping import Envelope
from fliptail_sim.validation import ConfigError, DivergenceError

D = design_amplitude(FliptailParameters(), 0.3)
WORLDS = [FliptailParameters(mu_t=0.03), FliptailParameters(mu_n=0.35, kappa=4.0), FliptailParameters(m_o=0.05)]


def _loop() -> SpeedLoop:
    path = design_path(D.body, D.alpha, D.eta, D.method, (0.5, 10.0), (min(0.1, D.alpha), max(3.0, D.alpha)))
    return SpeedLoop(path, D, 0.3)


def test_each_member_is_the_single_run():
    plants = [BilinearPlant(w.model()) for w in WORLDS] * 2
    x0s = [random_initial_state(5, s) for s in range(6)]
    loops = [None, None, None, _loop(), _loop(), _loop()]
    res = simulate_batch(plants, [D.law()] * 6, x0s, 40.0, 5e-3, 5e-3, loops)
    for b in range(6):
        single = simulate(plants[b], D.law(), x0s[b], 40.0, 5e-3, 5e-3, speed_loop=None if loops[b] is None else _loop(),
                          reference=True)
        got = res.trajectories[b]
        assert res.diverged_at[b] is None
        np.testing.assert_array_equal(got.t, single.t)
        np.testing.assert_array_equal(got.state, single.state)
        np.testing.assert_array_equal(got.tau, single.tau)
        assert got.loop == single.loop
    assert len(res.trajectories[3].loop) > 5  # the loops did move the design


def test_a_diverging_member_is_stopped_and_named_the_others_go_on():
    from fliptail_control.theory.law import EntrainmentGains, EntrainmentLaw

    g = D.gains()
    wild = EntrainmentLaw(EntrainmentGains(g.J, g.Lam, g.B, g.v_o, g.k_c, 40.0 * g.rho_o, g.omega, g.eta, g.R_dagger))
    plant = BilinearPlant(D.model)
    res = simulate_batch([plant, plant], [wild, D.law()], [random_initial_state(5, 0)] * 2, 20.0)
    assert res.diverged_at[0] is not None and res.diverged_at[0] < 20.0
    assert res.diverged_at[1] is None and res.trajectories[1].t[-1] == pytest.approx(20.0)


def test_nonlinear_members_beside_bilinear_ones_are_their_single_runs():
    from fliptail_sim.nonlinear import NonlinearFliptail

    plants = [NonlinearFliptail(FliptailParameters(mu_t=0.0)), BilinearPlant(D.model), NonlinearFliptail(WORLDS[1])]
    x0s = [random_initial_state(5, s) for s in (7, 8, 9)]
    loops = [None, None, _loop()]
    res = simulate_batch(plants, [D.law()] * 3, x0s, 10.0, 5e-3, 5e-3, loops)
    for b in range(3):
        single = simulate(plants[b], D.law(), x0s[b], 10.0, 5e-3, 5e-3, speed_loop=None if loops[b] is None else _loop(),
                          reference=True)
        np.testing.assert_array_equal(res.trajectories[b].state, single.state)
        assert res.trajectories[b].loop == single.loop


def test_batch_refusals():
    plant = BilinearPlant(D.model)
    with pytest.raises(ConfigError, match="as many laws and initial states"):
        simulate_batch([plant], [], [random_initial_state(5, 0)], 1.0)

    class Other(BilinearPlant):
        pass

    from fliptail_sim.plant import SecondOrderPlant

    class Python(SecondOrderPlant):  # a body the kernel does not know: the bilinear model's accelerations, in Python
        n = 5

        def accelerations(self, state, tau):
            return plant.accelerations(state, tau)

    odd = Python()
    with pytest.raises(ConfigError, match="need a plant each"):
        simulate_batch([odd, odd], [D.law()] * 2, [random_initial_state(5, 0)] * 2, 1.0)
    # run by the Python loop, one member after the other: each is its simulate() run, recorded every 2nd instant
    from fliptail_control.offline.closed_loop import simulate

    res = simulate_batch([odd, Python()], [D.law()] * 2, [random_initial_state(5, s) for s in (0, 1)], 1.0,
                         record_every=2)
    for s, tr in enumerate(res.trajectories):
        alone = simulate(Python(), D.law(), random_initial_state(5, s), 1.0, 5e-3, 5e-3)
        assert np.array_equal(tr.state, alone.state[::2]) and res.diverged_at[s] is None
    assert isinstance(Other(D.model), BilinearPlant)  # a subclass of a known body is that body


def test_many_bilinear_members_in_lanes_and_a_coarser_record():
    """Nineteen bilinear members (two full SIMD blocks of 8 and a padded one), one of them leaving the envelope, two
    with the speed loop (those run alone between their updates), recorded every 4th instant: every member is its
    single Python-loop run at the recorded instants, bit for bit; the diverged member ends with the state that left."""
    from fliptail_control.offline.lanes import LANES
    from fliptail_control.theory.law import EntrainmentGains, EntrainmentLaw

    assert 2 * LANES < 19 < 3 * LANES
    g = D.gains()
    wild = EntrainmentLaw(EntrainmentGains(g.J, g.Lam, g.B, g.v_o, g.k_c, 40.0 * g.rho_o, g.omega, g.eta, g.R_dagger))
    worlds = [BilinearPlant(FliptailParameters(mu_n=0.3 + 0.02 * k, kappa=4.0 + 0.1 * k).model()) for k in range(19)]
    laws = [wild if k == 5 else D.law() for k in range(19)]
    x0s = [random_initial_state(5, 20 + k) for k in range(19)]
    loops = [_loop() if k in (3, 11) else None for k in range(19)]
    res = simulate_batch(worlds, laws, x0s, 12.0, 5e-3, 5e-3, loops, record_every=4)
    for b in range(19):
        got = res.trajectories[b]
        if b == 5:
            with pytest.raises(DivergenceError) as err:
                simulate(worlds[b], laws[b], x0s[b], 12.0, 5e-3, 5e-3, reference=True)
            at = float(str(err.value).split("t = ")[1].split(" s")[0])
            assert res.diverged_at[b] == pytest.approx(at, abs=5e-5)
            assert got.t[-1] == res.diverged_at[b] and not Envelope().inside(got.state[-1], 5)
            stop = round(at / 5e-3)
            inside_records = (stop - 1) // 4 + 1  # the recorded instants before the one that left
            single = simulate(worlds[b], laws[b], x0s[b], 4 * 5e-3 * (inside_records - 1), 5e-3, 5e-3, reference=True)
            np.testing.assert_array_equal(got.state[:inside_records], single.state[::4])
            assert got.t.size == inside_records + 1
            continue
        single = simulate(worlds[b], laws[b], x0s[b], 12.0, 5e-3, 5e-3, speed_loop=None if loops[b] is None else _loop(),
                          reference=True)
        assert res.diverged_at[b] is None
        np.testing.assert_array_equal(got.t, single.t[::4])
        np.testing.assert_array_equal(got.state, single.state[::4])
        np.testing.assert_array_equal(got.tau[:-1], single.tau[:-1:4])
        assert got.loop == single.loop
    assert len(res.trajectories[3].loop) > 1


def test_record_every_must_divide_the_run():
    with pytest.raises(ConfigError, match="record_every = 7 does not divide the 200 control periods"):
        simulate_batch([BilinearPlant(D.model)], [D.law()], [random_initial_state(5, 0)], 1.0, record_every=7)
    with pytest.raises(ConfigError, match="record_every"):
        simulate_batch([BilinearPlant(D.model)], [D.law()], [random_initial_state(5, 0)], 1.0, record_every=0)


def test_heatmap_marks_runs_that_left_the_envelope_or_drift(tmp_path):
    """A diverged run has no speed error: its cell must not read as white (= no error) but carry a ×; a run that
    did not entrain carries a ○; the legend counts them."""
    from fliptail_control.offline.robustness import heatmap

    s = MapSettings(grid=(2, 2), samples=0)
    rows = []
    for loop_on in (False, True):
        for index in range(4):
            diverged = loop_on and index == 0
            rows.append({"kind": "grid", "index": index, "speed_loop": loop_on, "entrained": not diverged and index != 3,
                         "diverged_at_s": 12.5 if diverged else None,
                         "speed_error_pct": math.nan if diverged else float(index)})
    info = heatmap(tmp_path / "h.png", rows, s)
    labels = [[ln["label"] for ln in ax["lines"]] for ax in info["axes"][:2]]  # the two maps, then their colour bars
    assert labels == [["not entrained (1)"], ["left the envelope (1)", "not entrained (1)"]]


def test_the_summary_and_report_split_the_runs_the_loop_reported_out_of_reach(tmp_path):
    """Loop on, the runs reported out of reach are counted (and those still searching among them), and the speed error
    of the others is summarised apart, with how many end more than 1 % off; the report says it, and says what the
    loop knew of its world."""
    from fliptail_control.offline.robustness import summarize, write_report

    errors = [0.2, -0.5, 1.5, -30.0, -12.0, math.nan]  # the last two out of reach: one searching, one left the envelope
    modes = ["track", "track", "track", "hold", "search", "hold"]
    rows = [{"speed_loop": on, "entrained": True, "diverged_at_s": None, "speed_error_pct": e,
             "frequency_shift_pct": 0.0, "out_of_reach": on and k >= 3, "loop_mode": modes[k] if on else "",
             **{name: 0.0 for name in MEASURES[2:]}}
            for on in (False, True) for k, e in enumerate(errors)]
    on = summarize(rows)["loop_on"]
    assert (on["out_of_reach"], on["searching"], on["off_target"]) == (3, 1, 1)
    assert on["reached_speed_error_pct"]["max_abs"] == pytest.approx(1.5)
    assert on["reached_speed_error_pct"]["median_abs"] == pytest.approx(0.5)
    assert on["speed_error_pct"]["max_abs"] == pytest.approx(30.0)  # over every run, as before
    assert "out_of_reach" not in summarize(rows)["loop_off"]
    write_report(tmp_path / "r.md", summarize(rows), MapSettings(identify=True, identify_priority="shape"), None)
    text = (tmp_path / "r.md").read_text()
    assert "3 runs reported the target out of reach (1 still searching" in text
    assert "the other 3: speed error median / p95 / max abs 0.500 / 1.400 / 1.500 %, 1 more than 1 % off" in text
    assert "identifies the world and designs for it (priority shape)" in text


def test_the_entrainment_criterion():
    t = np.arange(0, 30, 5e-3)
    n = 5
    steady = np.zeros((t.size, 2 * n + 2))
    steady[:, n - 1] = np.sin(2 * math.pi * t / 1.2)
    ok, omega = entrained(Trajectory(t, steady, np.zeros((t.size, n))), n, 0.005, 5)
    assert ok and omega == pytest.approx(2 * math.pi / 1.2, rel=1e-4)
    growing = steady.copy()
    growing[:, n - 1] *= np.exp(0.02 * t)  # 2.4 % more amplitude every cycle
    assert not entrained(Trajectory(t, growing, np.zeros((t.size, n))), n, 0.005, 5)[0]
    assert entrained(Trajectory(t, growing, np.zeros((t.size, n))), n, 0.05, 5)[0]  # within a 5 % tolerance


def test_cases_cover_the_grid_then_the_draw():
    s = MapSettings(grid=(3, 2), samples=4, seed=3)
    cases = make_cases(s)
    assert [c.kind for c in cases] == ["grid"] * 6 + ["monte_carlo"] * 4
    assert {(c.factors["mu_n"], c.factors["kappa"]) for c in cases[:6]} == {(a, b) for a in (0.5, 1.0, 1.5) for b in (0.7, 1.3)}
    for c in cases[6:]:
        assert 0.5 <= c.factors["mu_n"] <= 1.5 and 0.0 <= c.factors["mu_t"] <= 3.0
        assert 0.7 <= c.factors["kappa"] <= 1.3 and 0.7 <= c.factors["m_o"] <= 1.3
    assert s.loops == 20 and MapSettings().loops >= 1000  # the default study: at least 1,000 closed loops
    with pytest.raises(ConfigError, match="ranges may be given for"):
        MapSettings(ranges={"mass": (1.0, 2.0)})


def _robustness(out, *extra, size=("--grid", "3", "3", "--samples", "3", "--duration", "45")):
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "robustness", "--out", str(out), *size, "--json", *extra],
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout), list(csv.DictReader((out / "cases.csv").open()))


def test_robustness_command_local_and_on_a_dask_cluster(tmp_path):
    doc, rows = _robustness(tmp_path / "local", "--workers", "2")
    assert len(rows) == 2 * (9 + 3)
    for f in ("cases.csv", "heatmap.png", "report.md", "summary.json"):
        assert (tmp_path / "local" / f).stat().st_size > 200
    # the nominal world (the grid's centre): entrained; loop off misses by the hold's −0.57 % (README), loop on holds
    nominal = [r for r in rows if r["kind"] == "grid" and r["index"] == "4"]
    assert {r["mu_n_factor"] for r in nominal} == {"1.0"} and {r["kappa_factor"] for r in nominal} == {"1.0"}
    off, on = sorted(nominal, key=lambda r: r["speed_loop"] == "True")
    assert off["entrained"] == "True" and on["entrained"] == "True"
    assert float(off["speed_error_pct"]) == pytest.approx(-0.57, abs=0.1)
    assert abs(float(on["speed_error_pct"])) < 0.1
    # in the model's world the gait is the design's mode, and the continued mode is the design's too
    assert float(off["world_mode_worst_phase_error_deg"]) < 0.5 and float(off["worst_phase_error_deg"]) < 0.5
    # the exact body as the worlds: the report says so, the nominal design is slower there (Table II), none diverge
    small_nl = ("--grid", "1", "1", "--mu-n", "1", "1", "--kappa", "1", "1", "--samples", "1", "--duration", "30",
                "--model", "nonlinear", "--no-floquet")
    _, nl_rows = _robustness(tmp_path / "nonlinear", "--workers", "1", size=small_nl)
    assert len(nl_rows) == 4 and "exact nonlinear fliptail" in (tmp_path / "nonlinear" / "report.md").read_text()
    nl_off = next(r for r in nl_rows if r["kind"] == "grid" and r["speed_loop"] == "False")
    assert nl_off["diverged_at_s"] == "" and float(nl_off["speed_error_pct"]) < -5
    assert doc["summary"]["loop_on"]["runs"] == 12 and doc["nominal_floquet"]["continuous"]["largest_nontrivial_abs"] < 1
    report = (tmp_path / "local" / "report.md").read_text()
    assert "| off | 12 |" in report and "designs for the model, and its search" in report
    # a smaller study on a Dask local cluster (distributed's client executor, two chunks): the rows of local processes
    from distributed import LocalCluster

    small = ("--grid", "2", "1", "--samples", "2", "--duration", "20", "--chunk", "2", "--no-floquet")
    _, local_rows = _robustness(tmp_path / "local2", "--workers", "1", size=small)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        _, dask_rows = _robustness(tmp_path / "dask", "--scheduler", cluster.scheduler_address, size=small)
    assert len(dask_rows) == 8 and dask_rows == local_rows
    # nobody at the address: refused after --scheduler-timeout (2 s here; 20 by default), and a timeout that is not
    # one is refused before anything is tried
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "robustness", "--out", str(tmp_path / "x"),
                        "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "2", "--samples", "1", "--grid", "1", "1"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "no Dask scheduler answers at tcp://127.0.0.1:9" in p.stderr, p.stderr[-2000:]
    assert time.monotonic() - t0 < 15.0  # the default 20 s would not fit
    p = subprocess.run([sys.executable, "-m", "fliptail_control.cli", "robustness", "--out", str(tmp_path / "y"),
                        "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "nan"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and "--scheduler-timeout must be a finite number in [0.1, 3600] s" in p.stderr, p.stderr[-2000:]
    assert not (tmp_path / "y" / "cases.csv").exists()
