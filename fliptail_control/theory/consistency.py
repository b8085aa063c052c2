"""The consistency condition v_o = f(v_o, α) of Theorem 3.1, exactly and by (10).

For θ ≡ ϑ(t) = Re[z e^{jωt}], the rectifier (2) is the linear T-periodic equation
v' + ξ(t) v + φ(t) = 0 whose unique periodic solution ℘(t) is (7); f(v_o, α) is its average.

Both ξ(t) and φ(t) are quadratic in ϑ, so they hold only a mean and a second harmonic:

    ξ(t) = Ξ_0 + 2 Re[Ξ_1 e^{j2ωt}],   Ξ_0 = c + ½ Re(zᴴ C z),  Ξ_1 = ¼ zᵀ C z
    φ(t) = Φ_0 + 2 Re[Φ_1 e^{j2ωt}],   Φ_0 = ½ ω Im(zᴴ Q z),    Φ_1 = ¼ (−2ω² zᵀ S z + jω zᵀ Q z)

and ℘ = Σ_k V_k e^{j2kωt} solves the tridiagonal system
(j2kω + Ξ_0) V_k + Ξ_1 V_{k−1} + Ξ̄_1 V_{k+1} = −Φ_k. Its coefficients decay faster than
geometrically, so truncating at |k| ≤ N and doubling N until V_0 stops changing gives f to
machine precision: an exact evaluation of (7) over one period, with no transient simulated.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import zgtsv
from scipy.optimize import brentq

from fliptail_control.theory.errors import InfeasibleTarget
from fliptail_control.theory.oscillation import NaturalOscillation, natural_oscillation
from fliptail_sim.model import LocomotorModel
from fliptail_sim.validation import AssumptionViolation, FliptailError, choice, positive

__all__ = [
    "METHODS",
    "InfeasibleTarget",
    "average_speed",
    "average_speed_fbar",
    "consistency_amplitude",
    "consistent_speed",
    "fastest_consistent_speed",
    "speed_function",
    "stiffness_for_speed",
]

Method = Literal["exact", "fbar"]
METHODS: tuple[str, ...] = ("exact", "fbar")

_MAX_HARMONICS = 4096


@dataclass(frozen=True)
class RectifierHarmonics:
    """Mean and second-harmonic coefficients of ξ(t) and φ(t) along ϑ (see module docstring)."""

    xi0: float
    xi1: complex
    phi0: float
    phi1: complex
    omega: float


def rectifier_harmonics(model: LocomotorModel, osc: NaturalOscillation) -> RectifierHarmonics:
    """Ξ_0, Ξ_1, Φ_0, Φ_1 of (9) evaluated on the natural oscillation ϑ(t) = Re[z e^{jωt}]."""
    return gait_harmonics(model, osc.z, osc.omega)


def gait_harmonics(model: LocomotorModel, z: np.ndarray, omega: float) -> RectifierHarmonics:
    """Ξ_0, Ξ_1, Φ_0, Φ_1 of (9) on any harmonic gait θ(t) = Re[z e^{jωt}] (see module docstring)."""
    w = float(omega)
    zC = model.C @ z
    zQ = model.Q @ z
    return RectifierHarmonics(
        xi0=float(model.c + 0.5 * np.real(np.vdot(z, zC))),
        xi1=complex(0.25 * (z @ zC)),
        phi0=float(0.5 * w * np.imag(np.vdot(z, zQ))),
        phi1=complex(0.25 * (-2.0 * w * w * (z @ (model.S @ z)) + 1j * w * (z @ zQ))),
        omega=w,
    )


def periodic_solution_coefficients(h: RectifierHarmonics, N: int) -> np.ndarray:
    """V_{−N..N} of ℘(t) = Σ V_k e^{j2kωt}, truncated at |k| ≤ N (tridiagonal solve). The harmonics are checked
    finite here (ValueError, as solve_banded's own check would), once instead of on every array it builds.

    The solve is LAPACK's zgtsv, the routine ``scipy.linalg.solve_banded((1, 1), ...)`` calls, called directly: the
    same numbers, without the wrapper's checks and copies (two thirds of a design's time went to them)."""
    if not all(map(cmath.isfinite, (h.xi0, h.xi1, h.phi0, h.phi1, h.omega))):
        raise ValueError(f"the rectifier's harmonics must be finite, got {h}")
    k = np.arange(-N, N + 1)
    diagonal = 1j * 2.0 * h.omega * k + h.xi0
    above = np.full(2 * N, np.conj(h.xi1), dtype=complex)  # coefficient of V_{k+1} in row k
    below = np.full(2 * N, h.xi1, dtype=complex)  # coefficient of V_{k−1} in row k
    rhs = np.zeros(2 * N + 1, dtype=complex)
    rhs[N] = -h.phi0
    rhs[N + 1] = -h.phi1
    rhs[N - 1] = -np.conj(h.phi1)
    *_, x, info = zgtsv(below, diagonal, above, rhs, 1, 1, 1, 1)
    if info > 0:
        raise LinAlgError("singular matrix")
    return x


def periodic_mean(h: RectifierHarmonics, rtol: float = 1e-14) -> float:
    """The average of the periodic solution ℘ of (7), to ``rtol``."""
    return float(periodic_harmonics(h, rtol)[0].real)


def periodic_harmonics(h: RectifierHarmonics, rtol: float = 1e-14) -> tuple[complex, complex]:
    """(V_0, V_1) of the periodic solution ℘ of (7): its mean and its e^{j2ωt} coefficient, V_0 to ``rtol``."""
    N = 8
    V = periodic_solution_coefficients(h, N)
    prev = V[N].real
    while N < _MAX_HARMONICS:
        N *= 2
        V = periodic_solution_coefficients(h, N)
        cur = V[N].real
        if abs(cur - prev) <= rtol * max(abs(cur), 1e-300) + 1e-300:
            break
        prev = cur
    return complex(V[N]), complex(V[N + 1])


def average_speed(model: LocomotorModel, v_o: float, alpha: float, osc: NaturalOscillation | None = None) -> float:
    """f(v_o, α): the exact average of the periodic solution (7) (Theorem 3.1)."""
    osc = natural_oscillation(model, v_o, alpha) if osc is None else osc.with_amplitude(alpha)
    return periodic_mean(rectifier_harmonics(model, osc))


def average_speed_fbar(model: LocomotorModel, v_o: float, alpha: float, osc: NaturalOscillation | None = None) -> float:
    """f̄(v_o, α) = ω ẑᵀ Q̃ ẑ / (ẑᵀ C̃ ẑ + 2c/α²), the averaged approximation (10).

    Q̃_ij = Q_ij sin(φ_i − φ_j), C̃_ij = C_ij cos(φ_i − φ_j), ẑ_i = |z_i|/‖z‖.
    """
    osc = natural_oscillation(model, v_o, alpha) if osc is None else osc.with_amplitude(alpha)
    ph = np.angle(osc.z)
    zh = np.abs(osc.mode_shape)
    dph = ph[:, None] - ph[None, :]
    Qt = model.Q * np.sin(dph)
    Ct = model.C * np.cos(dph)
    return float(osc.omega * (zh @ Qt @ zh) / (zh @ Ct @ zh + 2.0 * model.c / osc.alpha**2))


def speed_function(method: str) -> Callable[..., float]:
    """f (``'exact'``) or f̄ (``'fbar'``)."""
    return average_speed if choice("method", method, METHODS) == "exact" else average_speed_fbar


def _first_crossing(g: Callable[[float], float], grid: np.ndarray, rising: bool) -> tuple[float, float] | None:
    """First bracket [a, b] of the grid where g changes sign upwards (``rising``) or downwards.

    Grid points where Assumption 2.1 fails are skipped (they break the bracket).
    """
    prev_x: float | None = None
    prev_g: float | None = None
    for x in grid:
        try:
            gx = g(float(x))
        except AssumptionViolation:
            prev_x, prev_g = None, None
            continue
        if prev_x is not None and prev_g is not None and ((prev_g < 0.0 <= gx) if rising else (prev_g > 0.0 >= gx)):
            return prev_x, float(x)
        prev_x, prev_g = float(x), gx
    return None


def consistency_amplitude(
    model: LocomotorModel,
    v_o: float,
    method: str = "exact",
    alpha_max: float = 3.0,
    grid: int = 60,
) -> float:
    """The smallest α in (0, α_max] with v_o = f(v_o, α) (Theorem 3.1).

    Raises
    ------
    InfeasibleTarget : no α ≤ α_max is consistent; ``reachable`` is the largest speed that a
        natural oscillation of amplitude ≤ α_max reaches on this body.
    AssumptionViolation : Assumption 2.1 fails at v_o.
    """
    f = speed_function(method)
    v_o = positive("target speed v_o", v_o, "m/s")
    osc = natural_oscillation(model, v_o, 1.0)
    g = lambda a: f(model, v_o, a, osc) - v_o
    alphas = np.linspace(alpha_max / grid, alpha_max, grid)
    a0 = alpha_max / grid / 10.0
    bracket = _first_crossing(g, np.concatenate([[a0], alphas]), rising=True)
    if bracket is None:
        fastest = fastest_consistent_speed(model, a0, alpha_max, method)
        if fastest is not None and v_o < fastest[1] and g(a0) < 0.0 < g(fastest[0]):
            return float(brentq(g, a0, fastest[0], xtol=1e-13, rtol=1e-12))  # two roots between grid points, near the peak
        best = None if fastest is None else fastest[1]
        # the limit as printed is reachable: rounded down
        reach = f"at most {math.floor(best * 1e4) / 1e4:.4f} m/s" if best is not None else "no positive speed"
        raise InfeasibleTarget(
            f"{v_o:g} m/s is not reachable with amplitude α ≤ {alpha_max:g} rad at this stiffness; {reach}",
            v_o,
            best,
        )
    return float(brentq(g, *bracket, xtol=1e-13, rtol=1e-12))


def fastest_consistent_speed(model: LocomotorModel, alpha_lo: float, alpha_hi: float, method: str = "exact",
                             grid: int = 7) -> tuple[float, float] | None:
    """(α, v) of the fastest consistent design with α in [alpha_lo, alpha_hi]: the largest intersection of Fig. 7.

    The consistent speed grows with α and, on a stiff body, peaks inside a wide range (at κ_eff = 10
    near α = 2.55 rad at the defaults) and falls beyond it. A grid, then a bounded search around its
    best point. None when no α in the range has a consistent speed.
    """
    key = (float(alpha_lo), float(alpha_hi), method, grid)
    kept: dict = model.__dict__.setdefault("_fastest", {})  # a pure function of the read-only model: once per range
    if key not in kept:
        kept[key] = _fastest_consistent_speed(model, alpha_lo, alpha_hi, method, grid)
    return kept[key]


def _fastest_consistent_speed(model: LocomotorModel, alpha_lo: float, alpha_hi: float, method: str,
                              grid: int) -> tuple[float, float] | None:
    from scipy.optimize import minimize_scalar

    def speed(a: float) -> float:
        try:
            return consistent_speed(model, a, method)
        except FliptailError:
            return -math.inf

    alphas = np.linspace(alpha_lo, alpha_hi, grid)
    speeds = [speed(float(a)) for a in alphas]
    i = int(np.argmax(speeds))
    if not math.isfinite(speeds[i]):
        return None
    best = (float(alphas[i]), float(speeds[i]))
    if 0 < i < grid - 1:
        res = minimize_scalar(lambda a: -speed(float(a)), bounds=(alphas[i - 1], alphas[i + 1]), method="bounded",
                              options={"xatol": 1e-4})
        if -res.fun > best[1]:
            best = (float(res.x), float(-res.fun))
    return best


def consistent_speed(
    model: LocomotorModel,
    alpha: float,
    method: str = "exact",
    v_min: float = 1e-3,
    v_max: float = 2.0,
    grid: int = 200,
    near: float | None = None,
) -> float:
    """The speed v_o > 0 with v_o = f(v_o, α) at fixed α: the intersection of Fig. 7.

    The first intersection in [v_min, v_max] where f(x, α) − x falls through zero (the curve
    crosses the diagonal from above, as in Fig. 7) is returned. Speeds where Assumption
    2.1 fails (at low v the eigenvalues of M(v) are real and no oscillation exists) are skipped.
    ``near``: a speed close to the answer (a design one step away on the loop's path or in its search): when the
    curve falls through the diagonal within NEAR_SPEED of it, that crossing is refined (two evaluations and a
    short bracket, where the grid takes up to 150 below 0.3 m/s); otherwise the grid as without it.
    """
    f = speed_function(method)
    g = lambda v: f(model, v, alpha) - v
    bracket = None
    if near is not None and math.isfinite(near) and near > 0.0:
        bracket = _near_crossing(g, max(v_min, near / NEAR_SPEED), min(v_max, near * NEAR_SPEED), rising=False)
    if bracket is None:
        bracket = _first_crossing(g, np.geomspace(v_min, v_max, grid), rising=False)
    if bracket is None:
        raise InfeasibleTarget(
            f"no speed in [{v_min:g}, {v_max:g}] m/s is consistent with α = {alpha:g} rad on this body",
            float("nan"),
            None,
        )
    return float(brentq(g, *bracket, xtol=1e-13, rtol=1e-12))


#: The bracket a ``near`` speed opens for :func:`consistent_speed`: [near / NEAR_SPEED, near × NEAR_SPEED].
NEAR_SPEED = 1.15


def _near_crossing(g: Callable[[float], float], a: float, b: float, rising: bool) -> tuple[float, float] | None:
    """[a, b] when g crosses zero in it upwards (``rising``: g(a) < 0 < g(b)) or downwards (g(a) > 0 ≥ g(b)); None
    otherwise, and when [a, b] is empty or not finite or Assumption 2.1 fails at an end (the callers' warm start,
    which then falls back to their grid)."""
    if not (math.isfinite(a) and math.isfinite(b) and a < b):
        return None
    try:
        ga, gb = g(a), g(b)
    except AssumptionViolation:
        return None
    return (a, b) if ((ga < 0.0 < gb) if rising else (ga > 0.0 >= gb)) else None


def stiffness_for_speed(
    model: LocomotorModel,
    v_o: float,
    alpha: float,
    k_c_min: float,
    k_c_max: float,
    method: str = "exact",
    grid: int = 24,
    near: float | None = None,
) -> float:
    """The stiffness compensation k_c in [k_c_min, k_c_max] whose closed-loop body
    K_o + k_c B Bᵀ reaches v_o at amplitude α (Section V.C, Figs. 7-8): the first upward crossing of
    f(v_o, α) − v_o over a grid of the range, refined by Brent's method.

    ``near``: a k_c close to the answer (the speed loop's design in force, whose design speed differs from v_o by
    one update). When f(v_o, α) − v_o crosses upwards within an eighth of a grid step of it, that crossing is refined
    instead (two evaluations and a short bracket, against the grid's up to 24); otherwise the grid as without it.

    Raises
    ------
    InfeasibleTarget : v_o is outside the speeds reachable in that k_c range; ``reachable`` is
        the largest speed reached (at whichever k_c in range gives it).
    """
    v_o = positive("target speed v_o", v_o, "m/s")
    f = speed_function(method)

    def g(k_c: float) -> float:
        return f(model.with_stiffness_compensation(k_c), v_o, alpha) - v_o

    ks = np.linspace(k_c_min, k_c_max, grid)
    half = (k_c_max - k_c_min) / (grid - 1) / 8
    bracket = None if near is None else _near_crossing(g, max(k_c_min, near - half), min(k_c_max, near + half), rising=True)
    if bracket is None:
        bracket = _first_crossing(g, ks, rising=True)
    if bracket is None:
        for end in (ks[0], ks[-1]):  # a speed at an end of the range, to rounding (the design a κ_eff request made there)
            try:
                if abs(g(float(end))) <= 1e-9 * v_o:
                    return float(end)
            except AssumptionViolation:
                pass
        speeds = []
        for k in ks:
            try:
                speeds.append(consistent_speed(model.with_stiffness_compensation(float(k)), alpha, method))
            except (InfeasibleTarget, AssumptionViolation):
                continue
        rng = f"at α = {alpha:g} rad with stiffness compensation in [{k_c_min:.3g}, {k_c_max:.3g}] N·m/rad"
        if speeds and v_o < min(speeds):  # too slow: the slowest consistent design of the range, rounded up
            slowest = min(speeds)
            raise InfeasibleTarget(f"{v_o:g} m/s is too slow to reach {rng}; at least {math.ceil(slowest * 1e4) / 1e4:.4f} m/s",
                                   v_o, max(speeds), lowest=slowest)
        best = max(speeds) if speeds else None
        reach = f"at most {math.floor(best * 1e4) / 1e4:.4f} m/s" if best is not None else "no positive speed"
        raise InfeasibleTarget(f"{v_o:g} m/s is not reachable {rng}; {reach}", v_o, best,
                               lowest=min(speeds) if speeds else None)
    return float(brentq(g, *bracket, xtol=1e-14, rtol=1e-12))
