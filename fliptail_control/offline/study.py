"""The large-amplitude study of Section V.D (Table II): designs from the bilinear model applied
to the fully nonlinear body.

μ_t = 0, as in the paper, so that c = 0 and the natural oscillation profile (and f̄) does not
depend on α: the same v_o is designed at every amplitude, and what changes is only how far the
nonlinear body departs from the bilinear model it was designed on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TypedDict

import numpy as np

from fliptail_control.analysis.figures import FigureInfo, new_figure, save
from fliptail_control.analysis.steady_state import (
    fit_harmonic,
    mean_speed_from_position,
    settle_time,
    steady_profile,
    whole_cycle_mean,
)
from fliptail_control.offline.closed_loop import simulate
from fliptail_control.theory.consistency import consistent_speed
from fliptail_control.theory.design import design_at_stiffness
from fliptail_control.theory.law import EntrainmentGains, EntrainmentLaw
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.nonlinear import NonlinearFliptail
from fliptail_sim.plant import BilinearPlant, make_state
from fliptail_sim.validation import DivergenceError
from fliptail_sim.worlds import make_plant

DEFAULT_ALPHAS: tuple[float, ...] = (0.27, 0.53, 1.07, 1.6)


@dataclass(frozen=True)
class StudyRow:
    """One row of Table II: a design's α and what the bilinear and the nonlinear body swim."""
    alpha: float
    designed_speed: float  # v_o = f(v_o, α), exact
    bilinear_speed: float
    nonlinear_speed: float
    speed_error_pct: float  # nonlinear against designed
    omega_design: float
    omega_nonlinear: float
    amplitude_error_pct: list[float]  # per joint, nonlinear against design
    phase_error_deg: list[float]
    harmonic_share_pct: list[float]  # per joint: AC power outside the fundamental
    diverged: bool
    loop: LoopRow | None = None  # the same case with the speed loop on (``--speed-loop``)


@dataclass(frozen=True)
class LoopRow:
    """A Table II case with the speed loop on: nonlinear body, law sampled at 200 Hz, target = the designed speed."""

    speed: float  # whole ripple cycles of the last 10 periods
    speed_error_pct: float
    settle_periods: float  # every gait-period mean within 1 % of the target from then on (periods of the final design)
    kappa_eff: float  # the closed-loop stiffness the loop settled on
    alpha: float
    amplitude_error_pct: list[float]  # per joint, against the design in force at the end
    phase_error_deg: list[float]


def harmonic_share(t: np.ndarray, y: np.ndarray, omega: float) -> np.ndarray:
    """Per column: 1 − (power of the fitted fundamental) / (AC power), in %."""
    fit = fit_harmonic(t, y, omega)
    ac = np.var(y, axis=0)
    return 100.0 * np.clip(1.0 - 0.5 * fit.amplitudes**2 / ac, 0.0, 1.0)


