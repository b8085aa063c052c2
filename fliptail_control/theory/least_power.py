"""Average power of a harmonic gait on the model (1)-(2), and the least-power gait for a given speed.

Blair & Iwasaki (IEEE TAC 56(1), 2011, "Optimal gaits for mechanical rectifier systems") reduce the
least-power gait of a rectifier to a generalised eigenvalue problem at each frequency. On (1)-(2):

**Power.** Along θ(t) = Re[z e^{jωt}] the actuator power is P = uᵀθ' with u = Jθ'' + Dθ' + K(v)θ
from (1). J and K_o are symmetric, so θ'ᵀJθ'' + θ'ᵀK_oθ = d/dt(½θ'ᵀJθ' + ½θᵀK_oθ) averages to
zero over a period, and the average power is what the water takes:

    P̄ = ⟨θ'ᵀDθ'⟩ + ⟨v θ'ᵀΛθ⟩.

With g(t) = θ'ᵀΛθ = G_0 + 2 Re[G_1 e^{j2ωt}], G_0 = ½ ω Im(zᴴΛz), G_1 = ¼ jω zᵀΛz, and the
periodic speed v = Σ V_k e^{j2kωt} of (7) (``consistency.periodic_harmonics``), exactly

    P̄ = ½ ω² zᴴDz + V_0 G_0 + 2 Re(V_1 Ḡ_1)                                     (P)

(the last term is the speed ripple's share; it is fourth order in ‖z‖).

**Quadratic forms.** Dropping the ripple (v ≡ v̄, V_1 = 0), speed and power are Hermitian forms in z:

    v̄ (c + ½ zᴴCz) + ½ ω zᴴ Q_h z = 0        (the mean of (2); Q_h = (Q − Qᵀ)/2j)
    P̄ = zᴴ P z,   P = ½ ω² D + ½ v̄ ω Λ_h   (Λ_h = (Λ − Λᵀ)/2j)

so a gait swims at v̄ exactly when zᴴ W z = 2 v̄ c with W = −ω Q_h − v̄ C. With P positive definite,
the least power for v̄ at ω is min zᴴPz subject to zᴴWz = 2v̄c, which is

    P̄_min(ω) = 2 v̄ c / λ_max,   W x = λ P x,                                   (E)

λ_max the largest generalised eigenvalue and z its eigenvector x scaled to meet the constraint
(no gait swims forward at ω when λ_max ≤ 0). The floor is the minimum of (E) over ω.

**Ripple included.** The eigenvector is then rescaled so that the exact mean V_0 of (7) is v̄, and
(P) gives the power with the ripple: the floor this module reports. The eigenvector remains the
optimal shape to second order; :func:`least_power_gait` says how much the rescaling changed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import brentq, minimize_scalar

from fliptail_control.theory.consistency import gait_harmonics, periodic_harmonics
from fliptail_control.theory.errors import InfeasibleTarget
from fliptail_sim.model import LocomotorModel
from fliptail_sim.validation import FliptailError, positive

__all__ = ["LeastPowerGait", "average_power", "gait_speed", "least_power_gait", "power_floor", "power_forms"]


def _hermitian_part_of_skew(A: np.ndarray) -> np.ndarray:
    """A_h = (A − Aᵀ)/2j, so that Im(zᴴAz) = zᴴ A_h z for real A."""
    return (A - A.T) / 2j


def gait_speed(model: LocomotorModel, z: np.ndarray, omega: float) -> float:
    """The exact average speed V_0 of (7) along θ(t) = Re[z e^{jωt}]."""
    return float(periodic_harmonics(gait_harmonics(model, np.asarray(z, dtype=complex), omega))[0].real)


def average_power(model: LocomotorModel, z: np.ndarray, omega: float) -> float:
    """P̄ = ⟨uᵀθ'⟩ along θ(t) = Re[z e^{jωt}] with the periodic speed of (7), ripple included (P), W."""
    z = np.asarray(z, dtype=complex)
    w = float(omega)
    V0, V1 = periodic_harmonics(gait_harmonics(model, z, w))
    G0 = 0.5 * w * float(np.imag(np.vdot(z, model.Lam @ z)))
    G1 = 0.25j * w * complex(z @ (model.Lam @ z))
    return float(0.5 * w * w * np.real(np.vdot(z, model.D @ z)) + V0.real * G0 + 2.0 * np.real(V1 * np.conj(G1)))


