"""Steady-state measures of an oscillation (simulated or recorded): mean speed, per-joint harmonic fit, profile errors."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fliptail_sim.validation import FliptailError, FloatArray


@dataclass(frozen=True)
class HarmonicFit:
    """θ_i(t) ≈ a_i cos(ω t + φ_i) + b_i over a window; phases relative to the last joint."""

    omega: float
    amplitudes: FloatArray  # rad
    phases: FloatArray  # rad in [0, 2π), φ_n = 0
    offsets: FloatArray  # rad
    residual: float  # rms of what the single harmonic leaves, rad


def fit_harmonic(t: FloatArray, y: FloatArray, omega: float) -> HarmonicFit:
    """Least-squares fit of y[:, i] = A_i cos ωt − B_i sin ωt + c_i, i.e. Re[(A+jB) e^{jωt}] + c."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    basis = np.column_stack([np.cos(omega * t), -np.sin(omega * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    zc = coef[0] + 1j * coef[1]
    zc = zc * np.exp(-1j * np.angle(zc[-1]))
    resid = y - basis @ coef
    return HarmonicFit(
        omega=float(omega),
        amplitudes=np.abs(zc),
        phases=np.mod(np.angle(zc), 2 * math.pi),
        offsets=coef[2],
        residual=float(np.sqrt(np.mean(resid**2))),
    )


