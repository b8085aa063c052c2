"""The world identified from the streams the stack already has: m_o, μ_n, μ_t and κ of the bilinear model (1)-(2).

The fliptail's matrices (Section V.A) are linear in the four physical parameters p = (m_o, μ_n, μ_t, κ) once l_o and
n (geometry) are known. With G = F Fᵀ + I/3, the joint equation (1),

    J θ'' + D θ' + K_o θ + v Λ θ = B τ,   J = m_o l_o² G,  D = μ_n l_o² G,  K_o = 2.5e-4 κ B Bᵀ,  Λ = l_o (μ_n − μ_t) F,

reads  B τ = m_o [l_o² G θ''] + μ_n [l_o² G θ' + l_o v F θ] + μ_t [−l_o v F θ] + κ [2.5e-4 B Bᵀ θ],  and the head
equation (2) multiplied by the body's mass n m_o, with θᵀSθ'' + θ'ᵀSθ' = d/dt(θᵀSθ') (S is diagonal),

    0 = m_o [n d/dt(v + θᵀSθ')] + μ_n [θᵀθ v + l_o θ'ᵀFθ] + μ_t [n v − l_o θ'ᵀFθ + l_o θ'ᵀ diag(Fe) θ].

No derivative is taken of a measured signal: both equations are integrated over windows of ``window`` control
periods, the derivatives becoming the differences of θ' and of v + θᵀSθ' across the window and the other terms their
trapezoid integrals; τ is the torque applied, held over each period. Each window gives n + 1 rows of a linear
regression y = Φ p (the head row is scaled to the joint rows' size); :class:`WorldEstimator` solves it by least
squares over a sliding window of ``horizon`` seconds (forgetting what is older), so that it follows a world that
changes.

It reports an estimate only when the data support it: enough windows, and the regressor's columns excited
(the smallest singular value of the column-normalised Φ above ``min_excitation``). Each parameter comes with its
standard error (from the residual and (ΦᵀΦ)⁻¹, which takes the regressor as exact: noise on the angles also biases
the estimate by errors in the variables, a few standard errors at σ = 0.5°) and the fit residual relative to the
data: on the exact body the estimate is the bilinear model that fits it best, and the residual says how far the
model is from that body.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from fliptail_sim.fliptail import STIFFNESS_PER_KAPPA, FliptailParameters, chain_matrices
from fliptail_sim.validation import ConfigError, FloatArray, in_range, integer

__all__ = ["PARAMETERS", "WorldEstimate", "WorldEstimator", "identify_samples"]

#: The identified parameters, in the order of the regression.
PARAMETERS: tuple[str, ...] = ("m_o", "mu_n", "mu_t", "kappa")


@dataclass(frozen=True)
class WorldEstimate:
    """The identified world: each parameter with its standard error, the fit residual, and what it rests on."""

    values: dict[str, float]
    std: dict[str, float]
    residual: float  # RMS residual over RMS of y: 0 for data the bilinear model fits exactly
    excitation: float  # smallest singular value of the column-normalised regressor (1 = orthogonal columns)
    windows: int

    def body(self, model: FliptailParameters) -> FliptailParameters:
        """The identified body: the model's geometry (n, l_o) with the identified m_o, μ_n, μ_t, κ (μ_t ≥ 0)."""
        v = self.values
        return FliptailParameters(model.n, v["m_o"], model.l_o, v["mu_n"], max(0.0, v["mu_t"]), v["kappa"])

    def uncertain(self, rel: float) -> str | None:
        """Why the estimate is not known to ``rel`` (the first parameter whose standard error exceeds ``rel`` of its
        value, μ_t's of μ_n, since it may be 0), or None when every one is."""
        v, s = self.values, self.std
        for name in PARAMETERS:
            scale = v["mu_n"] if name == "mu_t" else abs(v[name])
            if not s[name] <= rel * scale:
                return (f"{name} is uncertain: {v[name]:.4g} ± {s[name]:.2g}, more than {100 * rel:g} % "
                        f"of {'μ_n' if name == 'mu_t' else 'its value'}")
        return None

    def summary(self) -> dict[str, object]:
        """JSON-ready: values, standard errors, residual, excitation, windows."""
        return {"values": dict(self.values), "std": dict(self.std), "residual": self.residual,
                "excitation": self.excitation, "windows": self.windows}