def power_forms(model: LocomotorModel, v: float, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """(P, W) of the module docstring: P̄ = zᴴPz and v̄ = v exactly when zᴴWz = 2 v c (ripple dropped)."""
    w = float(omega)
    P = 0.5 * w * w * model.D + 0.5 * v * w * _hermitian_part_of_skew(model.Lam)
    W = -w * _hermitian_part_of_skew(model.Q) - v * model.C
    return P, W


@dataclass(frozen=True)
class LeastPowerGait:
    """The least-power harmonic gait θ(t) = Re[z e^{jωt}] for the mean speed ``speed`` at ``omega``."""

    speed: float
    omega: float
    z: np.ndarray  # phase reference ∠z_n = 0, like the natural oscillation's
    power: float  # P̄ with the ripple (P), W
    power_quadratic: float  # 2 v c / λ_max of (E), ripple dropped, W
    scale: float  # amplitude factor the exact speed asked of the eigenvector scaled by (E)

    @property
    def amplitudes_deg(self) -> np.ndarray:
        return np.degrees(np.abs(self.z))

    @property
    def phases_deg(self) -> np.ndarray:
        """∠z_i in degrees, in [0, 360) (the reference joint's ±1e-16 of rounding reads 0, not 360 or 5e-16)."""
        p = np.degrees(np.angle(self.z)) % 360.0
        p[(p >= 360.0 - 1e-9) | (p < 1e-9)] = 0.0
        return p

    @property
    def period(self) -> float:
        return 2.0 * math.pi / self.omega

    def cost_of_transport(self, mass: float) -> float:
        """Energy per distance over weight, P̄ / (m g v̄), for a body of total mass ``mass`` (kg)."""
        return self.power / (positive("mass", mass, "kg") * 9.80665 * self.speed)


def least_power_gait(model: LocomotorModel, speed: float, omega: float) -> LeastPowerGait:
    """The least-power gait for mean speed ``speed`` at frequency ``omega`` by (E), then rescaled so that
    the exact mean of (7) is ``speed`` and its power evaluated with the ripple by (P).

    Raises
    ------
    InfeasibleTarget : no gait at ω swims forward at this speed (λ_max ≤ 0), or the exact speed of
        the optimal shape never reaches ``speed``.
    FliptailError : P is not positive definite at (v, ω), so (E) has no minimum.
    """
    v = positive("speed", speed, "m/s")
    w = positive("omega", omega, "rad/s")
    if model.c <= 0.0:
        raise FliptailError("the least-power gait needs c > 0 (μ_t > 0): with c = 0 the power for any speed tends to 0 "
                            "as the amplitude does")
    P, W = power_forms(model, v, w)
    if np.linalg.eigvalsh(P).min() <= 0.0:
        raise FliptailError(f"the power form P is not positive definite at v = {v:g} m/s, ω = {w:g} rad/s")
    lam, X = eigh(W, P)
    if lam[-1] <= 0.0:
        raise InfeasibleTarget(f"no gait at ω = {w:g} rad/s swims forward", v, None)
    x = X[:, -1]
    x = x * np.exp(-1j * np.angle(x[-1]))  # ∠z_n = 0
    x = x * math.sqrt(2.0 * v * model.c / float(np.real(np.vdot(x, W @ x))))
    p_quad = 2.0 * v * model.c / float(lam[-1])

    def excess(s: float) -> float:
        return gait_speed(model, s * x, w) - v

    hi = 1.0
    while excess(hi) < 0.0:
        hi *= 1.5
        if hi > 20.0:
            raise InfeasibleTarget(f"the least-power shape at ω = {w:g} rad/s never swims at {v:g} m/s", v, None)
    lo = hi / 1.5 if hi > 1.0 else 0.5
    while excess(lo) > 0.0:
        lo /= 1.5
    s = float(brentq(excess, lo, hi, xtol=1e-13, rtol=1e-12))
    z = s * x
    return LeastPowerGait(v, w, z, average_power(model, z, w), p_quad, s)


def power_floor(model: LocomotorModel, speed: float, omega_range: tuple[float, float] = (0.5, 30.0),
                grid: int = 60) -> LeastPowerGait:
    """The least-power harmonic gait for mean speed ``speed`` over all frequencies in ``omega_range``:
    a log grid of (E), then a bounded search around its best point (power with the ripple, (P))."""
    lo, hi = (positive("omega range", x, "rad/s") for x in omega_range)
    if hi <= lo:
        raise FliptailError(f"omega range must be increasing, got {omega_range}")

    def power(w: float) -> float:
        try:
            return least_power_gait(model, speed, w).power
        except (InfeasibleTarget, FliptailError):
            return math.inf

    ws = np.geomspace(lo, hi, grid)
    ps = [power(float(w)) for w in ws]
    i = int(np.argmin(ps))
    if not math.isfinite(ps[i]):
        raise InfeasibleTarget(f"no harmonic gait with ω in [{lo:g}, {hi:g}] rad/s swims at {speed:g} m/s", speed, None)
    a, b = ws[max(i - 1, 0)], ws[min(i + 1, grid - 1)]
    with np.errstate(invalid="ignore"):  # an infeasible ω inside the bracket is +inf: Brent's parabola through it is
        # NaN and falls back to golden section (numpy warned "invalid value in scalar subtract" on every such world)
        res = minimize_scalar(power, bounds=(a, b), method="bounded", options={"xatol": 1e-5})
    w = float(res.x) if res.fun < ps[i] else float(ws[i])
    return least_power_gait(model, speed, w)
