"""The paper's "standard method" beside law (12): a fixed periodic command tracked by feedback.

The reference is the design's natural oscillation, used as a clock-driven command instead of a limit cycle:

    θ_ref(t) = Re[z e^{jφ(t)}],   φ(t) = ω t + φ_0                                       (3)

with z (‖z‖ = α) and ω the oscillation law (12) would entrain to (the same gain set: :func:`check_gains` gives
α, Lemma 3.1 gives z/α and ω). It is tracked by computed-torque PD feedback on the model (1):

    u = J (θ''_ref − 2ω_c e' − ω_c² e) + μ J θ' + K(v) θ,    e = θ − θ_ref,   τ = B⁻¹ u

On the model this makes every joint's error critically damped, e'' + 2ω_c e' + ω_c² e = 0 (the stated gain rule:
P = ω_c² J, D = 2ω_c J after the model's own terms are cancelled), with the bandwidth ω_c a multiple of the gait
frequency (``bandwidth``, ω_c = bandwidth × ω). Expanded on matrices prepared once,

    τ = B⁻¹J Re[w e^{jφ}] + (μ − 2ω_c) B⁻¹J θ' + B⁻¹(K_o − ω_c² J) θ + v B⁻¹Λ θ,   w = (ω_c + jω)² z

(θ''_ref + 2ω_c θ'_ref + ω_c² θ_ref = Re[(ω_c + jω)² z e^{jφ}]).

Where law (12) is autonomous (its phase is the body's), tracking is driven by time: the law takes the state's time
stamp. When the speed loop or the designer changes the gains, the new reference continues the old one's phase at
the first state it answers (:meth:`TrackingLaw.following`), so a redesign changes the gait's amplitude and shape,
never its phase, in the graph and offline alike.
"""

from __future__ import annotations

import cmath
from dataclasses import dataclass

import numpy as np

from fliptail_control.theory.law import (
    EntrainmentGains,
    EntrainmentLaw,
    GainError,
    KernelArrays,
    check_gains,
    forced_torque,
    joint_state,
    law_torque,
)
from fliptail_control.theory.oscillation import ComplexArray, natural_oscillation
from fliptail_sim.model import LocomotorModel
from fliptail_sim.state import state_size
from fliptail_sim.validation import FloatArray, in_range

__all__ = ["BANDWIDTH_RANGE", "CONTROLLERS", "DEFAULT_BANDWIDTH", "TrackingLaw", "TrackingRule"]

#: The controllers a run may use: law (12), or the fixed periodic command tracked by PD feedback.
CONTROLLERS: tuple[str, ...] = ("entrainment", "tracking")
#: Default tracking bandwidth ω_c / ω: four times the gait frequency (critically damped error, settling in about
#: 6/ω_c ≈ a quarter period), low enough beside a 200 Hz control rate (ω_c T ≈ 0.1 for ω ≈ 5 rad/s).
DEFAULT_BANDWIDTH = 4.0
#: Allowed bandwidths ω_c / ω.
BANDWIDTH_RANGE: tuple[float, float] = (0.1, 50.0)


@dataclass(frozen=True)
class TrackingRule:
    """How a gain set of (12) becomes a tracking law: the body the gains are for and the bandwidth ω_c / ω."""

    model: LocomotorModel
    bandwidth: float = DEFAULT_BANDWIDTH

    def __post_init__(self) -> None:
        object.__setattr__(self, "bandwidth", in_range("tracking bandwidth", self.bandwidth, *BANDWIDTH_RANGE,
                                                       "× the gait frequency", GainError))

    def law(self, gains: EntrainmentGains | EntrainmentLaw, previous: object = None,
            model: LocomotorModel | None = None) -> TrackingLaw:
        """The tracking law of ``gains`` (checked as law (12)'s for ``model``, default this rule's), continuing the
        phase of ``previous`` if it is a tracking law."""
        g = gains.gains if isinstance(gains, EntrainmentLaw) else gains
        return TrackingLaw(g, model or self.model, self.bandwidth,
                           previous if isinstance(previous, TrackingLaw) else None)


