"""Reproduction of the paper's Table I and Figs. 2 and 7 (Section V.B-C)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict

import numpy as np

from fliptail_control.analysis.figures import new_figure, save
from fliptail_control.theory.consistency import average_speed, average_speed_fbar, consistency_amplitude, consistent_speed
from fliptail_control.theory.oscillation import natural_oscillation
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.model import AssumptionViolation


@dataclass(frozen=True)
class PrintedRow:
    """A row of Table I as printed (cells the OCR garbled are kept as text)."""

    v_o: float
    kappa: float
    alpha: float  # the paper's α (Section V.B text)
    period: str
    phases: tuple[str, ...]  # φ_1..φ_4 (φ_5 = 0)
    amplitudes: tuple[str, ...]  # |z_1|..|z_5| in degrees
    note: str = ""


TABLE_I_PRINTED: tuple[PrintedRow, ...] = (
    PrintedRow(0.3, 5.0, 1.25, "1.22", ("267", "190", "115", "49"), ("2.5", "8.1", "21.5", "34.6", "58.3")),
    PrintedRow(
        0.1, 5.0, 0.45, "2.21", ("155", "1190?", "66", "16"), ("?", "4.3", "7.0", "13.5", "20.1"),
        "φ_2 and |z_1| garbled by the OCR",
    ),
    PrintedRow(
        0.1, 1.0, 0.52, "4.14", ("352", "246", "151", "69"), ("?.0", "3.9", "9.3", "15.9", "23.2"),
        "period misprinted: the model gives 2.12 s while the phases and amplitudes match",
    ),
)

#: Fig. 7 caption: intersections x = f(x, 1.25) for κ = 1..5.
FIG7_PRINTED: tuple[float, ...] = (0.16, 0.22, 0.26, 0.28, 0.30)
FIG7_ALPHA = 1.25


class PrintedCells(TypedDict):
    """The cells of a Table I row as the paper prints them."""
    period_s: str
    phases_deg: tuple[str, ...]
    amplitudes_deg: tuple[str, ...]


class TableIRow(TypedDict):
    """A reproduced row of Table I beside its printed cells."""

    v_o: float
    kappa: float
    period_s: float
    rho_o: float
    phases_deg: list[float]
    amplitudes_deg: list[float]
    alpha_paper: float
    alpha_exact: float
    alpha_fbar: float
    f_exact_at_paper_alpha: float
    fbar_at_paper_alpha: float
    printed: PrintedCells
    note: str


class Fig2Curve(TypedDict):
    """One curve of Fig. 2: the speed function over α at a speed."""
    v_o: float
    kappa: float
    alpha: list[float]
    f_exact: list[float]
    f_bar: list[float]
    alpha_exact: float
    alpha_fbar: float


class Fig7Curve(TypedDict):
    """One curve of Fig. 7: f(v_o, α) over v_o at a κ_eff."""
    kappa: float
    x: list[float]
    f_exact: list[float]
    intersection_exact: float
    intersection_fbar: float


class Fig2Summary(TypedDict):
    """What Fig. 2 shows, in numbers."""
    v_o: float
    kappa: float
    alpha_exact: float
    alpha_fbar: float


class Fig7Summary(TypedDict):
    """What Fig. 7 shows, in numbers: each curve's intersection with y = x."""
    kappa: float
    intersection_exact: float
    intersection_fbar: float
    paper: float


class PaperResult(TypedDict):
    """Table I, Fig. 2 and Fig. 7 as computed, beside the paper's values."""
    table_i: list[TableIRow]
    fig2: list[Fig2Summary]
    fig7: list[Fig7Summary]
    fig2_curves: list[Fig2Curve]
    fig7_curves: list[Fig7Curve]
    files: list[str]
    mu_n: float
    note: str


