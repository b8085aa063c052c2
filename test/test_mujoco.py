"""The fliptail in MuJoCo (fliptail_sim/mujoco_world.py), cross-checked against our exact body.

With the paper's water (``fluid: rft``) and the paper's head (``head: slide``) MuJoCo's multibody dynamics and
RK4 must give what NonlinearFliptail gives: the two share no code (MuJoCo's own kinematics, mass matrix and
Jacobians against our Lagrangian derivation), only the physics. Tolerance: both integrate with RK4 at the same
1 ms step, so they differ by MuJoCo's head mass (2.5e-9 of the body's) and by rounding: 1e-6 on states of order
one (measured ~1e-8 over 10 s) leaves a factor of 100 and catches any modelling difference (a wrong inertia or a
missing drag moment is ~1e-2 within a second).
"""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco  # a dependency (requirements.txt, package.xml): never skipped
import numpy as np
import pytest

from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.design import design_amplitude
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.mujoco_options import MujocoOptions
from fliptail_sim.mujoco_world import MujocoPlant, mjcf
from fliptail_sim.plant import random_initial_state
from fliptail_sim.validation import ConfigError
from fliptail_sim.worlds import hand_over, make_plant

TOL = 1e-6
BODIES = [FliptailParameters(n=3), FliptailParameters(n=5), FliptailParameters(n=5, mu_t=0.0)]
IDS = ["n3", "n5", "n5-mu_t0"]


def test_the_mjcf_is_the_body_of_section_v_a():
    p = FliptailParameters(n=4, m_o=0.03, l_o=0.06, kappa=3.0)
    m = mujoco.MjModel.from_xml_string(mjcf(p))
    # a motor per joint, then the rft water: three dampers on every link's centre (tangent, normal, rotation)
    assert m.nu == 2 * p.n + 3 * 2 * p.n and m.nv == 1 + 2 * p.n and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    motors = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{c}_motor{i + 1}") for c in "ab" for i in range(p.n)]
    assert motors == list(range(2 * p.n))
    links = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{c}{i + 1}") for c in "ab" for i in range(p.n)]
    assert np.allclose(m.body_mass[links], p.m_o, rtol=0, atol=1e-15)
    assert np.allclose(m.body_inertia[links, 2], p.m_o * p.l_o**2 / 3, rtol=1e-12)  # about the centre, joint axis
    assert np.allclose(m.body_ipos[links, 0], -p.l_o) and np.allclose(m.jnt_stiffness[1:], 2.5e-4 * p.kappa)
    head = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "head")
    assert m.body_mass[head] / m.body_mass.sum() < 1e-8
    assert np.all(m.jnt_axis[1 : 1 + p.n, 2] == -1) and np.all(m.jnt_axis[1 + p.n :, 2] == 1)  # mirror chains


@pytest.mark.parametrize("p", BODIES, ids=IDS)
def test_forward_dynamics_agree_with_the_exact_body(p):
    mj, ex = make_plant(p, "mujoco"), make_plant(p, "nonlinear")
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = random_initial_state(p.n, rng, scale=0.4)
        tau = rng.normal(0.0, 0.02, p.n)
        a, b = mj.derivative(x, tau), ex.derivative(x, tau)
        assert np.allclose(a, b, rtol=1e-6, atol=1e-6 * np.abs(b).max()), np.abs(a - b).max()


@pytest.mark.parametrize("p", BODIES, ids=IDS)
def test_open_loop_body_agrees_with_the_exact_body_over_10_s(p):
    """A travelling wave of joint torques, held over 5 ms periods, 10 s at a 1 ms step: the body swims (|θ| up to
    about 1 rad). A drive twice as strong spins links through ±π, a chaotic motion in which any two integrators
    part exponentially (1e-4 after 10 s from 1e-12 differences): that would test the motion, not the models."""
    mj, ex = make_plant(p, "mujoco"), make_plant(p, "nonlinear")
    x_m = x_e = random_initial_state(p.n, 0)
    worst = 0.0
    for k in range(2000):
        t = 0.005 * k
        tau = 0.005 * np.sin(5.0 * t - np.arange(p.n) * 1.2) * np.linspace(1.0, 0.3, p.n)
        x_m, x_e = mj.advance(x_m, tau, 0.005, 0.001), ex.advance(x_e, tau, 0.005, 0.001)
        worst = max(worst, float(np.abs(x_m - x_e).max()))
    assert worst < TOL, worst
    assert x_e[2 * p.n + 1] > 0.5  # it swam forward, so the head's velocity was checked at a real speed


