"""How fast can this body swim here: the steady speed of fixed designs over a κ_eff × α grid in a world (Fig. 7
generalised to any world).

Each cell is the design of the model at that closed-loop stiffness κ_eff and amplitude α (its v_o is Fig. 7's
intersection, :func:`~fliptail_control.theory.design.design_at_stiffness`), law (12) of that design driving the
world from a random state, sampled at the graph's rate, with no speed loop. Its speed is the mean over whole ripple
cycles of the last 10 periods (:func:`~fliptail_control.analysis.steady_state.whole_cycle_mean`). A cell whose design
does not exist on the model, or whose run leaves the envelope, has no speed. The best cell is the world's fastest
fixed design on the designer's two knobs: the ground truth a speed loop that finds the world's best is held to.
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fliptail_control.analysis.figures import FigureInfo
from fliptail_control.analysis.steady_state import whole_cycle_mean, window_means
from fliptail_control.offline.batch import simulate_batch
from fliptail_control.offline.twin import TWIN_WANDER
from fliptail_control.theory.design import Design, design_at_stiffness
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import random_initial_state
from fliptail_sim.validation import ConfigError, FliptailError, in_range, increasing_pair, integer
from fliptail_sim.worlds import MODELS, make_plant

#: Each cell's speed is the mean over whole ripple cycles of its last REACH_PERIODS design periods, and its wander is
#: measured over as many one-period means.
REACH_PERIODS = 10

__all__ = ["ReachCell", "ReachMap", "ReachSettings", "reach_map", "write_reach"]


@dataclass(frozen=True)
class ReachSettings:
    """The grid and the runs of a reach map."""

    kappa_range: tuple[float, float] = (1.0, 10.0)
    alpha_range: tuple[float, float] = (0.6, 1.8)
    grid: tuple[int, int] = (10, 7)  # κ_eff points, α points
    duration: float = 40.0
    control_period: float = 0.005
    eta: float = 2.0
    model: str = "bilinear"
    seed: int = 0
    #: A MuJoCo world's options by name (:class:`~fliptail_sim.mujoco_world.MujocoOptions`; model mujoco only).
    options: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        increasing_pair("--kappa-range", self.kappa_range, "", ConfigError)
        increasing_pair("--alpha-range", self.alpha_range, "rad", ConfigError)
        for name, count in zip(("κ_eff", "α"), self.grid, strict=True):
            integer(f"grid points over {name}", count, 1, 100, ConfigError)
        in_range("--duration", self.duration, 5.0, 1e4, "s", ConfigError)
        in_range("control period", self.control_period, 1e-4, 0.1, "s", ConfigError)
        if self.model not in MODELS:
            raise ConfigError(f"--model must be one of {', '.join(MODELS)}, got {self.model!r}")


@dataclass(frozen=True)
class ReachCell:
    """One fixed design in the world: its knobs, its design speed on the model, and what the world swims with it."""

    kappa_eff: float
    alpha: float
    v_design: float  # NaN: no consistent design on the model here
    speed: float  # NaN: no design, or the run left the envelope or has no whole cycles
    diverged_at_s: float | None
    # the largest relative deviation of the last REACH_PERIODS one-design-period means from the speed (NaN: no speed)
    wander: float = math.nan

    @property
    def periodic(self) -> bool:
        """Whether the gait is periodic as the twin judges one: every one-period mean within TWIN_WANDER of the speed
        (the exact body in slow water has fast gaits whose one-period means wander by ±3-40 % about a steady mean)."""
        return math.isfinite(self.wander) and self.wander <= TWIN_WANDER


@dataclass(frozen=True)
class ReachMap:
    """The grid's cells and the fastest of them (None when no cell swims)."""

    settings: ReachSettings
    world: FliptailParameters
    cells: list[ReachCell] = field(default_factory=list)

    @property
    def best(self) -> ReachCell | None:
        """The cell with the highest steady speed."""
        swimming = [c for c in self.cells if math.isfinite(c.speed)]
        return max(swimming, key=lambda c: c.speed) if swimming else None

    @property
    def best_periodic(self) -> ReachCell | None:
        """The cell with the highest steady speed among the periodic gaits (:attr:`ReachCell.periodic`): the fastest
        natural oscillation the world holds, which the speed loop's search looks for."""
        periodic = [c for c in self.cells if math.isfinite(c.speed) and c.periodic]
        return max(periodic, key=lambda c: c.speed) if periodic else None


def _design(body: FliptailParameters, kappa_eff: float, alpha: float, eta: float) -> Design | None:
    try:
        return design_at_stiffness(body, kappa_eff, alpha, eta)
    except FliptailError:
        return None