def table_i(base: FliptailParameters | None = None) -> list[TableIRow]:
    """Our Table I: the natural oscillation of each printed row, amplitudes at the paper's α."""
    base = base or FliptailParameters()
    rows: list[TableIRow] = []
    for pr in TABLE_I_PRINTED:
        p = FliptailParameters(base.n, base.m_o, base.l_o, base.mu_n, base.mu_t, pr.kappa)
        model = p.model()
        osc = natural_oscillation(model, pr.v_o, pr.alpha)
        rows.append(
            {
                "v_o": pr.v_o,
                "kappa": pr.kappa,
                "period_s": osc.period,
                "rho_o": osc.rho_o,
                "phases_deg": np.degrees(osc.phases).tolist(),
                "amplitudes_deg": np.degrees(osc.amplitudes).tolist(),
                "alpha_paper": pr.alpha,
                "alpha_exact": consistency_amplitude(model, pr.v_o, "exact"),
                "alpha_fbar": consistency_amplitude(model, pr.v_o, "fbar"),
                "f_exact_at_paper_alpha": average_speed(model, pr.v_o, pr.alpha, osc),
                "fbar_at_paper_alpha": average_speed_fbar(model, pr.v_o, pr.alpha, osc),
                "printed": {"period_s": pr.period, "phases_deg": pr.phases, "amplitudes_deg": pr.amplitudes},
                "note": pr.note,
            }
        )
    return rows


def fig2_curves(base: FliptailParameters | None = None, points: int = 80) -> list[Fig2Curve]:
    """f(v_o, α) and f̄(v_o, α) against α for (v_o, κ) = (0.3, 5) and (0.1, 5) (Fig. 2)."""
    base = base or FliptailParameters()
    out: list[Fig2Curve] = []
    for v_o, a_max in ((0.3, 2.0), (0.1, 1.0)):
        model = base.model()
        osc = natural_oscillation(model, v_o, 1.0)
        alphas = np.linspace(a_max / points, a_max, points)
        out.append(
            {
                "v_o": v_o,
                "kappa": base.kappa,
                "alpha": alphas.tolist(),
                "f_exact": [average_speed(model, v_o, a, osc) for a in alphas],
                "f_bar": [average_speed_fbar(model, v_o, a, osc) for a in alphas],
                "alpha_exact": consistency_amplitude(model, v_o, "exact"),
                "alpha_fbar": consistency_amplitude(model, v_o, "fbar"),
            }
        )
    return out


def fig7_curves(base: FliptailParameters | None = None, points: int = 60) -> list[Fig7Curve]:
    """y = f(x, 1.25) for κ = 1..5 and its intersection with y = x (Fig. 7)."""
    base = base or FliptailParameters()
    out7: list[Fig7Curve] = []
    for kappa in (1.0, 2.0, 3.0, 4.0, 5.0):
        p = FliptailParameters(base.n, base.m_o, base.l_o, base.mu_n, base.mu_t, kappa)
        model = p.model()
        xs, ys = [], []
        for x in np.linspace(0.01, 0.5, points):
            try:
                ys.append(average_speed(model, float(x), FIG7_ALPHA))
                xs.append(float(x))
            except AssumptionViolation:
                continue  # no oscillation at this low speed (all eigenvalues real)
        out7.append(
            {
                "kappa": kappa,
                "x": xs,
                "f_exact": ys,
                "intersection_exact": consistent_speed(model, FIG7_ALPHA, "exact"),
                "intersection_fbar": consistent_speed(model, FIG7_ALPHA, "fbar"),
            }
        )
    return out7


def format_table_i(rows: list[TableIRow]) -> str:
    """Table I as text, each cell beside the paper's."""
    lines = [
        "Table I: natural oscillation profiles (φ_5 = 0), ours beside the paper's printed cells",
        f"{'v_o':>5} {'κ':>3} {'period s':>15} {'φ_1..φ_4 (deg)':>36} {'|z_1|..|z_5| (deg)':>44}",
    ]
    for r in rows:
        pr = r["printed"]
        ph = " ".join(f"{x:5.1f}" for x in r["phases_deg"][:-1])
        am = " ".join(f"{x:5.1f}" for x in r["amplitudes_deg"])
        lines.append(f"{r['v_o']:5.2f} {r['kappa']:3.0f} {r['period_s']:8.3f} ours   {ph:>29}   {am:>37}   ours")
        lines.append(
            f"{'':9} {pr['period_s']:>8} paper  {' '.join(f'{x:>5}' for x in pr['phases_deg']):>29}"
            f"   {' '.join(f'{x:>5}' for x in pr['amplitudes_deg']):>37}   paper"
        )
        lines.append(
            f"{'':9} α paper {r['alpha_paper']:.2f}  α from f̄ {r['alpha_fbar']:.3f}  α exact {r['alpha_exact']:.3f}"
            f"  ρ_o {r['rho_o']:.3f} 1/s  at the paper's α: f̄ = {r['fbar_at_paper_alpha']:.4f},"
            f" f = {r['f_exact_at_paper_alpha']:.4f} m/s"
        )
        if r["note"]:
            lines.append(f"{'':9} note: {r['note']}")
    return "\n".join(lines)