@pytest.mark.parametrize("p", BODIES, ids=IDS)
def test_law_12_closed_loop_agrees_with_the_exact_body_over_10_s(p):
    d = design_amplitude(FliptailParameters(n=p.n), 0.3 if p.n == 5 else 0.1)  # the model's design, in p's world
    x0 = random_initial_state(p.n, 0)
    on_mj = simulate(make_plant(p, "mujoco"), d.law(), x0, 10.0, 0.001, 0.001)
    on_ex = simulate(make_plant(p, "nonlinear"), d.law(), x0, 10.0, 0.001, 0.001)
    assert np.abs(on_mj.state - on_ex.state).max() < TOL, np.abs(on_mj.state - on_ex.state).max()
    assert np.abs(on_mj.tau - on_ex.tau).max() < TOL
    assert np.abs(on_ex.theta[-2000:]).max() > 0.3  # the gait under way, not a body at rest


@pytest.mark.parametrize("fluid", ["rft", "ellipsoid"])
def test_a_slide_head_simulates_one_chain_and_swims_as_both(fluid):
    """A slide head's plant is chain a alone on half the head; both chains, as ``fliptail mjcf`` writes them, swim
    the same closed loop to rounding (MuJoCo integrates both models: the check is its own arithmetic)."""
    p = FliptailParameters()
    d = design_amplitude(p, 0.3)
    x0 = random_initial_state(p.n, 0)
    o = MujocoOptions.from_mapping({"fluid": fluid})
    half, both = MujocoPlant(p, o), MujocoPlant(p, o, mirrored=False)
    assert half.mirrored and not both.mirrored
    assert half.model.nv == 1 + p.n and both.model.nv == 1 + 2 * p.n
    assert half.model.body_mass.sum() == pytest.approx(both.model.body_mass.sum() / 2, rel=1e-15)
    a = simulate(half, d.law(), x0, 5.0, 0.005, 0.005)
    b = simulate(both, d.law(), x0, 5.0, 0.005, 0.005)
    assert np.abs(b.theta[-400:]).max() > 0.3  # the gait under way
    assert np.abs(a.state - b.state).max() < 1e-12, np.abs(a.state - b.state).max()
    assert both.asymmetry() < 1e-12 and half.asymmetry() == 0.0
    with pytest.raises(ConfigError, match="only a slide head"):
        mjcf(p, MujocoOptions.from_mapping({"head": "planar"}), mirrored=True)


def test_planar_head_swims_the_slide_heads_gait_while_the_gait_is_symmetric():
    """Free in x, y and yaw, a mirror-symmetric drive keeps the head on its line: the y forces and the moments of the
    two chains cancel, so the planar body swims the slide body's gait (up to the head's yaw inertia, which the
    symmetric gait never uses); pose() and drift() read the head's y and yaw."""
    p = FliptailParameters()
    d = design_amplitude(p, 0.3)
    x0 = random_initial_state(p.n, 0)
    planar = make_plant(p, "mujoco", {"head": "planar"})
    a = simulate(planar, d.law(), x0, 5.0, 0.005, 0.005)
    b = simulate(make_plant(p, "mujoco"), d.law(), x0, 5.0, 0.005, 0.005)
    assert np.abs(a.state - b.state).max() < 1e-9
    assert isinstance(planar, MujocoPlant)
    x, y, yaw = planar.pose()
    assert x == pytest.approx(b.state[-1, -1], abs=1e-9) and abs(y) < 1e-9 and abs(yaw) < 1e-9
    assert planar.asymmetry() < 1e-12
    drift = planar.drift(200)
    assert abs(drift["lateral_m"]) < 1e-9 and abs(drift["heading_change_deg"]) < 1e-9


