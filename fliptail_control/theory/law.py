"""The entrainment law (12) with the stiffness compensation term and ε of (15).

    u = ε(‖R† θ'‖) J θ' + K(v) θ − K(v_o) θ − K_c θ,      τ = B⁻¹ u              (12)
    K_c = B diag(k_c + k_c,1 … k_c + k_c,n) Bᵀ
    ε(x) = ρ_o + η (ω − x)                                                    (15)

(The OCR prints K(v) θ'; feedback linearisation needs K(v) θ, PAPER-NOTES.md item 3. The
k_c term moves the closed-loop stiffness from K_o to K_o + k_c B Bᵀ, item 4; ρ_o, ω and R†
then belong to the compensated body. The design card's k_c is the same on every motor; ``k_c_motor`` adds one gain
per motor, K_c = B diag(k_c + k_c,i) Bᵀ, the efficient design's knob, :mod:`~fliptail_control.theory.efficient`.)

Since K(v) − K(v_o) = (v − v_o) Λ, one evaluation is three small matrix-vector products on
matrices prepared once: no eigen-decomposition, no allocation beyond the result. The evaluation is
compiled (:func:`law_torque`), so the controller node, the offline loop and the batched loops all compute
the same τ to the last bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numba import njit

from fliptail_control.theory.errors import GainError
from fliptail_control.theory.oscillation import NaturalOscillation
from fliptail_sim.kernels import LANES, limit_command
from fliptail_sim.model import LocomotorModel, motor_gains
from fliptail_sim.plant import Plant
from fliptail_sim.state import state_size
from fliptail_sim.stepping import saturated
from fliptail_sim.validation import FliptailError, FloatArray, ModelError, in_range, matrix

__all__ = [
    "GAIN_NAMES",
    "GAIN_RANGES",
    "PARAMETER_OF",
    "EntrainmentGains",
    "EntrainmentLaw",
    "GainError",
    "KernelArrays",
    "SampledLaw",
    "check_gains",
    "closed_loop",
    "forced_torque",
    "forced_torque_lanes",
    "joint_state",
    "law_torque",
    "law_torque_lanes",
    "limited",
    "sampled_step",
]

#: The ROS parameter (snake_case) of each gain of :class:`EntrainmentGains` (the paper's symbols).
PARAMETER_OF: dict[str, str] = {"J": "inertia", "Lam": "stiffness_skew", "B": "actuation", "v_o": "v_o", "k_c": "k_c",
                                "k_c_motor": "k_c_motor", "rho_o": "rho_o", "omega": "omega", "eta": "eta",
                                "R_dagger": "r_dagger"}
#: Names of the gain parameters, in the order of :meth:`EntrainmentGains.as_parameters` (n: the joints).
GAIN_NAMES: tuple[str, ...] = ("n", *PARAMETER_OF.values())
#: Declared ranges of the scalar gains (their units in :data:`GAIN_UNITS`); a gain set must also be law (12)'s
#: for the body (:func:`check_gains`).
GAIN_RANGES: dict[str, tuple[float, float]] = {"v_o": (1e-3, 10.0), "k_c": (-10.0, 10.0), "rho_o": (-1e4, 1e4),
                                               "omega": (1e-3, 1e4), "eta": (0.0, 100.0)}
GAIN_UNITS: dict[str, str] = {"v_o": "m/s", "k_c": "N·m/rad", "rho_o": "1/s", "omega": "rad/s", "eta": "s"}
#: The compiled loops' form of a law: (P_J, P_Λ, diag(k_c + k_c,i) Bᵀ, R†, sc, F), sc = (ρ_o, ω, η, v_o, ω_r, φ_0, clock-driven),
#: τ = law_torque(...) then, when sc[6] ≠ 0, + F[0] cos(ω_r t + φ_0) + F[1] sin(ω_r t + φ_0) (:func:`forced_torque`).
KernelArrays = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
KERNEL_SCALARS = 7
#: Relative tolerance of the check that ρ_o, ω, R† are the natural oscillation's (they travel as doubles, exactly).
CONSISTENCY_RTOL = 1e-6


def _matrix(name: str, values: Sequence[float] | FloatArray, rows: int, cols: int) -> FloatArray:
    return matrix(name, values, rows, cols, GainError).copy()


@dataclass(frozen=True)
class EntrainmentGains:
    """The complete gain set of (12): J, Λ, B, v_o, k_c, the per-motor k_c,i (n), ρ_o, ω, η and R† (2 x n)."""

    J: FloatArray
    Lam: FloatArray
    B: FloatArray
    v_o: float
    k_c: float
    rho_o: float
    omega: float
    eta: float
    R_dagger: FloatArray
    k_c_motor: FloatArray = field(default_factory=lambda: np.zeros(0))  # none: n zeros, filled in

    def __post_init__(self) -> None:
        if np.asarray(self.k_c_motor).size == 0:
            object.__setattr__(self, "k_c_motor", np.zeros(self.J.shape[0]))

    @property
    def n(self) -> int:
        """Joints per chain."""
        return int(self.J.shape[0])

    @property
    def compensation(self) -> FloatArray:
        """k_c + k_c,i: the stiffness compensation of each motor, N·m/rad (K_c = B diag(·) Bᵀ)."""
        return self.k_c + self.k_c_motor

    def compensated(self, body: LocomotorModel) -> LocomotorModel:
        """The closed-loop body K_o + K_c these gains make of ``body`` (their natural oscillation's)."""
        return body.with_stiffness_compensation(self.k_c, self.k_c_motor)

    def compensation_text(self) -> str:
        """k_c in words, with the per-motor gains when there are any (for messages)."""
        text = f"k_c = {self.k_c:g} N·m/rad"
        return text + (f", k_c_motor = [{', '.join(f'{k:.4g}' for k in self.k_c_motor)}]" if self.k_c_motor.any() else "")

    @classmethod
    def from_design(cls, body: LocomotorModel, osc: NaturalOscillation, eta: float, k_c: float = 0.0,
                    k_c_motor: Sequence[float] | FloatArray = ()) -> EntrainmentGains:
        """Gains for the body ``body`` (uncompensated), the oscillation ``osc`` of the compensated
        body K_o + B diag(k_c + k_c,i) Bᵀ at v_o, and the slope η of ε (15)."""
        if osc.n != body.n:
            raise GainError(f"oscillation has {osc.n} joints, body has {body.n}")
        return cls.validated(
            J=body.J, Lam=body.Lam, B=body.B, v_o=osc.v_o, k_c=k_c, k_c_motor=k_c_motor, rho_o=osc.rho_o,
            omega=osc.omega, eta=eta, R_dagger=osc.R_dagger,
        )

    @classmethod
    def validated(cls, **g: Any) -> EntrainmentGains:
        """Check every gain (shapes against n = size of J, finiteness, η ≥ 0, ω > 0, B invertible); ``k_c_motor`` may be
        left out or empty (no per-motor compensation), otherwise it has n entries, each in k_c's range."""
        J = np.asarray(g["J"], dtype=float)
        n = round(math.sqrt(J.size)) if J.ndim < 2 else J.shape[0]
        if n < 2 or n * n != J.size:
            raise GainError(f"J must be an n x n matrix with n ≥ 2, got {J.size} entries")
        J = _matrix("inertia J", J, n, n)
        if not np.allclose(J, J.T) or np.linalg.eigvalsh(J).min() <= 0:
            raise GainError("inertia J must be symmetric positive definite")
        B = _matrix("actuation B", g["B"], n, n)
        if np.linalg.cond(B) > 1e12:
            raise GainError("actuation B must be invertible (τ = B⁻¹u)")
        scalars = {k: in_range(k, g[k], *GAIN_RANGES[k], GAIN_UNITS[k], GainError) for k in GAIN_RANGES}
        if scalars["omega"] <= 0:
            raise GainError(f"omega must be > 0 rad/s, got {scalars['omega']}")
        return cls(J=J, Lam=_matrix("stiffness_skew Λ", g["Lam"], n, n), B=B, R_dagger=_matrix("r_dagger R†", g["R_dagger"], 2, n),
                   k_c_motor=_motor_gains(g.get("k_c_motor", ()), n), **scalars)

    @classmethod
    def from_parameters(cls, params: Mapping[str, object]) -> EntrainmentGains:
        """From a flat mapping of the gain parameters (:data:`GAIN_NAMES`, matrices row-major), as :meth:`as_parameters` gives."""
        missing = [k for k in GAIN_NAMES if k not in params and k != "k_c_motor"]  # k_c_motor: none when left out
        if missing:
            raise GainError(f"missing gains: {', '.join(missing)}")
        n = params["n"]
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise GainError(f"n must be an integer ≥ 2, got {n!r}")
        for field_name, size in (("J", n * n), ("Lam", n * n), ("B", n * n), ("R_dagger", 2 * n)):
            name = PARAMETER_OF[field_name]
            got = np.asarray(params[name]).size
            if got != size:
                raise GainError(f"{name} ({field_name}) must have {size} entries for n = {n}, got {got}")
        return cls.validated(**{f: params[p] for f, p in PARAMETER_OF.items() if p in params})

    def as_parameters(self) -> dict[str, object]:
        """Flat ROS-parameter form (:data:`GAIN_NAMES`): floats and row-major float lists."""
        out: dict[str, object] = {"n": self.n}
        for f, p in PARAMETER_OF.items():
            value = getattr(self, f)
            out[p] = value.ravel().tolist() if isinstance(value, np.ndarray) else float(value)
        return out


def _motor_gains(values: object, n: int) -> FloatArray:
    """The per-motor compensation gains: none (n zeros) when empty, else n finite gains (:func:`fliptail_sim.model.
    motor_gains`, the one shape rule) in k_c's range."""
    lo, hi = GAIN_RANGES["k_c"]
    allowed = f"k_c_motor must be empty or {n} finite gains in [{lo:g}, {hi:g}] {GAIN_UNITS['k_c']}, one per motor"
    if isinstance(values, (str, bytes)):
        raise GainError(f"{allowed}, got {values!r}")
    try:
        k = motor_gains(values, n)  # type: ignore[arg-type]  # anything a client sent: refused here
    except (ModelError, ValueError, TypeError) as exc:
        raise GainError(f"{allowed}, got {values!r}") from exc
    if np.any(k < lo) or np.any(k > hi):
        raise GainError(f"{allowed}, got {k.tolist()!r}")
    return k


def check_gains(gains: EntrainmentGains, body: LocomotorModel, alpha_max: float = 10.0) -> float:
    """Refuse (GainError naming the gain) a set that is not law (12)'s for ``body``; returns its amplitude α.

    J, Λ, B must be the body's (to rounding); the natural oscillation of the compensated body
    K(v_o) + B diag(k_c + k_c,i) Bᵀ at v_o (Lemma 3.1, recomputed) must satisfy Assumption 2.1, and ρ_o, ω and R†
    must be its critical damping (5), frequency √Re λ_o and 2 [Im ℓ, Re ℓ]ᵀ for an amplitude
    α in (0, alpha_max] (Theorem 4.1). A set that passes entrains the body it is checked against.
    """
    from fliptail_control.theory.oscillation import natural_oscillation

    if gains.n != body.n:
        raise GainError(f"the gains are for n = {gains.n} joints, the body has {body.n}")
    for field_name, got, want in (("J", gains.J, body.J), ("Lam", gains.Lam, body.Lam), ("B", gains.B, body.B)):
        scale = float(np.abs(want).max())
        if not np.allclose(got, want, rtol=1e-9, atol=1e-12 * scale):
            worst = float(np.abs(got - want).max())
            raise GainError(f"{PARAMETER_OF[field_name]} ({field_name}) is not the body's (largest difference {worst:.3g}, "
                            f"entries up to {scale:.3g})")
    try:
        osc = natural_oscillation(gains.compensated(body), gains.v_o, 1.0)
    except FliptailError as exc:
        raise GainError(f"v_o = {gains.v_o:g} m/s with {gains.compensation_text()} has no natural oscillation: {exc}") from exc
    for name, value, expected in (("rho_o", gains.rho_o, osc.rho_o), ("omega", gains.omega, osc.omega)):
        if not math.isclose(value, expected, rel_tol=CONSISTENCY_RTOL):
            what = "critical damping ρ_o (5)" if name == "rho_o" else "frequency ω = √Re λ_o"
            raise GainError(f"{name} = {value:.9g} is not the {what} of K(v_o) + K_c at v_o = {gains.v_o:g} m/s, "
                            f"{gains.compensation_text()}: {expected:.9g}")
    unit = osc.R_dagger  # α = 1: R† = unit / α
    size, unit_size = float(np.linalg.norm(gains.R_dagger)), float(np.linalg.norm(unit))
    if not (math.isfinite(size) and size > 0.0):
        raise GainError(f"r_dagger (R†) must be a finite non-zero 2 x {gains.n} matrix, got norm {size:g}")
    direction, unit_direction = gains.R_dagger / size, unit / unit_size  # compared as directions: no overflow
    cosine = float(np.vdot(direction, unit_direction))
    if cosine <= 0.0 or float(np.linalg.norm(direction - cosine * unit_direction)) > CONSISTENCY_RTOL:
        raise GainError(f"r_dagger (R†) is not 2 [Im ℓ, Re ℓ]ᵀ of the natural oscillation at v_o = {gains.v_o:g} m/s, "
                        f"{gains.compensation_text()} for any amplitude")
    alpha = unit_size / size
    if alpha > alpha_max:
        raise GainError(f"r_dagger (R†) is for an amplitude α = {alpha:.4g} rad, more than {alpha_max:g} rad")
    return alpha


@njit(cache=True)
def law_torque(x: FloatArray, PJ: FloatArray, PL: FloatArray, kBt: FloatArray, Rd: FloatArray, rho_o: float, omega: float,
               eta: float, v_o: float, out: FloatArray) -> None:
    """τ = ε(‖R†θ'‖) P_J θ' + (v − v_o) P_Λ θ − diag(k_c + k_c,i) Bᵀ θ of (12) at x = (θ, θ', v, ...) into ``out``, ε of (15),
    element by element."""
    n = out.shape[0]
    r0 = 0.0
    r1 = 0.0
    for j in range(n):
        r0 += Rd[0, j] * x[n + j]
        r1 += Rd[1, j] * x[n + j]
    eps = rho_o + eta * (omega - math.sqrt(r0 * r0 + r1 * r1))
    v = x[2 * n]
    for i in range(n):
        a = 0.0
        b = 0.0
        c = 0.0
        for j in range(n):
            a += PJ[i, j] * x[n + j]
            b += PL[i, j] * x[j]
            c += kBt[i, j] * x[j]
        out[i] = eps * a + (v - v_o) * b - c

@njit(cache=True)
def forced_torque(t: float, F: FloatArray, omega_r: float, phi_0: float, out: FloatArray) -> None:
    """Adds a clock-driven term F[0] cos φ + F[1] sin φ, φ = ω_r t + φ_0, to the torques ``out``: the tracking law's
    feed-forward (:mod:`~fliptail_control.theory.tracking`), in the same kernels as law (12)'s feedback."""
    phi = omega_r * t + phi_0
    c = math.cos(phi)
    s = math.sin(phi)
    for i in range(out.shape[0]):
        out[i] += F[0, i] * c + F[1, i] * s


@njit(cache=True)
def forced_torque_lanes(t: float, F: FloatArray, sc: FloatArray, T: FloatArray) -> None:
    """The lane form of :func:`forced_torque` for the lanes whose scalars ``sc`` (7, L) mark a clock-driven law
    (sc[6] ≠ 0; ω_r, φ_0 in sc[4], sc[5]); F (2, n, L). Each lane's operations are the scalar form's, in its order."""
    n = T.shape[0]
    for ln in range(LANES):
        if sc[6, ln] != 0.0:
            phi = sc[4, ln] * t + sc[5, ln]
            c = math.cos(phi)
            s = math.sin(phi)
            for i in range(n):
                T[i, ln] += F[0, i, ln] * c + F[1, i, ln] * s


@njit(cache=True)
def law_torque_lanes(X: FloatArray, PJ: FloatArray, PL: FloatArray, kBt: FloatArray, Rd: FloatArray, sc: FloatArray, T: FloatArray,
         w: FloatArray) -> None:
    """The lane form of :func:`law_torque`: τ of (12) for every lane, its operations in its order, lane by lane.

    X (m, L) the states, T (n, L) the torques, w (4, L) work; the gains are (n, n, L) and (4, L) rows of the lanes."""
    n = T.shape[0]
    L = LANES
    r0, r1, eps, dv = w[0], w[1], w[2], w[3]
    for ln in range(L):
        r0[ln] = 0.0
        r1[ln] = 0.0
    for j in range(n):
        for ln in range(L):
            r0[ln] += Rd[0, j, ln] * X[n + j, ln]
            r1[ln] += Rd[1, j, ln] * X[n + j, ln]
    for ln in range(L):
        eps[ln] = sc[0, ln] + sc[2, ln] * (sc[1, ln] - math.sqrt(r0[ln] * r0[ln] + r1[ln] * r1[ln]))
        dv[ln] = X[2 * n, ln] - sc[3, ln]
    for i in range(n):
        for ln in range(L):
            r0[ln] = 0.0
            r1[ln] = 0.0
            T[i, ln] = 0.0
        for j in range(n):
            for ln in range(L):
                r0[ln] += PJ[i, j, ln] * X[n + j, ln]
                r1[ln] += PL[i, j, ln] * X[j, ln]
                T[i, ln] += kBt[i, j, ln] * X[j, ln]
        for ln in range(L):
            T[i, ln] = eps[ln] * r0[ln] + dv[ln] * r1[ln] - T[i, ln]


def closed_loop(plant: Plant, law: EntrainmentLaw | None) -> Callable[[FloatArray, object], FloatArray]:
    """x' of the continuous-time closed loop of Theorem 4.1: the body's derivative under law (12)'s torque at the same
    state (zero torque without a law), in the (state, held torque) form :func:`fliptail_sim.plant.rk4_advance` takes
    (the held torque is unused: the law is evaluated inside every stage)."""
    zero = np.zeros(plant.n)

    def f(s: FloatArray, _tau: object) -> FloatArray:
        return plant.derivative(s, zero if law is None else law.torque_at(s))

    return f


def joint_state(n: int, theta: FloatArray, dtheta: FloatArray, v: float, law: str) -> FloatArray:
    """(θ, θ', v) as one array for the kernels, refused (ValueError naming ``law``) unless θ and θ' have n entries."""
    theta = np.asarray(theta, dtype=float)
    dtheta = np.asarray(dtheta, dtype=float)
    if theta.shape != (n,) or dtheta.shape != (n,):
        raise ValueError(f"{law} of {n} joints needs θ and θ' of {n} entries each, got shapes {theta.shape} and "
                         f"{dtheta.shape}")
    return np.concatenate((theta, dtheta, (float(v),)))


class SampledLaw(Protocol):
    """What the sampled loop asks of a control law: τ at a full state x and its time t (law (12) ignores t; the
    tracking law of :mod:`~fliptail_control.theory.tracking` does not), and its form for the compiled loops."""

    n: int

    def torque_at(self, x: FloatArray, t: float = 0.0) -> FloatArray:
        """τ at state x and time t."""
        ...

    def kernel_arrays(self, t: float = 0.0) -> KernelArrays:
        """The arrays of :data:`KernelArrays` for this law in force from time t on."""
        ...


def limited(tau: FloatArray, limit: float) -> FloatArray:
    """The controller's command limit: ``tau`` itself when every |τ_i| ≤ ``limit``, else τ · (limit / max_i |τ_i|), the
    torque law (12) (or tracking) asked for, scaled down whole so that its direction is kept
    (:func:`~fliptail_sim.kernels.limit_command`, the compiled loops' form, computes it here too: the same numbers)."""
    if not max(map(abs, tau), default=0.0) > limit:
        return tau
    out = np.array(tau, dtype=float)
    limit_command(out, float(limit))
    return out


def sampled_step(plant: Plant, law: SampledLaw | None, x: FloatArray, control_period: float, step: float,
                 t: float = 0.0, torque_limit: float = math.inf, command_limit: float = math.inf
                 ) -> tuple[FloatArray, FloatArray]:
    """One control period of the sampled closed loop, as the graph runs it: τ of the law at (x, t) (zero without a
    law), scaled down whole to ``command_limit`` as the controller does (:func:`~fliptail_sim.kernels.limit_command`),
    saturated at ±``torque_limit`` as the simulator does (:func:`~fliptail_sim.stepping.saturated`), held while
    the body is integrated by RK4 steps of at most ``step``. Returns (the τ applied, the next state)."""
    tau = np.zeros(plant.n) if law is None else saturated(limited(law.torque_at(x, t), command_limit), torque_limit)
    with np.errstate(all="ignore"):
        return tau, plant.advance(x, tau, control_period, step)


class EntrainmentLaw:
    """Law (12) as an object: ``torque(θ, θ', v)`` returns τ = B⁻¹u.

    Prepared once: P_J = B⁻¹J, P_Λ = B⁻¹Λ and B⁻¹ B diag(k) Bᵀ = diag(k) Bᵀ, so that
    τ = ε(‖R†θ'‖) P_J θ' + (v − v_o) P_Λ θ − diag(k_c + k_c,i) Bᵀ θ.
    """

    def __init__(self, gains: EntrainmentGains) -> None:
        self.gains = gains
        B_inv = np.linalg.inv(gains.B)
        self._PJ = np.ascontiguousarray(B_inv @ gains.J)
        self._PL = np.ascontiguousarray(B_inv @ gains.Lam)
        self._kBt = np.ascontiguousarray(gains.compensation[:, None] * gains.B.T)
        self._Rd = np.ascontiguousarray(gains.R_dagger, dtype=float)
        self._rho_o = float(gains.rho_o)
        self._omega = float(gains.omega)
        self._eta = float(gains.eta)
        self._v_o = float(gains.v_o)
        self.n = gains.n

    def prepared(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(P_J, P_Λ, diag(k_c + k_c,i) Bᵀ, R†): the matrices :meth:`torque` uses, for compiled forms of the same law."""
        return self._PJ, self._PL, self._kBt, self._Rd

    def epsilon(self, x: float) -> float:
        """ε(x) = ρ_o + η(ω − x) (15)."""
        return self._rho_o + self._eta * (self._omega - x)

    def torque(self, theta: FloatArray, dtheta: FloatArray, v: float, t: float = 0.0) -> FloatArray:
        """Joint torques τ = B⁻¹u of (12) at state (θ, θ', v) (compiled: :func:`law_torque`); autonomous, t unused."""
        out = np.empty(self.n)
        law_torque(joint_state(self.n, theta, dtheta, v, "law (12)"), self._PJ, self._PL, self._kBt, self._Rd, self._rho_o,
                   self._omega, self._eta, self._v_o, out)
        return out

    def torque_at(self, x: FloatArray, t: float = 0.0) -> FloatArray:
        """τ of (12) at a full state x = (θ, θ', v, x_o) (:mod:`fliptail_sim.state`), compiled like :meth:`torque`.
        The law is autonomous: the time t (taken for the tracking law's interface) does not enter."""
        x = np.asarray(x, dtype=float)
        if x.shape != (state_size(self.n),):
            raise ValueError(f"law (12) of {self.n} joints needs a state of 2n+2 = {state_size(self.n)} entries, got shape {x.shape}")
        out = np.empty(self.n)
        law_torque(x, self._PJ, self._PL, self._kBt, self._Rd, self._rho_o, self._omega, self._eta, self._v_o, out)
        return out

    def scalars(self) -> FloatArray:
        """(ρ_o, ω, η, v_o): the scalars :func:`law_torque` takes beside :meth:`prepared`."""
        return np.array([self._rho_o, self._omega, self._eta, self._v_o])

    def kernel_arrays(self, t: float = 0.0) -> KernelArrays:
        """What the compiled loops take for this law from time t on (:data:`KernelArrays`): law (12) has no
        clock-driven term (sc[6] = 0, F = 0)."""
        sc = np.zeros(KERNEL_SCALARS)
        sc[:4] = self.scalars()
        return self._PJ, self._PL, self._kBt, self._Rd, sc, np.zeros((2, self.n))

    def input(self, theta: FloatArray, dtheta: FloatArray, v: float) -> FloatArray:
        """u = B τ of (12)."""
        return self.gains.B @ self.torque(theta, dtheta, v)