class TrackingLaw:
    """The tracking controller: τ(t, θ, θ', v) of the module docstring, with the law (12) gain set it follows.

    ``gains`` must be law (12)'s for ``model`` (:func:`~fliptail_control.theory.law.check_gains`, GainError
    otherwise): the reference is that gain set's natural oscillation at its amplitude α.
    """

    def __init__(self, gains: EntrainmentGains, model: LocomotorModel, bandwidth: float = DEFAULT_BANDWIDTH,
                 following: TrackingLaw | None = None) -> None:
        self.gains = gains
        self.bandwidth = in_range("tracking bandwidth", bandwidth, *BANDWIDTH_RANGE, "× the gait frequency", GainError)
        self.alpha = check_gains(gains, model)
        osc = natural_oscillation(gains.compensated(model), gains.v_o, self.alpha)
        self.n = gains.n
        self.omega = osc.omega
        self.z: ComplexArray = osc.z
        self.omega_c = self.bandwidth * self.omega
        # law (12)'s kernel with ε ≡ 1 (ρ_o = 1, η = 0, R† = 0) and v_o = 0 computes (μ − 2ω_c) B⁻¹J θ' + v B⁻¹Λ θ
        # − (−B⁻¹(K_o − ω_c² J)) θ; the clock-driven B⁻¹J Re[w e^{jφ}] = F[0] cos φ + F[1] sin φ is added after it
        B_inv = np.linalg.inv(model.B)
        PJ = B_inv @ model.J
        w = (self.omega_c + 1j * self.omega) ** 2 * self.z
        self._PD = np.ascontiguousarray((model.mu - 2.0 * self.omega_c) * PJ)
        self._PL = np.ascontiguousarray(B_inv @ model.Lam)
        self._negPK = np.ascontiguousarray(-(B_inv @ (model.K_o - self.omega_c**2 * model.J)))
        self._Rd = np.zeros((2, self.n))
        self._F = np.ascontiguousarray(np.vstack([PJ @ w.real, -(PJ @ w.imag)]))
        self._following = following
        self.phase_offset: float | None = 0.0 if following is None else None
        self._sc: FloatArray | None = None

    def phase(self, t: float) -> float:
        """φ(t) = ω t + φ_0 of the reference (φ_0 fixed at the first state answered when following another law)."""
        if self.phase_offset is None:
            assert self._following is not None
            self.phase_offset = self._following.phase(t) - self.omega * t
            self._following = None
        return self.omega * t + self.phase_offset

    def reference(self, t: float) -> tuple[FloatArray, FloatArray]:
        """(θ_ref(t), θ'_ref(t)) = (Re[z e^{jφ}], Re[jω z e^{jφ}])."""
        e = cmath.exp(1j * self.phase(t))
        return np.real(self.z * e), np.real(1j * self.omega * self.z * e)

    def torque(self, theta: FloatArray, dtheta: FloatArray, v: float, t: float = 0.0) -> FloatArray:
        """Joint torques τ = B⁻¹u at time t and state (θ, θ', v) (compiled: the kernels of law (12))."""
        return self._torque(joint_state(self.n, theta, dtheta, v, "the tracking law"), t)

    def _torque(self, x: FloatArray, t: float) -> FloatArray:
        PD, PL, negPK, Rd, sc, F = self.kernel_arrays(t)
        out = np.empty(self.n)
        law_torque(x, PD, PL, negPK, Rd, sc[0], sc[1], sc[2], sc[3], out)
        forced_torque(t, F, sc[4], sc[5], out)
        return out

    def kernel_arrays(self, t: float = 0.0) -> KernelArrays:
        """The compiled loops' form of this law from time t on (:data:`~fliptail_control.theory.law.KernelArrays`; a
        law following another takes up its phase at t)."""
        if self._sc is None:
            self.phase(t)  # a law following another takes up its phase here
            self._sc = np.array([1.0, 0.0, 0.0, 0.0, self.omega, self.phase_offset, 1.0])
        return self._PD, self._PL, self._negPK, self._Rd, self._sc, self._F

    def torque_at(self, x: FloatArray, t: float = 0.0) -> FloatArray:
        """τ at time t and full state x = (θ, θ', v, x_o) (:mod:`fliptail_sim.state`)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (state_size(self.n),):
            raise ValueError(f"the tracking law of {self.n} joints needs a state of 2n+2 = {state_size(self.n)} entries, "
                             f"got shape {x.shape}")
        return self._torque(x, t)

    def input(self, theta: FloatArray, dtheta: FloatArray, v: float, t: float = 0.0) -> FloatArray:
        """u = B τ."""
        return self.gains.B @ self.torque(theta, dtheta, v, t)