def format_fig7(curves: list[Fig7Curve]) -> str:
    """Fig. 7's intersections as text."""
    lines = [f"Fig. 7: intersections x = f(x, {FIG7_ALPHA}) (m/s)", f"{'κ':>3} {'exact':>7} {'from f̄':>7} {'paper':>6}"]
    for c, printed in zip(curves, FIG7_PRINTED, strict=False):
        lines.append(f"{c['kappa']:3.0f} {c['intersection_exact']:7.3f} {c['intersection_fbar']:7.3f} {printed:6.2f}")
    return "\n".join(lines)


def plot_fig2(curves: list[Fig2Curve], path: Path) -> Path:
    """Draw Fig. 2 into ``path``."""
    fig, axes = new_figure(1, 2, figsize=(10, 4))
    for ax, c in zip(axes[0], curves, strict=False):
        ax.plot(c["alpha"], c["f_exact"], "k-", lw=2, label="f(v_o, α) exact (7)")
        ax.plot(c["alpha"], c["f_bar"], "b--", lw=1, label="f̄(v_o, α) (10)")
        ax.axhline(c["v_o"], color="gray", ls=":", label=f"v_o = {c['v_o']} m/s")
        ax.axvline(c["alpha_exact"], color="k", ls=":", lw=0.8)
        ax.set_xlabel("amplitude α = ‖z‖ [rad]")
        ax.set_ylabel("average speed f [m/s]")
        ax.set_title(f"v_o = {c['v_o']} m/s, κ = {c['kappa']:g}: α = {c['alpha_exact']:.3f} (f), {c['alpha_fbar']:.3f} (f̄)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Fig. 2: solution of v_o = f(v_o, α)")
    save(fig, path)
    return path


def plot_fig7(curves: list[Fig7Curve], path: Path) -> Path:
    """Draw Fig. 7 into ``path``."""
    fig, axes = new_figure(figsize=(6, 5))
    ax = axes[0, 0]
    for c in curves:
        (line,) = ax.plot(c["x"], c["f_exact"], lw=1.5, label=f"κ = {c['kappa']:g}")
        xi = c["intersection_exact"]
        ax.plot([xi], [xi], "o", color=line.get_color())
    ax.plot([0, 0.5], [0, 0.5], "k--", lw=1, label="y = x")
    ax.set_xlabel("x = v_o [m/s]")
    ax.set_ylabel(f"y = f(x, {FIG7_ALPHA}) [m/s]")
    ax.set_title(f"Fig. 7: v_o = f(v_o, α) at α = {FIG7_ALPHA} for κ = 1..5")
    ax.grid(True, alpha=0.3)
    ax.legend()
    save(fig, path)
    return path


def reproduce_paper(out: Path, base: FliptailParameters | None = None) -> PaperResult:
    """Compute Table I, Fig. 2 and Fig. 7, write fig2.png and fig7.png into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    rows = table_i(base)
    f2 = fig2_curves(base)
    f7 = fig7_curves(base)
    plot_fig2(f2, out / "fig2.png")
    plot_fig7(f7, out / "fig7.png")
    return {
        "table_i": rows,
        "fig2": [{"v_o": c["v_o"], "kappa": c["kappa"], "alpha_exact": c["alpha_exact"], "alpha_fbar": c["alpha_fbar"]} for c in f2],
        "fig7": [
            {"kappa": c["kappa"], "intersection_exact": c["intersection_exact"], "intersection_fbar": c["intersection_fbar"],
             "paper": p}
            for c, p in zip(f7, FIG7_PRINTED, strict=False)
        ],
        "fig2_curves": f2,
        "fig7_curves": f7,
        "files": [str(out / "fig2.png"), str(out / "fig7.png")],
        "mu_n": (base or FliptailParameters()).mu_n,
        "note": "μ_n = 0.5 N·s/m (printed 0.2; only 0.5 reproduces Table I)",
    }