class WorldEstimator:
    """Identifies (m_o, μ_n, μ_t, κ) from samples (t, θ, θ', v, τ) at the control instants; see the module docstring.

    ``observe`` takes each sample in time order (τ: the torque applied from t on); ``estimate`` returns the
    :class:`WorldEstimate`, or None while the data cannot support one.
    """

    def __init__(self, geometry: FliptailParameters, window: int = 20, horizon: float = 20.0, min_windows: int = 40,
                 min_excitation: float = 1e-3) -> None:
        self.n = geometry.n
        self.l_o = geometry.l_o
        self.window = integer("identification window (control periods)", window, 1, 10_000, ConfigError)
        self.horizon = in_range("identification horizon", horizon, 0.0, 1e5, "s", ConfigError, lo_open=True)
        self.min_windows = integer("identification windows needed", min_windows, 1, 10**6, ConfigError)
        self.min_excitation = float(min_excitation)
        F, B = chain_matrices(self.n)
        self._G = F @ F.T + np.eye(self.n) / 3.0
        self._F = F
        self._B = B
        self._K1 = STIFFNESS_PER_KAPPA * (B @ B.T)
        self._Fe = np.diag(F @ np.ones(self.n))
        self._S = (self.l_o / self.n) * self._Fe
        self._pending: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []  # sample blocks
        self._pending_count = 0
        self._rows: deque[tuple[float, FloatArray, FloatArray]] = deque()  # (t_end, Φ rows, y rows) per window

    def observe(self, t: float, theta: FloatArray, dtheta: FloatArray, v: float, tau: FloatArray) -> None:
        """One sample at a control instant (τ: the torque applied from t on); every ``window`` periods close a
        window, processed (vectorised) when the estimate is asked for."""
        self.observe_block(np.array([t], dtype=float), np.asarray(theta, dtype=float)[None],
                           np.asarray(dtheta, dtype=float)[None], np.array([v], dtype=float),
                           np.asarray(tau, dtype=float)[None])

    def observe_block(self, t: FloatArray, theta: FloatArray, dtheta: FloatArray, v: FloatArray, tau: FloatArray) -> None:
        """K samples at once, in time order (arrays of K, K x n): what K calls of :meth:`observe` do."""
        self._pending.append((np.asarray(t, dtype=float), np.asarray(theta, dtype=float), np.asarray(dtheta, dtype=float),
                              np.asarray(v, dtype=float), np.asarray(tau, dtype=float)))
        self._pending_count += len(t)
        if self._pending_count > 50 * self.window:  # keep the pending samples bounded between estimates
            self._close_windows()

    def break_window(self) -> None:
        """The samples stop being consecutive (a state was lost): the complete windows are kept, the open one is
        dropped, and the next sample opens a new one (a window must not integrate across the gap, where the
        torque applied is not known)."""
        self._close_windows()
        self._pending, self._pending_count = [], 0

    def _close_windows(self) -> None:
        """Turn the complete windows of the pending samples into regression rows, and forget rows older than the
        horizon."""
        w = self.window
        count = (self._pending_count - 1) // w
        if count < 1:
            return
        t, th, dth, v, tau = (np.concatenate([b[i] for b in self._pending]) for i in range(5))
        used = count * w + 1
        phi, y = self._window_rows(t[:used], th[:used], dth[:used], v[:used], tau[:used], count)
        for k in range(count):
            self._rows.append((float(t[(k + 1) * w]), phi[k], y[k]))
        rest = slice(count * w, None)  # the last window's last sample opens the next
        self._pending = [(t[rest], th[rest], dth[rest], v[rest], tau[rest])]
        self._pending_count = len(t) - count * w
        end = float(t[used - 1])
        while self._rows and self._rows[0][0] < end - self.horizon:
            self._rows.popleft()

    def _integrands(self, th: FloatArray, dth: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The non-derivative terms at K instants: (K, n, 3) for μ_n, μ_t, κ of the joint rows; (K, 2) of the head
        row."""
        lo = self.l_o
        Fth = th @ self._F.T
        vF = lo * v[:, None] * Fth
        joint = np.stack((lo * lo * (dth @ self._G.T) + vF, -vF, th @ self._K1.T), axis=2)
        dFt = lo * np.einsum("ki,ki->k", dth, Fth)
        head = np.stack((np.einsum("ki,ki->k", th, th) * v + dFt,
                         self.n * v - dFt + lo * np.einsum("ki,ki->k", dth, th @ self._Fe.T)), axis=1)
        return joint, head

    def _window_rows(self, t: FloatArray, th: FloatArray, dth: FloatArray, v: FloatArray, tau: FloatArray,
                     count: int) -> tuple[FloatArray, FloatArray]:
        """The n + 1 rows of ``count`` consecutive windows of ``window`` periods each: Φ (count, n + 1, 4) and
        y (count, n + 1), from the count·window + 1 samples (trapezoid integrals, τ held over each period)."""
        n, lo, w = self.n, self.l_o, self.window
        joint_f, head_f = self._integrands(th, dth, v)
        h = np.diff(t)  # (K - 1,)
        joint_step = 0.5 * h[:, None, None] * (joint_f[:-1] + joint_f[1:])
        head_step = 0.5 * h[:, None] * (head_f[:-1] + head_f[1:])
        torque_step = h[:, None] * tau[:-1]
        joint_int = joint_step.reshape(count, w, n, 3).sum(axis=1)
        head_int = head_step.reshape(count, w, 2).sum(axis=1)
        torque = torque_step.reshape(count, w, n).sum(axis=1)
        a, b = np.arange(count) * w, (np.arange(count) + 1) * w  # each window's first and last sample
        momentum_at = v + np.einsum("ki,ki->k", th, dth @ self._S.T)
        phi = np.zeros((count, n + 1, 4))
        phi[:, :n, 0] = lo * lo * ((dth[b] - dth[a]) @ self._G.T)
        phi[:, :n, 1:] = joint_int
        phi[:, n, 0] = n * (momentum_at[b] - momentum_at[a])
        phi[:, n, 1:3] = head_int
        y = np.zeros((count, n + 1))
        y[:, :n] = torque @ self._B.T
        return phi, y

    def estimate(self) -> WorldEstimate | None:
        """The least-squares estimate over the horizon, or None while too few windows or too little excitation."""
        self._close_windows()
        if len(self._rows) < self.min_windows:
            return None
        n = self.n
        phi = np.vstack([r[1] for r in self._rows])
        y = np.concatenate([r[2] for r in self._rows])
        joint_scale = math.sqrt(float(np.mean(phi[np.arange(len(phi)) % (n + 1) != n] ** 2)) or 1.0)
        head = np.arange(len(phi)) % (n + 1) == n
        head_scale = math.sqrt(float(np.mean(phi[head] ** 2)) or 1.0)
        w = np.where(head, joint_scale / head_scale, 1.0)  # the head rows weigh as much as a joint row
        A = phi * w[:, None]
        b = y * w
        norms = np.linalg.norm(A, axis=0)
        if not np.all(norms > 0):
            return None
        sv = np.linalg.svd(A / norms, compute_uv=False)
        excitation = float(sv[-1] / sv[0])
        if excitation < self.min_excitation:
            return None
        p, *_ = np.linalg.lstsq(A, b, rcond=None)
        r = b - A @ p
        dof = max(1, len(b) - 4)
        sigma2 = float(r @ r) / dof
        cov = sigma2 * np.linalg.inv(A.T @ A)
        values = {k: float(x) for k, x in zip(PARAMETERS, p, strict=True)}
        std = {k: math.sqrt(max(0.0, float(cov[i, i]))) for i, k in enumerate(PARAMETERS)}
        residual = math.sqrt(float(r @ r) / max(1e-300, float(b @ b)))
        return WorldEstimate(values, std, residual, excitation, len(self._rows))


def identify_samples(geometry: FliptailParameters, t: FloatArray, theta: FloatArray, dtheta: FloatArray, v: FloatArray,
                     tau: FloatArray, seconds: float = 20.0) -> WorldEstimate | None:
    """The world identified from recorded samples at the control instants (the last ``seconds`` of them): ``tau[k]``
    is the torque applied from t[k] to t[k+1]."""
    est = WorldEstimator(geometry, horizon=max(seconds, 1e-3))
    t = np.asarray(t, dtype=float)
    for k in np.nonzero(t >= t[-1] - seconds - 1e-9)[0]:
        est.observe(float(t[k]), theta[k], dtheta[k], float(v[k]), tau[k])
    return est.estimate()