def reach_map(model: FliptailParameters, world: FliptailParameters, s: ReachSettings | None = None) -> ReachMap:
    """The reach map of ``world`` for the designs of ``model`` (see the module docstring), all runs in one batch."""
    s = s or ReachSettings()
    kappas = np.linspace(*s.kappa_range, s.grid[0])
    alphas = np.linspace(*s.alpha_range, s.grid[1])
    knobs = [(float(k), float(a)) for k in kappas for a in alphas]
    designs = [_design(model, k, a, s.eta) for k, a in knobs]
    runnable = [i for i, d in enumerate(designs) if d is not None]
    speeds: dict[int, tuple[float, float | None, float]] = {}
    if runnable:
        # a MuJoCo plant holds state beyond the stack's, so each run gets its own (the batch then runs them one by one)
        plants = ([make_plant(world, s.model, s.options) for _ in runnable] if s.model == "mujoco"
                  else [make_plant(world, s.model)] * len(runnable))
        x0 = random_initial_state(model.n, s.seed)
        res = simulate_batch(plants, [designs[i].law() for i in runnable],  # type: ignore[union-attr]
                             [x0] * len(runnable), s.duration, s.control_period, s.control_period)
        for i, tr, left in zip(runnable, res.trajectories, res.diverged_at, strict=True):
            period = designs[i].oscillation.period  # type: ignore[union-attr]
            speed = math.nan if left is not None else whole_cycle_mean(tr.t, tr.v, period, REACH_PERIODS)
            speeds[i] = (speed, left, _wander(tr.t, tr.v, period, speed))
    cells = []
    for i, (k, a) in enumerate(knobs):
        d = designs[i]
        speed, left, wander = speeds.get(i, (math.nan, None, math.nan))
        cells.append(ReachCell(k, a, d.oscillation.v_o if d is not None else math.nan, float(speed), left, wander))
    return ReachMap(s, world, cells)


def _wander(t: np.ndarray, v: np.ndarray, period: float, speed: float) -> float:
    """The largest relative deviation of the last REACH_PERIODS one-``period`` means of ``v`` from ``speed`` (NaN
    without a speed or that many periods)."""
    if not math.isfinite(speed) or t[-1] - t[0] < REACH_PERIODS * period:
        return math.nan
    means = window_means(t, v, period, REACH_PERIODS)
    return float(np.max(np.abs(means - speed)) / abs(speed))


def heatmap(path: Path, rmap: ReachMap) -> FigureInfo:
    """The steady speed over κ_eff × α, the best cell marked; cells without a speed dark grey, a × where the run left
    the envelope."""
    import matplotlib

    from fliptail_control.analysis.figures import cell_edges, new_figure, save

    s = rmap.settings
    nk, na = s.grid
    z = np.array([c.speed for c in rmap.cells]).reshape(nk, na)
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.25")
    fig, axes = new_figure(1, 1, figsize=(6.4, 4.6))
    ax = axes[0, 0]

    im = ax.imshow(np.ma.masked_invalid(z).T, origin="lower", aspect="auto", cmap=cmap,
                   extent=(*cell_edges(*s.kappa_range, nk), *cell_edges(*s.alpha_range, na)))
    fig.colorbar(im, ax=ax, label="steady speed, m/s")
    left = [(c.kappa_eff, c.alpha) for c in rmap.cells if c.diverged_at_s is not None]
    if left:
        ax.plot(*zip(*left, strict=True), "x", color="white", linestyle="none", label=f"left the envelope ({len(left)})")
    best = rmap.best
    if best is not None:
        ax.plot([best.kappa_eff], [best.alpha], "*", color="red", markersize=14, linestyle="none",
                label=f"best: {best.speed:.4f} m/s")
    if left or best is not None:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8, facecolor="0.6")
    ax.set_xlabel("κ_eff (closed-loop stiffness)")
    ax.set_ylabel("α, rad")
    ax.set_title(f"How fast this world swims ({s.model} body)")
    return save(fig, path)


def write_reach(out: Path, rmap: ReachMap) -> dict[str, Any]:
    """reach.csv (every cell), reach.png (the heatmap) and the JSON-ready summary (also reach.json) into ``out``."""
    import json

    out.mkdir(parents=True, exist_ok=True)
    with (out / "reach.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(asdict(rmap.cells[0])))
        w.writeheader()
        for c in rmap.cells:
            w.writerow(asdict(c))
    fig = heatmap(out / "reach.png", rmap)
    best, periodic = rmap.best, rmap.best_periodic
    summary = {"world": {k: getattr(rmap.world, k) for k in rmap.world.FIELDS}, "settings": asdict(rmap.settings),
               "best": asdict(best) if best is not None else None,
               "best_periodic": asdict(periodic) if periodic is not None else None,
               "cells": len(rmap.cells),
               "swimming": sum(math.isfinite(c.speed) for c in rmap.cells),
               "left_the_envelope": sum(c.diverged_at_s is not None for c in rmap.cells),
               "files": {"csv": str(out / "reach.csv"), "heatmap": fig["path"], "json": str(out / "reach.json")}}
    (out / "reach.json").write_text(json.dumps(summary, indent=2, allow_nan=True))
    return summary