def run_case(body: FliptailParameters, alpha: float, eta: float, duration: float, step: float) -> StudyRow:
    """One Table II case: the design at α, simulated on the bilinear and the nonlinear body."""
    model = body.model()
    v_o = consistent_speed(model, alpha, "exact")
    osc = natural_oscillation(model, v_o, alpha)
    law = EntrainmentLaw(EntrainmentGains.from_design(model, osc, eta))
    x0 = make_state(osc.profile(0.0), np.real(1j * osc.omega * osc.z), v_o)  # on the designed orbit
    speeds = {}
    fits = None
    diverged = False
    for name, plant in (("bilinear", BilinearPlant(model)), ("nonlinear", NonlinearFliptail(body))):
        try:
            tr = simulate(plant, law, x0, duration, None, step, record_period=0.02)
        except DivergenceError:
            diverged = True
            speeds[name] = math.nan
            continue
        prof = steady_profile(tr.t, tr.theta, osc.omega, 10, osc.amplitudes, osc.phases)
        speeds[name] = mean_speed_from_position(tr.t, tr.x, prof.window)
        if name == "nonlinear":
            w = prof.window
            fits = (prof, harmonic_share(tr.t[w], tr.theta[w], prof.omega))
    if fits is None:
        nan = [math.nan] * body.n
        return StudyRow(alpha, v_o, speeds["bilinear"], math.nan, math.nan, osc.omega, math.nan, nan, nan, nan, True)
    prof, share = fits
    assert prof.amplitude_error_pct is not None and prof.phase_error_deg is not None
    om, amp_err, ph_err = prof.omega, prof.amplitude_error_pct, prof.phase_error_deg
    return StudyRow(
        alpha=alpha,
        designed_speed=v_o,
        bilinear_speed=speeds["bilinear"],
        nonlinear_speed=speeds["nonlinear"],
        speed_error_pct=100 * (speeds["nonlinear"] / v_o - 1),
        omega_design=osc.omega,
        omega_nonlinear=om,
        amplitude_error_pct=amp_err.tolist(),
        phase_error_deg=ph_err.tolist(),
        harmonic_share_pct=share.tolist(),
        diverged=diverged,
    )


def loop_case(body: FliptailParameters, alpha: float, eta: float, duration: float, control_period: float = 5e-3) -> LoopRow:
    """The Table II case at α with the speed loop on from the designed orbit: the nonlinear body held at the design speed."""
    from fliptail_control.theory.speed_loop import SpeedLoop

    d = design_at_stiffness(body, body.kappa, alpha, eta)
    osc = d.oscillation
    target = osc.v_o
    loop = SpeedLoop.from_design(d, target)
    x0 = make_state(osc.profile(0.0), np.real(1j * osc.omega * osc.z), target)
    tr = simulate(make_plant(body, "nonlinear"), d.law(), x0, duration, control_period, control_period, speed_loop=loop)
    final = loop.design.oscillation
    speed = whole_cycle_mean(tr.t, tr.v, final.period, 10)
    prof = steady_profile(tr.t, tr.theta, final.omega, 10, final.amplitudes, final.phases)
    assert prof.amplitude_error_pct is not None and prof.phase_error_deg is not None
    return LoopRow(speed=speed, speed_error_pct=100 * (speed / target - 1),
                   settle_periods=settle_time(tr.t, tr.v, target, final.period) / final.period,
                   kappa_eff=loop.design.kappa_eff, alpha=loop.design.alpha,
                   amplitude_error_pct=prof.amplitude_error_pct.tolist(), phase_error_deg=prof.phase_error_deg.tolist())


def large_amplitude_study(
    alphas: tuple[float, ...] = DEFAULT_ALPHAS, eta: float = 2.0, duration: float = 120.0, step: float = 2e-3, kappa: float = 5.0,
    speed_loop: bool = False, progress: Callable[[str], None] | None = None,
) -> list[StudyRow]:
    """Table II (and with ``speed_loop`` the same cases with the loop on); ``progress`` hears of each case done."""
    body = FliptailParameters(mu_t=0.0, kappa=kappa)
    rows = []
    for a in alphas:
        row = run_case(body, a, eta, duration, step)
        if progress:
            progress(f"α = {a:g} rad, loop off")
        if speed_loop:
            row = replace(row, loop=loop_case(body, a, eta, duration))
            if progress:
                progress(f"α = {a:g} rad, loop on")
        rows.append(row)
    return rows


