"""Energy measures of a run (simulated or recorded): actuator power, work per gait period, torques, cost of transport.

The actuator power is P = uᵀθ' = Σ_i u_i θ'_i with u = Bτ (1). Since uᵀθ' = τᵀ(Bᵀθ'), it is also the sum of the
motors' powers τ_j ψ'_j, ψ = Bᵀθ the joint angles (relative angles of neighbouring links): that is the split
"per joint" here, each motor's own power.

The torque is held over each control period (zero-order hold: τ_k from t_k to t_{k+1}), so each motor's work over
a period is exact from the angles alone, W_{k,j} = τ_{k,j} (ψ_{k+1,j} − ψ_{k,j}), whatever the plant does between
samples. Positive work counts only what each motor puts in (Σ max(W, 0): a motor cannot pass what it absorbs to
another); absolute work Σ |W|. Net work Σ W is what the water and the body take over whole periods.

Cost of transport: energy per distance E/d (J/m) and E/(m g d) (dimensionless), with net and with positive work.
All figures are for the one chain the model (1)-(2) describes, with its mass m = n m_o: the mirror chain doubles
energy and mass, so the dimensionless cost is the whole body's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from fliptail_sim.fliptail import FliptailParameters, chain_matrices
from fliptail_sim.validation import FliptailError, FloatArray

__all__ = ["GRAVITY", "EnergyReport", "body_energy", "energy_lines", "energy_report", "motor_power", "recorded_energy"]

#: Standard gravity (m/s²), for the dimensionless cost of transport.
GRAVITY = 9.80665


@dataclass(frozen=True)
class EnergyReport:
    """Energy measures over a window of whole gait periods (SI units; per motor lists run head to tail)."""

    window_s: float
    periods: float
    distance_m: float
    mean_power_w: float  # net ⟨uᵀθ'⟩
    positive_power_w: float
    work_per_period_j: float  # net
    positive_work_per_period_j: float
    absolute_work_per_period_j: float
    motor_work_per_period_j: list[float]  # net, per motor
    motor_positive_work_per_period_j: list[float]
    torque_rms: list[float]  # N·m, per motor
    torque_peak: list[float]
    cost_of_transport_j_per_m: float  # net work / distance
    cost_of_transport: float  # net work / (m g d)
    positive_cost_of_transport: float  # positive work / (m g d)

    def as_dict(self) -> dict:
        return asdict(self)


def motor_power(B: FloatArray, tau: FloatArray, dtheta: FloatArray) -> FloatArray:
    """Each motor's power τ_j (Bᵀθ')_j (k, n); their sum over j is uᵀθ' with u = Bτ."""
    return np.asarray(tau) * (np.asarray(dtheta) @ np.asarray(B))


def energy_report(B: FloatArray, t: FloatArray, theta: FloatArray, tau: FloatArray, x: FloatArray, period: float,
                  mass: float, periods: float = 10.0) -> EnergyReport:
    """Energy measures over the last whole gait ``period``s (at most ``periods``) of samples t (k,), θ (k, n) and the
    head position x (k,), with ``tau[k]`` the torque held from t[k] to t[k+1] (the last row is not used).
    ``mass``: the chain's mass n m_o (kg)."""
    t, theta, tau, x = (np.asarray(a, dtype=float) for a in (t, theta, tau, x))
    if t.size < 3 or period <= 0.0 or not math.isfinite(period):
        raise FliptailError("an energy report needs at least three samples and a positive gait period")
    span = float(t[-1] - t[0])
    count = math.floor(min(periods, span / period) + 1e-9)
    if count < 1:
        raise FliptailError(f"the run ({span:.3g} s) is shorter than one gait period ({period:.3g} s)")
    window = count * period
    i0 = int(np.searchsorted(t, t[-1] - window - 1e-9))
    sl = slice(i0, t.size)
    psi = theta[sl] @ B  # joint angles ψ = Bᵀθ, row-wise
    held = tau[sl][:-1]
    W = held * np.diff(psi, axis=0)  # (k-1, n): each motor's work over each control period
    w_used = float(t[-1] - t[i0])
    per = w_used / period
    net = W.sum(axis=0)
    pos = np.clip(W, 0.0, None).sum(axis=0)
    dist = float(x[-1] - x[i0])
    weight = mass * GRAVITY
    e_net, e_pos = float(net.sum()), float(pos.sum())
    cot = (lambda e: e / dist if dist > 0.0 else math.inf)
    return EnergyReport(
        window_s=w_used, periods=per, distance_m=dist,
        mean_power_w=e_net / w_used, positive_power_w=e_pos / w_used,
        work_per_period_j=e_net / per, positive_work_per_period_j=e_pos / per,
        absolute_work_per_period_j=float(np.abs(W).sum()) / per,
        motor_work_per_period_j=(net / per).tolist(), motor_positive_work_per_period_j=(pos / per).tolist(),
        torque_rms=np.sqrt(np.mean(held**2, axis=0)).tolist(), torque_peak=np.max(np.abs(held), axis=0).tolist(),
        cost_of_transport_j_per_m=cot(e_net), cost_of_transport=cot(e_net) / weight,
        positive_cost_of_transport=cot(e_pos) / weight,
    )


