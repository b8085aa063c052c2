"""The robustness map of the entrained gait (issue 13): the nominal design's law (12) in worlds that are not its
model, with the speed loop off and on.

Worlds: a grid over μ_n × κ (the heatmaps; μ_t and m_o nominal) and a Monte Carlo draw over μ_n, μ_t, κ and m_o
together, each factor uniform in its range (defaults: μ_n × 0.5…1.5, μ_t × 0…3, κ and m_o × 0.7…1.3), each case
from its own seeded random initial state. Every case runs twice, the loop off and on, on the batched kernel
(:mod:`fliptail_control.offline.batch`); the cases go out in chunks to a ``concurrent.futures`` executor (local
processes, or a Dask distributed cluster's).

Per run: whether it entrains, the speed error against the target, the frequency shift against the design, the
worst joint amplitude and phase error against the design in force at the end, and the same shape measured against
the mode law (12) leaves in that world (:mod:`fliptail_control.theory.mismatch`: the design's mode continued to
the world's J, μ, K_o, Λ at the measured mean speed). Far from the model the shape is far from the design's (the
law cancels the model's skew Λ, not the world's); the second comparison says whether that is the predicted mode
(a few degrees) or something the mean-value picture misses. With ``model="nonlinear"`` the worlds are exact
fliptails (:mod:`fliptail_sim.nonlinear`) and the predicted mode is that of their bilinear model. **Entrained** means: the run did not
leave the envelope, and over the last ``check_cycles`` gait cycles (θ_n's upward zero crossings) the period and
the amplitude of θ_n change by less than ``tolerance`` (relative) from cycle to cycle.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fliptail_control.analysis.energy import body_energy
from fliptail_control.analysis.figures import FigureInfo
from fliptail_control.analysis.steady_state import steady_profile, whole_cycle_mean
from fliptail_control.offline.batch import simulate_batch
from fliptail_control.offline.closed_loop import Trajectory
from fliptail_control.offline.twin import Twin
from fliptail_control.theory.design import Design, design_amplitude
from fliptail_control.theory.identification import WorldEstimator
from fliptail_control.theory.mismatch import world_mode
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_control.theory.world_design import IDENTIFY_HORIZON, checked_priority
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.model import LocomotorModel
from fliptail_sim.plant import random_initial_state
from fliptail_sim.validation import ConfigError, FliptailError, choice, in_range, integer
from fliptail_sim.worlds import MODELS, make_plant

#: what a world may differ in, and the default ranges of the factor on the nominal value
FACTORS = ("mu_n", "mu_t", "kappa", "m_o")
DEFAULT_RANGES: dict[str, tuple[float, float]] = {"mu_n": (0.5, 1.5), "mu_t": (0.0, 3.0), "kappa": (0.7, 1.3),
                                                  "m_o": (0.7, 1.3)}


@dataclass(frozen=True)
class MapSettings:
    """What a robustness map runs (the nominal design is the package's default unless given)."""

    target_speed: float = 0.3
    duration: float = 60.0
    control_period: float = 5e-3
    grid: tuple[int, int] = (9, 9)  # μ_n × κ points
    samples: int = 419  # Monte Carlo worlds
    seed: int = 0
    ranges: dict[str, tuple[float, float]] = field(default_factory=lambda: dict(DEFAULT_RANGES))
    tolerance: float = 0.005
    check_cycles: int = 5
    chunk: int = 20
    model: str = "bilinear"  # the worlds' body: "bilinear" (1)-(2), "nonlinear" (the exact fliptail) or "mujoco"
    mujoco: dict[str, Any] | None = None  # a MuJoCo world's options (MujocoOptions by name; model mujoco only)
    alpha_max: float = 3.0  # the largest amplitude the speed loop may command (the designer's alpha_max)
    identify: bool = False  # the loop identifies the world and designs for it (theory/world_design.py)
    identify_priority: str = "speed"  # where the identified body's path does not reach the target (PRIORITIES)
    twin: bool = True  # a search for the world's fastest gait swims the identified world's twin's guess first

    def __post_init__(self) -> None:
        in_range("target speed", self.target_speed, 0.0, 10.0, "m/s", ConfigError, lo_open=True)
        in_range("--duration", self.duration, 5.0, 1e4, "s", ConfigError)
        in_range("control period", self.control_period, 1e-4, 0.1, "s", ConfigError)
        for k in self.grid:
            integer("--grid", k, 1, 100, ConfigError)
        integer("--samples", self.samples, 0, 10**6, ConfigError)
        integer("--seed", self.seed, 0, 2**31 - 1, ConfigError)
        for name, pair in self.ranges.items():
            if name not in FACTORS:
                raise ConfigError(f"a range names {name}; ranges may be given for {', '.join(FACTORS)}")
            items = list(pair)
            if len(items) != 2:
                raise ConfigError(f"the {name} range must be two factors (low, high), got {items!r}")
            lo, hi = (in_range(f"the {name} range", x, 0.0, 100.0, "", ConfigError, lo_open=name != "mu_t") for x in items)
            if lo > hi:
                raise ConfigError(f"the {name} range must be increasing (low ≤ high), got ({lo:g}, {hi:g})")
        in_range("--tolerance", self.tolerance, 0.0, 1.0, "", ConfigError, lo_open=True)
        integer("check cycles", self.check_cycles, 2, 100, ConfigError)
        integer("--chunk", self.chunk, 1, 10000, ConfigError)
        choice("--model", self.model, MODELS, ConfigError)
        if self.mujoco and self.model != "mujoco":
            raise ConfigError("MuJoCo world options need --model mujoco")
        in_range("--alpha-max", self.alpha_max, 0.01, 10.0, "rad", ConfigError)
        checked_priority(self.identify_priority, self.identify)

    @property
    def loops(self) -> int:
        """How many closed loops the map runs (every case twice: loop off and on)."""
        return 2 * (self.grid[0] * self.grid[1] + self.samples)


@dataclass(frozen=True)
class Case:
    """One world of the map: its factors on the nominal body and its seed."""
    kind: str  # "grid" or "monte_carlo"
    index: int
    factors: dict[str, float]
    seed: int


#: How the report names the worlds' body.
WORLD_WORDS = {"bilinear": "bilinear model (1)-(2)", "nonlinear": "exact nonlinear fliptail",
               "mujoco": "fliptail in MuJoCo"}


def _loop_words(s: MapSettings) -> str:
    """What the speed loop knows of its world, for the report."""
    known = (f", identifies the world and designs for it (priority {s.identify_priority})" if s.identify
             else ", designs for the model")
    return known + (", and its search for a world's fastest gait swims the twin's guess first" if s.twin else
                    ", and its search for a world's fastest gait measures without the twin")


def _water(s: MapSettings) -> str:
    """A MuJoCo map's water and head, for the report (nothing for our own bodies)."""
    if s.model != "mujoco":
        return ""
    o = {"fluid": "rft", "head": "slide", **(s.mujoco or {})}
    return f" ({o['fluid']} water, {o['head']} head)"


def make_cases(s: MapSettings) -> list[Case]:
    """The grid (μ_n × κ, the others nominal) and then the Monte Carlo draw (numpy's PCG64 from ``seed``)."""
    cases: list[Case] = []
    r = {**DEFAULT_RANGES, **s.ranges}
    for i, fn in enumerate(np.linspace(*r["mu_n"], s.grid[0])):
        for j, fk in enumerate(np.linspace(*r["kappa"], s.grid[1])):
            cases.append(Case("grid", i * s.grid[1] + j, {"mu_n": float(fn), "mu_t": 1.0, "kappa": float(fk), "m_o": 1.0},
                              s.seed + len(cases)))
    rng = np.random.default_rng(s.seed)
    for k in range(s.samples):
        draw = {name: float(rng.uniform(*r[name])) for name in FACTORS}
        cases.append(Case("monte_carlo", k, draw, s.seed + len(cases)))
    return cases


def world_of(nominal: FliptailParameters, factors: dict[str, float]) -> FliptailParameters:
    """The nominal body with each parameter scaled by its factor."""
    values = {k: getattr(nominal, k) for k in nominal.FIELDS}
    for name, f in factors.items():
        values[name] = values[name] * f
    return FliptailParameters.from_mapping(values)


def entrained(tr: Trajectory, n: int, tolerance: float, cycles: int) -> tuple[bool, float]:
    """The criterion of the module docstring; also the measured gait frequency (rad/s, NaN if none)."""
    t, q = tr.t, tr.theta[:, n - 1]
    k = np.nonzero((q[:-1] < 0) & (q[1:] >= 0))[0]
    if k.size < cycles + 2:
        return False, math.nan
    tc = t[k] - q[k] * (t[k + 1] - t[k]) / (q[k + 1] - q[k])
    periods = np.diff(tc)[-cycles:]
    amps = np.array([0.5 * np.ptp(q[a : b + 1]) for a, b in zip(k[-cycles - 1 : -1], k[-cycles:], strict=True)])
    steady = bool(np.all(np.abs(np.diff(periods)) <= tolerance * periods[1:])
                  and np.all(np.abs(np.diff(amps)) <= tolerance * amps[1:]))
    return steady, float(2 * math.pi / periods.mean())


#: the columns of a run's measurement (NaN when it diverged or was too short to measure)
MEASURES = ("average_speed", "speed_error_pct", "frequency_shift_pct", "worst_amplitude_error_pct",
            "worst_phase_error_deg", "world_mode_frequency_error_pct", "world_mode_worst_shape_error_pct",
            "world_mode_worst_phase_error_deg", "mean_power_mw", "cost_of_transport", "cost_of_transport_j_per_m",
            "torque_rms_max_mnm", "torque_peak_max_mnm")


def measure(tr: Trajectory, diverged: float | None, final: Design, nominal: Design, world: LocomotorModel,
             s: MapSettings, body: FliptailParameters) -> dict[str, Any]:
    """One run's :data:`MEASURES` (with ``entrained`` and ``diverged_at_s``): against the design in force at its end
    (``final``), the nominal design's frequency, the world's model (the mode law (12) leaves in it) and body (the
    energy); NaN where the run diverged or could not be measured."""
    n = nominal.body.n
    row: dict[str, Any] = {"entrained": False, "diverged_at_s": diverged, **dict.fromkeys(MEASURES, math.nan)}
    if diverged is not None:
        return row
    ok, omega = entrained(tr, n, s.tolerance, s.check_cycles)
    row["entrained"] = ok and math.isfinite(omega)
    osc = final.oscillation
    try:
        prof = steady_profile(tr.t, tr.theta, osc.omega, 10, osc.amplitudes, osc.phases)
    except FliptailError:
        return row
    assert prof.amplitude_error_pct is not None and prof.phase_error_deg is not None
    v = whole_cycle_mean(tr.t, tr.v, 2 * math.pi / prof.omega, 10)
    row.update(average_speed=v, speed_error_pct=100 * (v / s.target_speed - 1),
               frequency_shift_pct=100 * (prof.omega / nominal.oscillation.omega - 1),
               worst_amplitude_error_pct=float(np.max(np.abs(prof.amplitude_error_pct))),
               worst_phase_error_deg=float(np.max(np.abs(prof.phase_error_deg))))
    e = body_energy(body, tr.t, tr.theta, tr.tau, tr.x, 2 * math.pi / prof.omega)  # the last 10 gait periods
    row.update(mean_power_mw=1e3 * e.mean_power_w, cost_of_transport=e.cost_of_transport,
               cost_of_transport_j_per_m=e.cost_of_transport_j_per_m, torque_rms_max_mnm=1e3 * max(e.torque_rms),
               torque_peak_max_mnm=1e3 * max(e.torque_peak))
    try:
        mode = world_mode(world, final.model, osc.v_o, final.k_c, v, osc.omega, osc.rho_o, k_c_motor=final.k_c_motor)
    except FliptailError:
        return row
    fit = prof.fit
    shape = 100 * (fit.amplitudes / fit.amplitudes[-1] / mode.amplitude_ratios - 1)
    phase = np.degrees(np.angle(np.exp(1j * (fit.phases - mode.phases))))
    row.update(world_mode_frequency_error_pct=100 * (prof.omega / mode.omega - 1),
               world_mode_worst_shape_error_pct=float(np.max(np.abs(shape[:-1]))),
               world_mode_worst_phase_error_deg=float(np.max(np.abs(phase))))
    return row


def run_chunk(cases: Sequence[Case], s: MapSettings) -> list[dict[str, Any]]:
    """Every case of the chunk twice (loop off, loop on) in one batch; picklable, for any executor."""
    nominal_body = FliptailParameters()
    d = design_amplitude(nominal_body, s.target_speed)
    plants, laws, x0s, loops = [], [], [], []
    worlds, bodies = [], []
    for case in cases:
        body = world_of(nominal_body, case.factors)
        bodies.append(body)
        model = body.model()
        shared = make_plant(body, s.model, s.mujoco)
        worlds.append(model)
        x0 = random_initial_state(nominal_body.n, case.seed)
        for loop_on in (False, True):
            # a MuJoCo plant holds state beyond the stack's: each run its own (the batch runs them one by one)
            plants.append(make_plant(body, s.model, s.mujoco) if s.model == "mujoco" and loop_on else shared)
            laws.append(d.law())
            x0s.append(x0)
            estimator = WorldEstimator(nominal_body, horizon=IDENTIFY_HORIZON) if loop_on and s.identify else None
            guide = Twin(nominal_body, s.control_period) if loop_on and s.twin else None
            loops.append(SpeedLoop.from_design(d, s.target_speed, alpha_max=s.alpha_max, estimator=estimator, guide=guide,
                                               priority=s.identify_priority) if loop_on else None)
    res = simulate_batch(plants, laws, x0s, s.duration, s.control_period, s.control_period, loops)
    rows = []
    for k, case in enumerate(cases):
        for m, loop_on in enumerate((False, True)):
            b = 2 * k + m
            loop = loops[b]
            final = loop.design if loop is not None else d
            row = {"kind": case.kind, "index": case.index, "speed_loop": loop_on, "seed": case.seed,
                   **{f"{name}_factor": case.factors[name] for name in FACTORS}}
            row.update(measure(res.trajectories[b], res.diverged_at[b], final, d, worlds[k], s, bodies[k]))
            row["v_cmd"] = final.oscillation.v_o
            state = loop.state() if loop is not None else None
            row["loop_mode"] = state["mode"] if state is not None else ""
            row["out_of_reach"] = bool(state is not None and state["saturated"] == "high" and not state["on_target"])
            row["reachable_speed"] = state["reachable_speed"] if state is not None else None
            row["designed_for"] = state["designed_for"] if state is not None else ""
            rows.append(row)
    return rows


def run_map(s: MapSettings, executor: Executor, progress: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """All cases, in chunks on ``executor``; rows in case order. ``progress`` hears how many loops each chunk ran."""
    cases = make_cases(s)
    chunks = [cases[i : i + s.chunk] for i in range(0, len(cases), s.chunk)]
    futures = {executor.submit(run_chunk, chunk, s): i for i, chunk in enumerate(chunks)}
    done: dict[int, list[dict[str, Any]]] = {}
    for fut in as_completed(futures):
        i = futures[fut]
        done[i] = fut.result()
        if progress is not None:
            progress(2 * len(chunks[i]))
    return [row for i in range(len(chunks)) for row in done[i]]


# ---------------------------------------------------------------------------- summary and files

def error_stats(values: Iterable[float]) -> dict[str, float]:
    """Median, p95 and max of the absolute values, min and max, over the finite ``values`` (NaN when none)."""
    a = np.array([x for x in values if math.isfinite(x)])
    if a.size == 0:
        return {"median_abs": math.nan, "p95_abs": math.nan, "max_abs": math.nan, "min": math.nan, "max": math.nan}
    return {"median_abs": float(np.median(np.abs(a))), "p95_abs": float(np.percentile(np.abs(a), 95)),
            "max_abs": float(np.max(np.abs(a))), "min": float(a.min()), "max": float(a.max())}


#: A run of the loop that is not reported out of reach is on target when its speed error is at most this (%): the
#: world-aware loop's target (issue 18: every run within 1 % of the target, or reported out of reach).
ON_TARGET_PCT = 1.0


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Entrained and diverged counts and the speed-error statistics of the map's rows, loop off and on; loop on, also
    the runs the loop reported out of reach (``out_of_reach``, of which ``searching``: still searching for the world's
    fastest gait at the end) and the speed error of the others (``reached_speed_error_pct``, and ``off_target``: how
    many of them end more than ON_TARGET_PCT off)."""
    out: dict[str, Any] = {}
    for loop_on in (False, True):
        sel = [r for r in rows if r["speed_loop"] == loop_on]
        out["loop_on" if loop_on else "loop_off"] = m = {
            "runs": len(sel), "entrained": sum(1 for r in sel if r["entrained"]),
            "diverged": sum(1 for r in sel if r["diverged_at_s"] is not None),
            "speed_error_pct": error_stats(r["speed_error_pct"] for r in sel),
            "frequency_shift_pct": error_stats(r["frequency_shift_pct"] for r in sel),
            **{name: error_stats(r[name] for r in sel) for name in MEASURES[2:]}}
        if loop_on:
            far = [r for r in sel if r["out_of_reach"]]
            near = [r for r in sel if not r["out_of_reach"]]
            m["out_of_reach"] = len(far)
            m["searching"] = sum(1 for r in far if r["loop_mode"] == "search")
            m["reached_speed_error_pct"] = error_stats(r["speed_error_pct"] for r in near)
            m["off_target"] = sum(1 for r in near if not abs(r["speed_error_pct"]) <= ON_TARGET_PCT)
    return out


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Write the map's rows as CSV."""
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)


def heatmap(path: Path, rows: Sequence[dict[str, Any]], s: MapSettings) -> FigureInfo:
    """Speed error (%) over the μ_n × κ grid, loop off beside loop on, one colour scale. A run that left the
    envelope has no speed: its cell is dark grey with a ×, not white (white is "no error" on this scale); a run that
    did not entrain is marked with a ○ on its colour."""
    import matplotlib

    from fliptail_control.analysis.figures import cell_edges, new_figure, save  # matplotlib only where a figure is drawn

    r = {**DEFAULT_RANGES, **s.ranges}
    nx, ny = s.grid
    xs, ys = np.linspace(*r["mu_n"], nx), np.linspace(*r["kappa"], ny)
    grids, marks = {}, {}
    for loop_on in (False, True):
        z = np.full((nx, ny), math.nan)
        diverged, drifting = [], []
        for row in rows:
            if row["kind"] == "grid" and row["speed_loop"] == loop_on:
                i, j = row["index"] // ny, row["index"] % ny
                z[i, j] = row["speed_error_pct"]
                if row["diverged_at_s"] is not None:
                    diverged.append((xs[i], ys[j]))
                elif not row["entrained"]:
                    drifting.append((xs[i], ys[j]))
        grids[loop_on], marks[loop_on] = z, (diverged, drifting)
    finite = np.concatenate([g[np.isfinite(g)] for g in grids.values()])
    lim = float(np.max(np.abs(finite))) if finite.size else 1.0
    cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="0.25")
    fig, axes = new_figure(1, 2, figsize=(11, 4.4))
    for ax, loop_on in zip(axes[0], (False, True), strict=True):
        im = ax.imshow(grids[loop_on].T, origin="lower", aspect="auto", cmap=cmap, vmin=-lim, vmax=lim,
                       extent=(*cell_edges(*r["mu_n"], nx), *cell_edges(*r["kappa"], ny)))
        diverged, drifting = marks[loop_on]
        if diverged:
            ax.plot(*zip(*diverged, strict=True), "x", color="white", markersize=9, linestyle="none",
                    label=f"left the envelope ({len(diverged)})")
        if drifting:
            ax.plot(*zip(*drifting, strict=True), "o", color="black", markerfacecolor="none", markersize=8,
                    linestyle="none", label=f"not entrained ({len(drifting)})")
        if diverged or drifting:
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=8, facecolor="0.6")
        ax.set_xlabel("μ_n / nominal")
        ax.set_ylabel("κ / nominal")
        ax.set_title(f"speed error, loop {'on' if loop_on else 'off'} [%]")
        fig.colorbar(im, ax=ax)
    return save(fig, path)