def profile_errors(fit: HarmonicFit, amplitudes: FloatArray, phases: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per joint: amplitude error in % and phase error in degrees wrapped to (−180, 180], against a design."""
    amp = 100.0 * (fit.amplitudes / np.asarray(amplitudes, dtype=float) - 1.0)
    ph = np.degrees(np.angle(np.exp(1j * (fit.phases - np.asarray(phases, dtype=float)))))
    return amp, ph


def dominant_frequency(t: FloatArray, y: FloatArray, guess: float) -> float:
    """Refine the oscillation frequency near ``guess`` (rad/s) from zero crossings of y."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float) - np.mean(y)
    s = np.signbit(y)
    idx = np.nonzero(s[:-1] & ~s[1:])[0]  # upward crossings
    if idx.size < 2:
        return float(guess)
    tc = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    return float(2 * math.pi * (idx.size - 1) / (tc[-1] - tc[0]))


def last_periods(t: FloatArray, period: float, count: int) -> slice:
    """Index slice covering the last ``count`` whole periods of the sample times ``t``."""
    t = np.asarray(t, dtype=float)
    start = t[-1] - count * period
    if start < t[0] - 1e-9:
        raise FliptailError(f"the record ({t[-1] - t[0]:.3g} s) is shorter than {count} periods of {period:.3g} s")
    i0 = int(np.searchsorted(t, start - 1e-9))
    return slice(i0, t.size)


def mean_speed_from_position(t: FloatArray, x: FloatArray, window: slice) -> float:
    """Average speed over a window as displacement over time (exact for the integrated x_o)."""
    t_w = t[window]
    x_w = x[window]
    return float((x_w[-1] - x_w[0]) / (t_w[-1] - t_w[0]))


def window_mean(t: np.ndarray, v: np.ndarray, t_end: float, window: float) -> float:
    """Time average of samples v(t) over [t_end − window, t_end]; NaN if they cover less than half of it."""
    i1 = int(np.searchsorted(t, t_end + 1e-9)) - 1
    i0 = int(np.searchsorted(t, t_end - window - 1e-9))
    if i1 <= i0 or t[i1] - t[i0] < 0.5 * window:
        return float("nan")
    return float(np.trapezoid(v[i0 : i1 + 1], t[i0 : i1 + 1]) / (t[i1] - t[i0]))


@dataclass(frozen=True)
class SteadyProfile:
    """The joint profile over the last whole periods of a record, fitted at its measured frequency.

    ``amplitude_error_pct`` and ``phase_error_deg`` compare it with a design (None without one).
    """

    window: slice
    omega: float  # measured, rad/s
    fit: HarmonicFit
    amplitude_error_pct: FloatArray | None
    phase_error_deg: FloatArray | None


def steady_profile(
    t: FloatArray,
    theta: FloatArray,
    omega_design: float,
    periods: int = 10,
    amplitudes: FloatArray | None = None,
    phases: FloatArray | None = None,
) -> SteadyProfile:
    """Fit θ over the last ``periods`` design periods at the frequency measured there (zero crossings of θ_n).

    With the design's ``amplitudes`` and ``phases`` (rad) it also gives each joint's amplitude error (%) and
    phase error (deg) against them. Raises :class:`~fliptail_sim.validation.FliptailError` when the
    record is shorter than ``periods`` periods.
    """
    t = np.asarray(t, dtype=float)
    theta = np.asarray(theta, dtype=float)
    w = last_periods(t, 2 * math.pi / omega_design, periods)
    om = dominant_frequency(t[w], theta[w, -1], omega_design)
    fit = fit_harmonic(t[w], theta[w], om)
    amp = ph = None
    if amplitudes is not None and phases is not None:
        amp, ph = profile_errors(fit, amplitudes, phases)
    return SteadyProfile(w, om, fit, amp, ph)


# ---------------------------------------------------------------- whole cycles of the speed ripple

def period_mean(t: np.ndarray, v: np.ndarray, t0: float, t1: float) -> float:
    """Mean over [t0, t1] of the piecewise-linear v(t) through the samples (which must cover the interval)."""
    inner = (t > t0) & (t < t1)
    tt = np.concatenate([[t0], t[inner], [t1]])
    vv = np.concatenate([[np.interp(t0, t, v)], v[inner], [np.interp(t1, t, v)]])
    return float(np.trapezoid(vv, tt) / (t1 - t0))


def window_means(t: np.ndarray, v: np.ndarray, window: float, count: int, from_end: bool = True) -> np.ndarray:
    """The means (:func:`period_mean`) of v over ``count`` consecutive windows of ``window`` s, in time order: the last
    ``count`` before the record's end (``from_end``), or the first ``count`` from its start. One-period means judge
    whether a gait is periodic (the twin, ``fliptail reach``'s ``wander``); 10-period means judge a wandering one."""
    if from_end:
        end = float(t[-1])
        return np.array([period_mean(t, v, end - (k + 1) * window, end - k * window) for k in range(count)][::-1])
    return np.array([period_mean(t, v, t[0] + k * window, t[0] + (k + 1) * window) for k in range(count)])


def local_mean(t: np.ndarray, v: np.ndarray, window: float) -> np.ndarray:
    """The mean of v over a window of length ``window`` around every sample: centred, and shifted inwards at the
    ends of the record so that it keeps its length (a window cut to half would hold half a ripple cycle)."""
    c = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    width = min(window, float(t[-1] - t[0]))
    lo = np.clip(t - 0.5 * width, t[0], t[-1] - width)
    hi = lo + width
    span = np.maximum(hi - lo, 1e-300)
    return (np.interp(hi, t, c) - np.interp(lo, t, c)) / span


def _crossings(t: np.ndarray, v: np.ndarray, window: float, period: float) -> np.ndarray:
    y = v - local_mean(t, v, window)
    tiny = 1e-9 * float(np.abs(v).max())  # a flat stretch is not a ripple: rounding noise makes no crossing
    idx = np.nonzero((y[:-1] < -tiny) & (y[1:] >= 0.0))[0]
    tc = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    keep: list[float] = []
    for x in tc:
        if not keep or x - keep[-1] >= 0.25 * period:
            keep.append(float(x))
    return np.asarray(keep)


def ripple_crossings(t: np.ndarray, v: np.ndarray, period: float) -> np.ndarray:
    """Upward crossings of v through its local mean (interpolated times).

    The head speed of the two-chain fliptail ripples at twice the gait frequency (ξ and φ of (9) hold only
    a mean and even harmonics along the gait), one upward crossing per ripple cycle. The local mean
    follows a speed that is still changing, so the cycles are found in a transient too. It is taken
    over two ripple cycles: first as the design's period says, then as the crossings of that first
    pass measure it, since a world's gait need not keep the design's period and a window that is not
    a whole number of cycles shifts the crossings near the ends of the record.
    """
    if t.size < 4:
        return np.zeros(0)
    tc = _crossings(t, v, period, period)
    if tc.size >= 3:
        measured = 2.0 * float(np.median(np.diff(tc)))
        if 0.5 * period < measured < 2.0 * period:
            tc = _crossings(t, v, measured, measured)
    return tc


def whole_cycle_span(periods: float = 10.0) -> float:
    """How many gait periods before the end of a record :func:`whole_cycle_mean` over ``periods`` reads (its ripple
    crossings are found in that span: a record that starts later gives other crossings, to the last digits)."""
    return 1.6 * periods + 3.0


def whole_cycle_mean(t: FloatArray, v: FloatArray, period: float, periods: float = 10.0) -> float:
    """The mean of v over the last ``periods`` gait periods of whole ripple cycles (two per gait period).

    What the speed loop and the analysis call the average speed: exact for a periodic gait whatever its
    period, where a window of the design's period leaves a residual of the ripple (a few tenths of a
    percent to a few percent in a world whose gait period is not the design's). NaN when the record
    holds fewer cycles.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    w = t >= t[-1] - whole_cycle_span(periods) * period
    tc = ripple_crossings(t[w], v[w], period)
    cycles = round(2 * periods)
    if tc.size <= cycles:
        return math.nan
    return period_mean(t, v, float(tc[-1 - cycles]), float(tc[-1]))


def gait_period_means(t: FloatArray, v: FloatArray, period: float) -> FloatArray:
    """(time, mean of v over the gait period ending there) at every upward ripple crossing from the third on."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    tc = ripple_crossings(t, v, period)
    rows = [(tc[k], period_mean(t, v, float(tc[k - 2]), float(tc[k]))) for k in range(2, tc.size)]
    return np.array(rows) if rows else np.zeros((0, 2))


def settle_time(t: FloatArray, v: FloatArray, final: float, period: float, tol: float = 0.01) -> float:
    """Seconds after t[0] from which every gait-period mean of v stays within ``tol`` of ``final`` (NaN: never)."""
    gm = gait_period_means(t, v, period)
    if gm.shape[0] == 0:
        return math.nan
    bad = np.nonzero(np.abs(gm[:, 1] - final) > tol * abs(final))[0]
    if bad.size == 0:
        return float(gm[0, 0] - t[0])
    if bad[-1] + 1 >= gm.shape[0]:
        return math.nan
    return float(gm[bad[-1] + 1, 0] - t[0])


def overshoot_pct(t: FloatArray, v: FloatArray, target: float, previous: float, period: float) -> float:
    """How far the gait-period means of v go beyond ``target`` after a step from ``previous`` (%, ≥ 0)."""
    gm = gait_period_means(t, v, period)
    if gm.shape[0] == 0:
        return math.nan
    beyond = (gm[:, 1] - target) if target > previous else (target - gm[:, 1])
    return float(100 * max(0.0, beyond.max() / target))