def test_an_asymmetric_planar_body_turns():
    """A planar head is really free: driving only chain a (chain b's motors off) turns the head."""
    p = FliptailParameters()
    plant = make_plant(p, "mujoco", {"head": "planar"})
    assert isinstance(plant, MujocoPlant)
    x = random_initial_state(p.n, 0)
    x = plant.advance(x, np.zeros(p.n), 0.005, 0.005)
    plant.data.ctrl[p.n : 2 * p.n] = 0.0
    plant.data.ctrl[: p.n] = 0.02
    plant.mujoco.mj_step(plant.model, plant.data, nstep=200)
    assert abs(plant.data.qpos[2]) > 1e-3  # yaw


def test_ellipsoid_water_is_mujocos_and_the_head_feels_none():
    p = FliptailParameters()
    plant = make_plant(p, "mujoco", {"fluid": "ellipsoid", "head": "planar"})
    assert isinstance(plant, MujocoPlant)
    m = plant.model
    assert m.opt.density == 1000.0 and m.opt.viscosity == pytest.approx(8.9e-4)
    links = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"a_link{i + 1}") for i in range(p.n)]
    assert np.all(m.geom_fluid[links, 0] == 1.0) and np.allclose(m.geom_size[links], [p.l_o, 0.005, 0.02])
    # the head still: no water on it (a body without an ellipsoid geom would get MuJoCo's inertia-box drag)
    x = np.zeros(2 * p.n + 2)
    x[2 * p.n] = 0.2
    plant.derivative(x, np.zeros(p.n))
    d = plant._scratch
    # straight, the body moving along its axis: only the links' slender and blunt drag, along x
    assert d.qfrc_passive[0] < 0 and abs(d.qfrc_passive[1]) < 1e-12 and abs(d.qfrc_passive[2]) < 1e-12
    rft = make_plant(p, "mujoco")
    assert isinstance(rft, MujocoPlant) and rft.model.opt.density == 0 and rft.model.opt.viscosity == 0


def test_a_changed_world_continues_from_the_full_mujoco_state():
    p = FliptailParameters()
    first = make_plant(p, "mujoco", {"head": "planar"})
    x = first.advance(random_initial_state(p.n, 0), np.full(p.n, 0.01), 0.5, 0.005)
    assert isinstance(first, MujocoPlant)
    first.data.qpos[1] = 0.003  # a lateral offset the stack's state does not hold
    second = hand_over(first, make_plant(replace(p, mu_n=0.6), "mujoco", {"head": "planar"}))
    assert isinstance(second, MujocoPlant)
    second.advance(x, np.zeros(p.n), 0.005, 0.005)
    assert second.pose()[1] == pytest.approx(0.003, abs=1e-4)
    fresh = make_plant(replace(p, mu_n=0.6), "mujoco", {"head": "planar"})
    fresh.advance(x, np.zeros(p.n), 0.005, 0.005)
    assert isinstance(fresh, MujocoPlant) and abs(fresh.pose()[1]) < 1e-12


def test_bad_options_are_refused_with_what_is_allowed():
    with pytest.raises(ConfigError, match="fluid must be one of 'rft', 'ellipsoid'"):
        MujocoOptions(fluid="water")
    with pytest.raises(ConfigError, match="head must be one of 'slide', 'planar'"):
        MujocoOptions(head="free")
    with pytest.raises(ConfigError, match="link_width"):
        MujocoOptions(link_width=0.0)
    with pytest.raises(ConfigError, match="model mujoco"):
        make_plant(FliptailParameters(), "bilinear", {"fluid": "ellipsoid"})
    plant = make_plant(FliptailParameters(), "mujoco")
    with pytest.raises(ConfigError, match="12 entries"):
        plant.advance(np.zeros(5), np.zeros(5), 0.005, 0.005)
    with pytest.raises(ConfigError, match="5 entries"):
        plant.advance(np.zeros(12), np.zeros(3), 0.005, 0.005)