def format_table(rows: list[StudyRow]) -> str:
    """Table II as text."""
    head = ("| α rad | v_o designed m/s | bilinear m/s | nonlinear m/s | speed error % | ω design / nonlinear rad/s "
            "| max amplitude error % | max phase error ° | max harmonic share % |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        lines.append(
            f"| {r.alpha:.2f} | {r.designed_speed:.4f} | {r.bilinear_speed:.4f} | {r.nonlinear_speed:.4f} | {r.speed_error_pct:+.1f} "
            f"| {r.omega_design:.3f} / {r.omega_nonlinear:.3f} | {np.nanmax(np.abs(r.amplitude_error_pct)):.1f} "
            f"| {np.nanmax(np.abs(r.phase_error_deg)):.1f} | {np.nanmax(r.harmonic_share_pct):.2f} |"
        )
    loops = [r for r in rows if r.loop is not None]
    if loops:
        lines += ["", "With the speed loop (nonlinear body, law at 200 Hz, target = the designed v_o; profile errors against the "
                      "design the loop settled on):", "",
                  "| α rad | target m/s | nonlinear m/s | speed error % | settled after periods | κ_eff reached | "
                  "max amplitude error % | max phase error ° |", "|" + "---|" * 8]
        for r in loops:
            lp = r.loop
            assert lp is not None
            lines.append(f"| {r.alpha:.2f} | {r.designed_speed:.4f} | {lp.speed:.4f} | {lp.speed_error_pct:+.2f} | "
                         f"{lp.settle_periods:.1f} | {lp.kappa_eff:.2f} | {np.nanmax(np.abs(lp.amplitude_error_pct)):.1f} | "
                         f"{np.nanmax(np.abs(lp.phase_error_deg)):.1f} |")
    return "\n".join(lines)


def plot_study(rows: list[StudyRow], path: Path) -> FigureInfo:
    """Draw Table II's speeds over α."""
    a = [r.alpha for r in rows]
    fig, grid = new_figure(1, 3, figsize=(13, 4))
    axes = grid[0]
    # the bilinear body swims the designed v_o: draw it under the design line, which goes on top, open and dashed
    axes[0].plot(a, [r.bilinear_speed for r in rows], "b-s", ms=4, lw=3, alpha=0.5, label="bilinear body", zorder=2)
    axes[0].plot(a, [r.designed_speed for r in rows], "k--o", mfc="none", ms=9, lw=1.2, label="designed v_o", zorder=3)
    axes[0].plot(a, [r.nonlinear_speed for r in rows], "r-^", label="nonlinear body", zorder=2)
    if all(r.loop is not None for r in rows):
        axes[0].plot(a, [r.loop.speed for r in rows if r.loop is not None], "g-D", ms=5, label="nonlinear, speed loop on",
                     zorder=4)
    axes[0].set_xlabel("amplitude α [rad]")
    axes[0].set_ylabel("average speed [m/s]")
    axes[0].legend()
    n = len(rows[0].amplitude_error_pct)
    for i in range(n):
        axes[1].plot(a, [r.amplitude_error_pct[i] for r in rows], "-o", label=f"joint {i + 1}")
        axes[2].plot(a, [r.harmonic_share_pct[i] for r in rows], "-o", label=f"joint {i + 1}")
    axes[1].set_xlabel("amplitude α [rad]")
    axes[1].set_ylabel("amplitude error, nonlinear vs design [%]")
    axes[2].set_xlabel("amplitude α [rad]")
    axes[2].set_ylabel("AC power outside the fundamental [%]")
    axes[1].legend(fontsize=7)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle("Large-amplitude study (Section V.D, μ_t = 0): the bilinear design on the nonlinear body")
    return save(fig, path)


class StudyFiles(TypedDict):
    """The files a study wrote."""
    table: str
    files: list[str]


def write_study(out: Path, rows: list[StudyRow]) -> StudyFiles:
    """Write Table II's CSV, JSON and figure into a directory."""
    import json

    out.mkdir(parents=True, exist_ok=True)
    table = format_table(rows)
    (out / "table_ii.md").write_text("# Table II (reproduced): bilinear design on the nonlinear fliptail, μ_t = 0\n\n" + table + "\n")
    data = {"rows": [asdict(r) for r in rows]}
    (out / "study.json").write_text(json.dumps(data, indent=2))
    plot_study(rows, out / "study.png")
    return {"table": table, "files": [str(out / n) for n in ("table_ii.md", "study.json", "study.png")]}