def write_report(path: Path, summary: dict[str, Any], s: MapSettings, floquet: dict[str, Any] | None) -> None:
    """Write the map's report.md (settings, summary, Floquet multipliers)."""
    lines = ["# Robustness of the entrained gait", "",
             f"{s.loops} closed loops of {s.duration:g} s (law sampled every {s.control_period * 1e3:g} ms): a "
             f"{s.grid[0]} × {s.grid[1]} grid over μ_n × κ and {s.samples} Monte Carlo worlds (seed {s.seed}), each "
             "with the speed loop off and on; target {:.3g} m/s, the nominal design.".format(s.target_speed), "",
             "Ranges (factor on the nominal value): " + ", ".join(f"{k} {lo:g}…{hi:g}" for k, (lo, hi) in
                                                                 {**DEFAULT_RANGES, **s.ranges}.items()) + ".",
             f"Entrained: no divergence, and over the last {s.check_cycles} gait cycles the period and the amplitude "
             f"of θ_n change by less than {100 * s.tolerance:g} % from cycle to cycle. Worlds: the "
             f"{WORLD_WORDS[s.model]}{_water(s)}; the speed loop may "
             f"command amplitudes up to α = {s.alpha_max:g} rad{_loop_words(s)}.", "",
             "Amplitude and phase errors are against the design in force at the end (worst joint); the last column "
             "measures the same shape (amplitude ratios to θ_n, phases) against the mode law (12) leaves in each "
             "world (theory/mismatch.py): the law cancels the model's skew Λ, not the world's.", "",
             "| speed loop | runs | entrained | diverged | speed error % median / p95 / max abs | frequency shift % min…max "
             "| worst amplitude error % p95 | worst phase error deg p95 | against the world's mode: shape % / phase deg "
             "p95 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for key, label in (("loop_off", "off"), ("loop_on", "on")):
        m = summary[key]
        se, fs = m["speed_error_pct"], m["frequency_shift_pct"]
        lines.append(f"| {label} | {m['runs']} | {m['entrained']} ({100 * m['entrained'] / max(1, m['runs']):.1f} %) | "
                     f"{m['diverged']} | {se['median_abs']:.3f} / {se['p95_abs']:.3f} / {se['max_abs']:.3f} | "
                     f"{fs['min']:+.2f}…{fs['max']:+.2f} | {m['worst_amplitude_error_pct']['p95_abs']:.2f} | "
                     f"{m['worst_phase_error_deg']['p95_abs']:.2f} | "
                     f"{m['world_mode_worst_shape_error_pct']['p95_abs']:.2f} / "
                     f"{m['world_mode_worst_phase_error_deg']['p95_abs']:.2f} |")
    on = summary["loop_on"]
    if "out_of_reach" in on:
        se, others = on["reached_speed_error_pct"], on["runs"] - on["out_of_reach"]
        rest = (f"the other {others}: speed error median / p95 / max abs {se['median_abs']:.3f} / {se['p95_abs']:.3f} / "
                f"{se['max_abs']:.3f} %, {on['off_target']} more than {ON_TARGET_PCT:g} % off (or with no speed)"
                if others else "no other run")
        lines += ["", f"Speed loop on: {on['out_of_reach']} runs reported the target out of reach ({on['searching']} "
                  "still searching for the world's fastest gait at the end, the others holding the fastest found or "
                  f"tracking to it); {rest}."]
    lines += ["", "Energy over the last 10 gait periods of each run that did not diverge (analysis/energy.py: net "
              "actuator power ⟨uᵀθ'⟩ of one chain, cost of transport E/(m g d) with its mass n m_o):", "",
              "| speed loop | mean power mW median / p95 / max | cost of transport median / p95 / max | J/m median | "
              "worst joint torque rms mN·m median / p95 | peak mN·m p95 |", "|---|---|---|---|---|---|"]
    for key, label in (("loop_off", "off"), ("loop_on", "on")):
        m = summary[key]
        pw, ct, tr_, tp = (m[k] for k in ("mean_power_mw", "cost_of_transport", "torque_rms_max_mnm", "torque_peak_max_mnm"))
        lines.append(f"| {label} | {pw['median_abs']:.2f} / {pw['p95_abs']:.2f} / {pw['max']:.2f} | "
                     f"{ct['median_abs']:.4f} / {ct['p95_abs']:.4f} / {ct['max']:.4f} | "
                     f"{m['cost_of_transport_j_per_m']['median_abs']:.4f} | {tr_['median_abs']:.2f} / {tr_['p95_abs']:.2f} | "
                     f"{tp['p95_abs']:.2f} |")
    if floquet:
        lines += ["", f"Floquet multipliers of the nominal case ({s.model} body): largest non-trivial |μ| "
                  + ", ".join(f"{v['largest_nontrivial_abs']:.4f} ({k})" for k, v in floquet.items()) + "."]
    lines += ["", "Files: cases.csv (every run), heatmap.png (speed error over μ_n × κ), summary.json."]
    path.write_text("\n".join(lines) + "\n")


def settings_dict(s: MapSettings) -> dict[str, Any]:
    """The map's settings as a plain dict (for the report and the JSON)."""
    return asdict(s)