def test_world_spec_and_mjcf_command(tmp_path, capsys):
    from fliptail_control.app.config import mujoco_options, parse_world
    from fliptail_control.cli import main

    w = parse_world("model=mujoco,fluid=ellipsoid,head=planar,link_width=0.05")
    assert mujoco_options(w, "mujoco") == {**MujocoOptions().as_dict(), "fluid": "ellipsoid", "head": "planar",
                                           "link_width": 0.05}
    with pytest.raises(ConfigError, match="give model=mujoco"):
        mujoco_options(parse_world("fluid=ellipsoid"), "bilinear")
    with pytest.raises(ConfigError, match="--world head must be one of slide, planar"):
        parse_world("model=mujoco,head=wobbly")
    out = tmp_path / "fliptail.xml"
    assert main(["mjcf", "--out", str(out), "--world", "fluid=ellipsoid,head=planar"]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nv == 3 + 10 and m.opt.density == 1000.0
    assert "mujoco.viewer" in capsys.readouterr().out
    assert main(["mjcf", "--out", str(out)]) == 2  # exists: refused, not overwritten
    assert math.isclose(mujoco.MjModel.from_xml_path(str(out)).opt.density, 1000.0)
    # the rft water is in the file, not in this process: MuJoCo alone, from the file, gives the paper's drag.
    # Straight body, head at v along x: every link's centre moves along its axis, f_t = −μ_t v on each of 2n links;
    # turning chain a's first hinge at rate w, the straight chain a turns rigidly about it: link k's centre moves across
    # the link at (2k − 1) l_o w (normal drag, arm (2k − 1) l_o) and the link turns at w (the moment μ_n l_o² w/3), so
    # the hinge feels −μ_n l_o² w Σ_k [(2k − 1)² + 1/3]
    rft = tmp_path / "rft.xml"
    p = FliptailParameters()
    assert main(["mjcf", "--out", str(rft)]) == 0
    m = mujoco.MjModel.from_xml_path(str(rft))
    d = mujoco.MjData(m)
    d.qvel[0] = 0.16
    mujoco.mj_forward(m, d)
    assert d.qfrc_actuator[0] == pytest.approx(-2 * p.n * p.mu_t * 0.16, rel=1e-12)
    d.qvel[:] = 0.0
    d.qvel[1] = w = 0.7
    mujoco.mj_forward(m, d)
    expected = -p.mu_n * p.l_o**2 * w * sum((2 * k - 1) ** 2 + 1 / 3 for k in range(1, p.n + 1))
    assert d.qfrc_actuator[1] == pytest.approx(expected, rel=1e-12)


def test_an_unstable_mujoco_step_is_a_divergence_not_a_silent_restart():
    """MuJoCo restarts an unstable simulation from rest and steps on; the plant hands the envelope a non-finite
    state instead (here a 1e6 rad/s joint rate with a 5 ms step)."""
    from fliptail_sim.validation import DivergenceError

    p = FliptailParameters()
    plant = make_plant(p, "mujoco", {"fluid": "ellipsoid"})
    x = random_initial_state(p.n, 0)
    x[p.n] = 1e6
    out = plant.advance(x, np.zeros(p.n), 0.005, 0.005)
    assert isinstance(plant, MujocoPlant) and plant.unstable_dof is not None and not np.isfinite(out).all()
    d = design_amplitude(p, 0.3)
    with pytest.raises(DivergenceError, match=r"at t = 0\.0050 s"):
        simulate(make_plant(p, "mujoco", {"fluid": "ellipsoid"}), d.law(), x, 1.0, 0.005, 0.005)


def test_robustness_and_reach_on_mujoco_rft_are_the_exact_bodys():
    """The map and the reach of the exact body, cell for cell, through MuJoCo (each run its own plant, the batch
    running them one by one): the same physics gives the same speeds, errors and energies. The worlds are near the
    model, where every run entrains: in the slow worlds of μ_n × 0.5 the loop's search is still moving after 20 s
    and 1e-8 differences part the two by 1e-3, a check of that transient's sensitivity, not of the plants."""
    from fliptail_control.offline.reach import ReachSettings, reach_map
    from fliptail_control.offline.robustness import MapSettings, make_cases, run_chunk

    rows = {}
    for model in ("nonlinear", "mujoco"):
        s = MapSettings(grid=(1, 2), samples=0, duration=20.0, model=model, ranges={"mu_n": (0.9, 1.1),
                                                                                     "kappa": (0.9, 1.1)})
        rows[model] = run_chunk(make_cases(s), s)
    assert len(rows["mujoco"]) == 4 and all(r["entrained"] for r in rows["nonlinear"])
    for a, b in zip(rows["nonlinear"], rows["mujoco"], strict=True):
        for key in ("average_speed", "worst_amplitude_error_pct", "mean_power_mw", "v_cmd"):
            assert b[key] == pytest.approx(a[key], rel=1e-6, abs=1e-9), key
    p = FliptailParameters()
    maps = {m: reach_map(p, p, ReachSettings(grid=(2, 2), duration=15.0, model=m)) for m in ("nonlinear", "mujoco")}
    # (κ_eff 1, α 1.8 rad) coils: clipped joint by joint both bodies left the envelope (6.80 s, 6.61 s); with the
    # controller's command limit the exact body stays in for 15 s, MuJoCo leaves at 8.0 s. A run that chaotic parts
    # the two from 1e-9 a step; every other cell must agree
    swum = 0
    for a, b in zip(maps["nonlinear"].cells, maps["mujoco"].cells, strict=True):
        if (a.kappa_eff, a.alpha) == (1.0, 1.8):
            continue
        assert (a.diverged_at_s is None) == (b.diverged_at_s is None)
        assert b.speed == pytest.approx(a.speed, rel=1e-6, nan_ok=True)
        swum += math.isfinite(b.speed)
    assert swum >= 1
    assert any(c.diverged_at_s is not None for c in maps["mujoco"].cells)  # the one-by-one path reports it too
    with pytest.raises(ConfigError, match="need --model mujoco"):
        MapSettings(model="nonlinear", mujoco={"fluid": "ellipsoid"})


def test_the_speed_loop_in_mujocos_water_says_how_fast_it_swims():
    """Law (12) with the speed loop in MuJoCo's ellipsoid water (slide head, 40 s, 200 Hz): the water drags far harder
    along a link than the paper's μ_t, so 0.3 m/s is out of reach. The loop climbs the amplitude knob, by at most
    MAX_ALPHA_STEP an update, to its path's fast end, and says so; the speed it reports is what the body swims there
    (the last 10 periods' mean of the run, to 2 %). The graph test runs the planar head's first 20 s of the climb."""
    from fliptail_control.analysis.steady_state import whole_cycle_mean
    from fliptail_control.theory.speed_loop import MAX_ALPHA_STEP, SpeedLoop

    p = FliptailParameters()
    d = design_amplitude(p, 0.3)
    loop = SpeedLoop.from_design(d, 0.3, alpha_max=3.0)
    tr = simulate(make_plant(p, "mujoco", {"fluid": "ellipsoid"}), d.law(), random_initial_state(p.n, 0), 40.0,
                  0.005, 0.005, speed_loop=loop)
    st = loop.state()
    assert st["saturated"] == "high" and not st["on_target"] and "out of reach" in st["message"], st
    assert loop.design.alpha == pytest.approx(loop.path.high.alpha)
    alphas = np.array([d.alpha] + [e.alpha for e in tr.loop])
    assert alphas.size > 10 and np.diff(alphas).max() <= MAX_ALPHA_STEP + 1e-9, alphas
    swum = whole_cycle_mean(tr.t, tr.v, loop.period, 10)
    assert st["reachable_speed"] == pytest.approx(swum, rel=0.02) and swum < 0.2
