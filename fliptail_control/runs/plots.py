"""The paper's figures from recorded runs (PNG): Figs. 3, 4, 5, 6 and 8.

Each function saves one figure and returns what it drew (path and axis labels), so that a test
can check the axes without parsing pixels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fliptail_control.analysis.figures import FigureInfo, new_figure, save
from fliptail_control.runs.run_analysis import RunData, SegmentReport


def fig4_joint_angles(run: RunData, seg: SegmentReport, path: Path, periods: float = 3.0) -> FigureInfo:
    """θ_i(t) in steady state over the last periods of a segment, with the designed amplitudes (Fig. 4)."""
    period = 1.0 / seg.frequency_hz
    sel = (run.t >= seg.end - periods * period) & (run.t <= seg.end)
    fig, axes = new_figure(figsize=(8, 4.5))
    ax = axes[0, 0]
    for i in range(run.n):
        ax.plot(run.t[sel], np.degrees(run.theta[sel, i]), label=f"θ_{i + 1}  ({seg.amplitudes_deg[i]:.1f}°)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("joint angle θ_i [deg]")
    ax.set_title("Fig. 4: closed-loop oscillations in steady state")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside the axes: it hides no trough
    return save(fig, path)


def fig5_speed(runs: list[tuple[str, RunData, list[SegmentReport]]], path: Path) -> FigureInfo:
    """v(t) with the target, one panel per run (Fig. 5)."""
    fig, axes = new_figure(len(runs), 1, figsize=(8, 3.2 * len(runs)))
    for ax, (label, run, reps) in zip(axes[:, 0], runs, strict=True):
        ax.plot(run.tv, run.v, lw=0.8, label="head speed v(t)")
        for r in reps:
            if r.target_speed is not None:
                ax.hlines(r.target_speed, r.start, r.end, colors="k", linestyles="--", label=f"target {r.target_speed:.3f} m/s")
            ax.hlines(r.average_speed, r.end - r.window_s, r.end, colors="r", label=f"average {r.average_speed:.3f} m/s")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("head speed v [m/s]")
        ax.set_title(f"Fig. 5: {label}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)  # beside: it hides no data
    return save(fig, path)


def fig6_convergence(runs: list[tuple[str, RunData]], path: Path, seconds: float = 20.0) -> FigureInfo:
    """θ_1(t) from the start for controllers with different η (Fig. 6)."""
    fig, axes = new_figure(len(runs), 1, figsize=(8, 2.8 * len(runs)), sharex=True)
    for ax, (label, run) in zip(axes[:, 0], runs, strict=True):
        sel = run.t <= run.t[0] + seconds
        ax.plot(run.t[sel], np.degrees(run.theta[sel, 0]), lw=1)
        ax.set_ylabel("θ_1 [deg]")
        ax.set_title(f"Fig. 6: {label}")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    return save(fig, path)


def fig8_tracking(run: RunData, reps: list[SegmentReport], path: Path) -> FigureInfo:
    """Set-point tracking through the stiffness: v(t), its one-period average and each segment's target (Fig. 8)."""
    from fliptail_control.runs.run_analysis import moving_average

    fig, axes = new_figure(figsize=(9, 4))
    ax = axes[0, 0]
    ax.plot(run.tv, run.v, lw=0.5, color="0.6", label="v(t)")
    period = 1.0 / reps[0].frequency_hz if reps else 1.0
    tm, m = moving_average(run.tv, run.v, period)
    ax.plot(tm, m, lw=1.5, label="one-period average")
    for r in reps:
        if r.target_speed is not None:
            ax.hlines(r.target_speed, r.start, r.end, colors="k", linestyles="--")
            ax.annotate(f"{r.average_speed:.3f} m/s", ((r.start + r.end) / 2, r.target_speed), textcoords="offset points",
                        xytext=(0, 6), ha="center", fontsize=8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("head speed v [m/s]")
    ax.set_title("Fig. 8: set-point tracking of the speed through κ (targets dashed)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def speed_loop_tracking(run: RunData, reps: list[SegmentReport], path: Path) -> FigureInfo:
    """The speed loop at work: v(t), its gait-period means, the design speed v_cmd it sets and the target."""
    from fliptail_control.analysis.steady_state import gait_period_means

    loop = run.speed_loop()
    fig, axes = new_figure(figsize=(9, 4.5))
    ax = axes[0, 0]
    ax.plot(run.tv, run.v, lw=0.4, color="0.7", label="v(t)")
    period = 1.0 / reps[-1].designed_frequency_hz if reps and reps[-1].designed_frequency_hz else 1.0
    gm = gait_period_means(run.tv, run.v, period)
    if gm.size:
        ax.plot(gm[:, 0], gm[:, 1], "-", lw=1.5, color="tab:blue", label="mean over each gait period")
    if loop.size:
        t_end = float(run.tv[-1])
        ax.step(np.append(loop[:, 0], t_end), np.append(loop[:, 2], loop[-1, 2]), where="post", color="tab:orange", lw=1.2,
                label="design speed v_cmd (speed loop)")
        ax.step(np.append(loop[:, 0], t_end), np.append(loop[:, 1], loop[-1, 1]), where="post", color="k", ls="--", lw=1,
                label="target")
    for r in reps:
        ax.hlines(r.average_speed, r.end - r.window_s, r.end, colors="tab:red", lw=2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed [m/s]")
    ax.set_title("The speed loop: measured speed, v_cmd and the target")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return save(fig, path)


def fig3_snapshots(run: RunData, seg: SegmentReport, l_o: float, path: Path, label: str = "") -> FigureInfo:
    """Body snapshots every quarter cycle in the last period of a segment, in the head frame (Fig. 3)."""
    from fliptail_sim.geometry import chain_points

    period = 1.0 / seg.frequency_hz
    fig, grid = new_figure(1, 4, figsize=(12, 3), sharey=True)
    axes = grid[0]
    for k, ax in enumerate(axes):
        t = seg.end - period + k * period / 4
        i = int(np.argmin(np.abs(run.t - t)))
        pts = chain_points(run.theta[i], 0.0, l_o)
        ax.plot(pts[:, 0], pts[:, 1], "b-o", ms=3)
        ax.plot(pts[:, 0], -pts[:, 1], "b-o", ms=3)
        ax.plot([0], [0], "o", color="tab:orange", ms=8)
        ax.set_aspect("equal")
        ax.set_title(f"{k + 1}: t = {run.t[i]:.2f} s")
        ax.set_xlabel("x − x_o [m]")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("y [m]")
    fig.suptitle(f"Fig. 3: natural oscillation snapshots every 1/4 cycle {label}".strip())
    return save(fig, path)


def power_and_work(run: RunData, seg: SegmentReport, path: Path, periods: float = 3.0) -> FigureInfo:
    """Actuator power over the last periods of a segment (each motor's τ_j (Bᵀθ')_j and their sum uᵀθ'), and each
    motor's work per gait period, net and positive (analysis/energy.py; issue 20)."""
    from fliptail_control.analysis.energy import motor_power
    from fliptail_sim.fliptail import chain_matrices

    B = chain_matrices(run.n)[1]
    period = 1.0 / seg.frequency_hz
    sel = np.nonzero((run.t >= seg.end - periods * period) & (run.t <= seg.end))[0]
    held = run.tau[np.minimum(sel + 1, run.t.size - 1)]  # the effort a state carries was held over the period before it
    p = motor_power(B, held, run.dtheta[sel])
    fig, axes = new_figure(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [2.2, 1]})
    ax = axes[0, 0]
    for j in range(run.n):
        ax.plot(run.t[sel], 1e3 * p[:, j], linewidth=1.0, label=f"motor {j + 1}")
    ax.plot(run.t[sel], 1e3 * p.sum(axis=1), color="black", linewidth=1.8, label="total uᵀθ'")
    if seg.energy is not None:
        ax.axhline(1e3 * seg.energy["mean_power_w"], color="black", linestyle="--", linewidth=1.0,
                   label=f"mean {1e3 * seg.energy['mean_power_w']:.2f} mW")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("power [mW]")
    ax.set_title("actuator power in steady state")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax = axes[0, 1]
    if seg.energy is not None:
        k = np.arange(1, run.n + 1)
        ax.bar(k - 0.2, 1e3 * np.asarray(seg.energy["motor_work_per_period_j"]), width=0.4, label="net")
        ax.bar(k + 0.2, 1e3 * np.asarray(seg.energy["motor_positive_work_per_period_j"]), width=0.4, label="positive")
        ax.axhline(0.0, color="black", linewidth=0.8)
        ax.set_xticks(k)
        ax.legend(fontsize=8)
    ax.set_xlabel("motor (head to tail)")
    ax.set_ylabel("work per gait period [mJ]")
    ax.set_title("work per motor per period")
    return save(fig, path)