def body_energy(body: FliptailParameters, t: FloatArray, theta: FloatArray, tau: FloatArray, x: FloatArray,
                period: float, periods: float = 10.0) -> EnergyReport:
    """:func:`energy_report` for a fliptail ``body`` (its B of Section V.A, its chain mass n m_o)."""
    return energy_report(chain_matrices(body.n)[1], t, theta, tau, x, period, body.n * body.m_o, periods)


def recorded_energy(body: FliptailParameters, t: FloatArray, theta: FloatArray, effort: FloatArray, tv: FloatArray,
                    v: FloatArray, period: float, periods: float = 10.0) -> EnergyReport:
    """:func:`body_energy` of recorded streams: joint states (t, θ, effort) and head velocities (tv, v), as a bag or
    a subscriber has them. The effort a state carries was held over the control period before it, so the torque held
    from t_k is the effort at t_(k+1); the head's travel is the trapezoid integral of v. A state missing from the
    window (a stamp gap over 1.5 control periods) would misattribute the work of its period: refused."""
    t, theta, effort, tv, v = (np.asarray(a, dtype=float) for a in (t, theta, effort, tv, v))
    if t.size < 3 or tv.size < 2:
        raise FliptailError("an energy report needs at least three joint states and two head velocities")
    window = min(periods * period, float(t[-1] - t[0]))
    w = t >= t[-1] - window - 1e-9
    dt = np.diff(t[w])
    if dt.size and dt.max() > 1.5 * float(np.median(dt)):
        k = int(np.argmax(dt))
        raise FliptailError(f"joint states are missing from the energy window ({dt[k]:.4g} s without one after "
                            f"t = {t[w][k]:.4f} s)")
    xv = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(tv))])
    held = np.vstack([effort[1:], effort[-1:]])
    return body_energy(body, t, theta, held, np.interp(t, tv, xv), period, periods)


def energy_lines(e: dict, torques: bool = True) -> list[str]:
    """An :class:`EnergyReport` (as its dict) as text: power, work per period, cost of transport, and (``torques``)
    the motors' torque rms and peak."""
    mw = lambda x: " ".join(f"{1e3 * v:8.3f}" for v in x)
    lines = [
        f"power     mean {1e3 * e['mean_power_w']:.3f} mW (positive work only {1e3 * e['positive_power_w']:.3f} mW) over "
        f"the last {e['periods']:.1f} periods; work per period {1e3 * e['work_per_period_j']:.3f} mJ net, "
        f"{1e3 * e['positive_work_per_period_j']:.3f} positive, {1e3 * e['absolute_work_per_period_j']:.3f} absolute",
        f"transport cost {e['cost_of_transport_j_per_m']:.4f} J/m, {e['cost_of_transport']:.4f} (E/mgd), "
        f"{e['positive_cost_of_transport']:.4f} with positive work only (one chain, its mass)",
        "motor     work/period mJ " + mw(e["motor_work_per_period_j"]),
    ]
    if torques:
        lines += ["          τ rms mN·m     " + mw(e["torque_rms"]), "          τ peak mN·m    " + mw(e["torque_peak"])]
    return lines
