"""Plants: the bilinear locomotor (1)-(2) integrated with a fixed-step RK4.

A plant holds the state ``x = (θ, θ', v, x_o)`` (length 2n + 2, x_o the head position) and is
driven by joint torques τ held constant over a call of :meth:`BilinearPlant.advance`. The
simulator node and the offline closed loop use the same plant objects.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from fliptail_sim.kernels import bilinear_derivative, bilinear_rk4
from fliptail_sim.model import LocomotorModel
from fliptail_sim.state import dtheta, speed, state_size, theta
from fliptail_sim.validation import FloatArray, ModelError, nonnegative, positive


class Plant(Protocol):
    """What the simulator and the offline loop need from a body model."""

    n: int

    def derivative(self, state: FloatArray, tau: FloatArray) -> FloatArray:
        """The state's time derivative under the held torque τ."""
        ...

    def advance(self, state: FloatArray, tau: FloatArray, duration: float, step: float) -> FloatArray:
        """The state after ``duration`` s of the held torque τ, by RK4 steps of at most ``step``."""
        ...


def make_state(theta: ArrayLike, dtheta: ArrayLike, v: float, x: float = 0.0) -> FloatArray:
    """Pack (θ, θ', v, x_o) into one state vector."""
    theta = np.asarray(theta, dtype=float)
    dtheta = np.asarray(dtheta, dtype=float)
    if theta.shape != dtheta.shape or theta.ndim != 1:
        raise ModelError(f"θ and θ' must be vectors of equal length, got {theta.shape} and {dtheta.shape}")
    return np.concatenate([theta, dtheta, [float(v), float(x)]])


def random_initial_state(n: int, seed: int | np.random.Generator, scale: float = 0.05, v_max: float = 0.2) -> FloatArray:
    """A small random body state: θ, θ' ~ N(0, scale²) (rad, rad/s), v ~ U(0, v_max), x_o = 0.

    The simulator node's ``seed`` parameter and the offline loop draw the same state from the same seed.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return np.concatenate([rng.normal(0.0, scale, n), rng.normal(0.0, scale, n), [rng.uniform(0.0, v_max), 0.0]])


def rk4_steps(duration: float, step: float) -> int:
    """How many equal RK4 substeps no longer than ``step`` cover ``duration`` (0 for a zero duration)."""
    duration = nonnegative("duration", duration, "s")
    step = positive("integration step", step, "s")
    return 0 if duration == 0.0 else max(1, math.ceil(duration / step - 1e-9))


def rk4_advance(f, state: FloatArray, tau: FloatArray, duration: float, step: float) -> FloatArray:
    """Integrate x' = f(x, τ) over ``duration`` with equal RK4 substeps no longer than ``step``."""
    k = rk4_steps(duration, step)
    if k == 0:
        return state.copy()
    h = duration / k
    x = state
    for _ in range(k):
        k1 = f(x, tau)
        k2 = f(x + 0.5 * h * k1, tau)
        k3 = f(x + 0.5 * h * k2, tau)
        k4 = f(x + h * k3, tau)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


class SecondOrderPlant:
    """A plant given by its accelerations (θ'', v'): packs x' = (θ', θ'', v', v) and integrates it."""

    n: int

    def accelerations(self, state: FloatArray, tau: FloatArray) -> tuple[FloatArray, float]:
        """(θ'', v') at the state under the torque τ."""
        raise NotImplementedError

    def derivative(self, state: FloatArray, tau: FloatArray) -> FloatArray:
        """The state's time derivative under the held torque τ."""
        n = self.n
        ddth, dv = self.accelerations(state, tau)
        out = np.empty(state_size(n))
        theta(out, n)[:] = dtheta(state, n)
        dtheta(out, n)[:] = ddth
        out[2 * n] = dv  # v'
        out[2 * n + 1] = speed(state, n)  # x_o' = v
        return out

    def advance(self, state: FloatArray, tau: FloatArray, duration: float, step: float) -> FloatArray:
        """The state after ``duration`` seconds with τ held constant (zero-order hold)."""
        return rk4_advance(self.derivative, state, np.asarray(tau, dtype=float), duration, step)


class BilinearPlant(SecondOrderPlant):
    """The bilinear model (1)-(2) with u = B τ.

    θ'' = J⁻¹(B τ − D θ' − K(v) θ)                                      (1)
    v'  = −ξ(θ) v − φ(θ, θ', θ'')                                        (2)
    x_o' = v
    """

    def __init__(self, model: LocomotorModel) -> None:
        self.model = model
        self.n = model.n
        Ji = model.J_inv
        self._Jinv_B = np.ascontiguousarray(Ji @ model.B)
        self._Jinv_Ko = np.ascontiguousarray(Ji @ model.K_o)
        self._Jinv_Lam = np.ascontiguousarray(Ji @ model.Lam)
        self._mu = float(model.mu)
        self._c = float(model.c)
        self._C = np.array(model.C)
        self._S = np.array(model.S)
        self._Q = np.array(model.Q)

    def derivative(self, state: FloatArray, tau: FloatArray) -> FloatArray:
        """x' = (θ', θ'', v', v) of (1)-(2), compiled (:func:`fliptail_sim.kernels.bilinear_derivative`)."""
        out = np.empty(state_size(self.n))
        bilinear_derivative(np.asarray(state, dtype=float), np.asarray(tau, dtype=float), self._Jinv_B, self._Jinv_Ko,
                            self._Jinv_Lam, self._mu, self._c, self._C, self._S, self._Q, out)
        return out

    def advance(self, state: FloatArray, tau: FloatArray, duration: float, step: float) -> FloatArray:
        """The state after ``duration`` s with τ held, in equal RK4 steps ≤ ``step`` (compiled: ``kernels.bilinear_rk4``)."""
        k = rk4_steps(duration, step)
        if k == 0:
            return np.array(state, dtype=float)
        return bilinear_rk4(np.asarray(state, dtype=float), np.asarray(tau, dtype=float), duration / k, k, self._Jinv_B,
                            self._Jinv_Ko, self._Jinv_Lam, self._mu, self._c, self._C, self._S, self._Q)

    def prepared(self) -> tuple[FloatArray, FloatArray, FloatArray, float, float, FloatArray, FloatArray, FloatArray]:
        """(J⁻¹B, J⁻¹K_o, J⁻¹Λ, μ, c, C, S, Q): what the compiled kernels take."""
        return (self._Jinv_B, self._Jinv_Ko, self._Jinv_Lam, self._mu, self._c, self._C, self._S, self._Q)

    def accelerations(self, state: FloatArray, tau: FloatArray) -> tuple[FloatArray, float]:
        """(θ'', v') at ``state`` under torques τ: read off the one form of (1)-(2), the compiled derivative."""
        x = self.derivative(state, tau)
        return dtheta(x, self.n).copy(), float(speed(x, self.n))
