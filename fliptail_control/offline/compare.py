"""The comparison the paper conjectures (issue 20): law (12) beside the "standard method" at equal speed, both
measured against the least-power gait.

Every world of the robustness map (:func:`~fliptail_control.offline.robustness.make_cases`: the μ_n × κ grid and
the Monte Carlo draw) is swum twice from the same seeded state, with the speed loop on: by law (12) of the nominal
design, and by the tracking law of :mod:`~fliptail_control.theory.tracking` (the same design's natural oscillation as
a fixed command, the loop moving the command as it moves law (12)'s design). Both on the batched kernel. Per run the
robustness map's measures (:func:`~fliptail_control.offline.robustness.measure`: entrained, speed error, power,
cost of transport, torque, the gait frequency against the world's mode) and the floor: the least average power of a
harmonic gait at the speed the run swam, in the bilinear model of that world (:func:`power_floor`; for an exact
world the floor of its bilinear model), so that ``power_ratio_to_floor`` is the run's cost of transport over the
floor's at equal speed.

A third column, ``efficient``: law (12) of the efficient design (one k_c,i per motor, the natural oscillation of
least power at the target, :func:`~fliptail_control.theory.design.design_efficient`), the same speed loop on it (the
uniform k_c and α move, its k_c,i stay), over the map's grid worlds (μ_n × κ, the nominal one among them), not its
Monte Carlo draw: the draw would add half again to the run, past the 10 minutes the defaults must keep to.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np

from fliptail_control.offline.batch import simulate_batch
from fliptail_control.offline.robustness import FACTORS, Case, MapSettings, make_cases, measure, world_of
from fliptail_control.offline.twin import Twin
from fliptail_control.theory.design import Design, design_amplitude, design_efficient
from fliptail_control.theory.least_power import power_floor
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_control.theory.speed_loop import SpeedLoop
from fliptail_control.theory.tracking import BANDWIDTH_RANGE, CONTROLLERS, DEFAULT_BANDWIDTH, TrackingRule
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import random_initial_state
from fliptail_sim.validation import ConfigError, FliptailError, choice, in_range
from fliptail_sim.worlds import make_plant

__all__ = ["COLUMNS", "CompareSettings", "pairs", "run_compare", "summarize_compare"]

#: The worlds' bodies a comparison may run: the bilinear model and the exact fliptail.
MODELS = ("bilinear", "nonlinear")
#: Frequencies of the floor's first search (power_floor's default is 60): its bounded search then finds the same
#: floor to 1e-13 in the worlds tried (nominal, μ_n × 0.5, μ_t × 0.1, heavy and draggy), in half the time.
FLOOR_GRID = 20
#: A run counts as at the target speed within this relative error (the speed loop's own "on target").
AT_SPEED = 0.01
#: The comparison's columns: law (12) of the default design, tracking it, law (12) of the efficient design (grid only).
COLUMNS = (*CONTROLLERS, "efficient")


@dataclass(frozen=True)
class CompareSettings:
    """The worlds (the robustness map's settings; its ``model`` is replaced by each of ``models``), the bodies, the
    tracking bandwidth."""

    map: MapSettings
    models: tuple[str, ...] = MODELS
    bandwidth: float = DEFAULT_BANDWIDTH

    def __post_init__(self) -> None:
        if not self.models:
            raise ConfigError(f"--models needs at least one of {', '.join(MODELS)}")
        for m in self.models:
            choice("--models", m, MODELS, ConfigError)
        in_range("--tracking-bandwidth", self.bandwidth, *BANDWIDTH_RANGE, "× the gait frequency", ConfigError)

    @property
    def loops(self) -> int:
        """Closed loops run: every world, for each body, by each controller."""
        s = self.map
        grid = s.grid[0] * s.grid[1]
        return len(self.models) * (len(CONTROLLERS) * (grid + s.samples) + grid)


def _floor(body: FliptailParameters, speed: float) -> float:
    """The least-power harmonic gait's power (W) at ``speed`` in the bilinear model of ``body`` (NaN: none)."""
    if not (math.isfinite(speed) and speed > 0.0):
        return math.nan
    try:
        return power_floor(body.model(), speed, grid=FLOOR_GRID).power
    except FliptailError:
        return math.nan


def _natural_ratio(body: FliptailParameters, row: dict[str, Any], omega_design: float) -> float:
    """The gait's measured frequency over the world body's own natural frequency at the speed it swam (Lemma 3.1 for
    the world's J, μ, K(v̄); NaN when there is none): 1 is the resonance the paper conjectures to be cheap."""
    v = row["average_speed"]
    if not (math.isfinite(v) and v > 0.0 and math.isfinite(row["frequency_shift_pct"])):
        return math.nan
    try:
        natural = natural_oscillation(body.model(), v).omega
    except FliptailError:
        return math.nan
    return omega_design * (1.0 + row["frequency_shift_pct"] / 100.0) / natural


@lru_cache(maxsize=8)
def efficient_design(speed: float) -> Design:
    """The nominal body's efficient design at ``speed`` (a few seconds: made once per worker process)."""
    return design_efficient(FliptailParameters(), speed)


def column_design(column: str, speed: float) -> Design:
    """The design a column starts from: the efficient one for ``efficient``, the default (amplitude) one otherwise."""
    return efficient_design(speed) if column == "efficient" else design_amplitude(FliptailParameters(), speed)


def twin_for(controller: str, nominal: FliptailParameters, s: MapSettings) -> Twin | None:
    """The speed loop's twin for a column: law (12)'s columns have it (unless ``s.twin`` is off), tracking's not."""
    return Twin(nominal, s.control_period) if s.twin and controller != "tracking" else None


def run_chunk(cases: Sequence[Case], s: MapSettings, bandwidth: float) -> list[dict[str, Any]]:
    """Every case of the chunk in every column (:data:`COLUMNS`; ``efficient`` on the grid worlds only), the speed
    loop on, one batch each; picklable, for any executor."""
    nominal = FliptailParameters()
    bodies = [world_of(nominal, case.factors) for case in cases]
    plants = [make_plant(b, s.model) for b in bodies]
    x0s = [random_initial_state(nominal.n, case.seed) for case in cases]
    rows: list[dict[str, Any]] = []
    for controller in COLUMNS:
        which = [k for k, case in enumerate(cases) if controller != "efficient" or case.kind == "grid"]
        if not which:
            continue
        d = column_design(controller, s.target_speed)
        # law (12)'s loops search with the twin (it simulates law (12)); the tracking controller's without
        loops = [SpeedLoop.from_design(d, s.target_speed, alpha_max=s.alpha_max, guide=twin_for(controller, nominal, s))
                 for _ in which]
        tracking = TrackingRule(d.model, bandwidth) if controller == "tracking" else None
        res = simulate_batch([plants[k] for k in which], [d.law()] * len(which), [x0s[k] for k in which], s.duration,
                             s.control_period, s.control_period, list(loops), tracking=tracking)
        for j, k in enumerate(which):
            case, loop = cases[k], loops[j]
            row: dict[str, Any] = {"model": s.model, "controller": controller, "kind": case.kind, "index": case.index,
                                   "seed": case.seed, **{f"{name}_factor": case.factors[name] for name in FACTORS}}
            row.update(measure(res.trajectories[j], res.diverged_at[j], loop.design, d, bodies[k].model(), s, bodies[k]))
            row["world_natural_frequency_ratio"] = _natural_ratio(bodies[k], row, d.oscillation.omega)
            floor = _floor(bodies[k], row["average_speed"])
            row["floor_power_mw"] = 1e3 * floor
            row["power_ratio_to_floor"] = row["mean_power_mw"] / row["floor_power_mw"]
            row["at_speed"] = bool(row["entrained"] and abs(row["speed_error_pct"]) <= 100 * AT_SPEED)
            row["v_cmd"], row["kappa_eff"], row["alpha"] = loop.design.oscillation.v_o, loop.design.kappa_eff, loop.design.alpha
            row["loop_mode"] = loop.state()["mode"]
            rows.append(row)
    return rows


def run_compare(c: CompareSettings, executor: Executor, progress: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """All worlds for each body, in chunks on ``executor``; rows in (body, case, controller) order."""
    cases = make_cases(c.map)
    jobs = [(replace(c.map, model=model), cases[i : i + c.map.chunk]) for model in c.models
            for i in range(0, len(cases), c.map.chunk)]
    futures = {executor.submit(run_chunk, chunk, s, c.bandwidth): i for i, (s, chunk) in enumerate(jobs)}
    done: dict[int, list[dict[str, Any]]] = {}
    for fut in as_completed(futures):
        i = futures[fut]
        done[i] = fut.result()
        if progress is not None:
            progress(len(CONTROLLERS) * len(jobs[i][1]) + sum(1 for case in jobs[i][1] if case.kind == "grid"))
    return [row for i in range(len(jobs)) for row in done[i]]


def pairs(rows: Iterable[dict[str, Any]]) -> dict[tuple[str, str, int], dict[str, dict[str, Any]]]:
    """The rows by world ((body, kind, index)), each with its row per controller."""
    out: dict[tuple[str, str, int], dict[str, dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((r["model"], r["kind"], int(r["index"])), {})[r["controller"]] = r
    return out


def _quantiles(values: Iterable[float]) -> dict[str, float]:
    a = np.array([x for x in values if math.isfinite(x)])
    if a.size == 0:
        return {"count": 0, "median": math.nan, "p5": math.nan, "p95": math.nan, "min": math.nan, "max": math.nan}
    return {"count": int(a.size), "median": float(np.median(a)), "p5": float(np.percentile(a, 5)),
            "p95": float(np.percentile(a, 95)), "min": float(a.min()), "max": float(a.max())}


def summarize_compare(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per body and controller: counts and the distributions of the measures over the runs at the target speed; per
    body: the tracking-to-law (12) power ratio over the worlds where both swam at the target, and the nominal world."""
    out: dict[str, Any] = {}
    for model in sorted({r["model"] for r in rows}):
        mine = [r for r in rows if r["model"] == model]
        per: dict[str, Any] = {}
        for controller in COLUMNS:
            sel = [r for r in mine if r["controller"] == controller]
            ok = [r for r in sel if r["at_speed"]]
            per[controller] = {
                "runs": len(sel), "entrained": sum(1 for r in sel if r["entrained"]),
                "diverged": sum(1 for r in sel if r["diverged_at_s"] is not None), "at_speed": len(ok),
                "abs_speed_error_pct": _quantiles(abs(r["speed_error_pct"]) for r in sel),
                **{k: _quantiles(r[k] for r in ok) for k in ("mean_power_mw", "cost_of_transport",
                                                              "power_ratio_to_floor", "torque_rms_max_mnm",
                                                              "torque_peak_max_mnm", "world_natural_frequency_ratio")}}
        both = [p for p in pairs(mine).values() if all(c in p and p[c]["at_speed"] for c in CONTROLLERS)]
        ratios = [p["tracking"]["mean_power_mw"] / p["entrainment"]["mean_power_mw"] for p in both]
        nominal = [p for (_, kind, _), p in pairs(mine).items() if kind == "grid"
                   and all(abs(p[c][f"{f}_factor"] - 1.0) < 1e-12 for c in p for f in FACTORS)]
        per["tracking_over_entrainment"] = {"worlds": len(both), "power_ratio": _quantiles(ratios),
                                            "entrainment_cheaper": sum(1 for x in ratios if x > 1.0)}
        both = [p for p in pairs(mine).values() if all(c in p and p[c]["at_speed"] for c in ("entrainment", "efficient"))]
        ratios = [p["efficient"]["mean_power_mw"] / p["entrainment"]["mean_power_mw"] for p in both]
        per["efficient_over_entrainment"] = {"worlds": len(both), "power_ratio": _quantiles(ratios),
                                             "efficient_cheaper": sum(1 for x in ratios if x < 1.0)}
        per["nominal"] = nominal[0] if nominal else None
        out[model] = per
    return out
