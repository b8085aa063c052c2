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
