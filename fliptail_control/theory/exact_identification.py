r"""The world identified on the exact body: m_o, μ_n, μ_t and κ of the nonlinear fliptail (Section V.D).

The bilinear estimator (:mod:`~fliptail_control.theory.identification`) fits the model (1)-(2); on the exact body in
slow water, at large amplitude, that model fits to 8-24 % and its parameters are effective ones. The exact
equations (:mod:`fliptail_sim.nonlinear`) are linear in the same four parameters too, so the same regression, on
Lagrange's equations instead of (1)-(2), identifies the exact body's own.

With q = (x_o, θ), T = m_o T̃(θ, q̇) and the generalised forces of the resistive forces μ_n Q_n + μ_t Q_t, Lagrange's
equations integrated over a window [a, b] read (no derivative of a measured signal):

    m_o [ (∂T̃/∂q̇)|_a^b − ∫ ∂T̃/∂q ] − μ_n ∫ Q_n − μ_t ∫ Q_t + κ ∫ [0; 2.5e-4 B Bᵀ θ] = ∫ [0; B τ].

With c, s = cos θ, sin θ, lW = l_o W (:mod:`fliptail_sim.nonlinear`), the link centres' velocities p_x = v + lW (s ∘ θ'),
p_y = lW (c ∘ θ'), and (per link) v_n = p_x s + p_y c, v_t = −p_x c + p_y s:

    ∂T̃/∂v = Σ_i p_x,i,   ∂T̃/∂θ'_j = s_j (lWᵀp_x)_j + c_j (lWᵀp_y)_j + (l_o²/3) θ'_j,
    ∂T̃/∂θ_j = θ'_j (c_j (lWᵀp_x)_j − s_j (lWᵀp_y)_j),
    Q for link forces (f_x, f_y): on x_o Σ_i f_x,i, on θ_j s_j (lWᵀf_x)_j + c_j (lWᵀf_y)_j,
    Q_n: f = −v_n (s, c), plus the distributed moment −(l_o²/3) θ'_j;   Q_t: f = −v_t (−c, s).

Each window gives n + 1 rows (the x_o row first in Lagrange's order, stored last as the bilinear estimator stores
its head row); :class:`ExactWorldEstimator` is the bilinear estimator with these rows, so the sliding window, the
excitation check, the standard errors and the residual are the same. On an exact world the residual is the
integration's error (the trapezoid rule over the control instants); on a world the exact body does not describe
(MuJoCo's), it says how far it is.
"""

from __future__ import annotations

import numpy as np

from fliptail_control.theory.identification import WorldEstimator
from fliptail_sim.validation import FloatArray

__all__ = ["ExactWorldEstimator"]


class ExactWorldEstimator(WorldEstimator):
    """Identifies (m_o, μ_n, μ_t, κ) of the exact body from samples (t, θ, θ', v, τ); see the module docstring.

    Same interface and reports as :class:`~fliptail_control.theory.identification.WorldEstimator`."""

    def _window_rows(self, t: FloatArray, th: FloatArray, dth: FloatArray, v: FloatArray, tau: FloatArray,
                     count: int) -> tuple[FloatArray, FloatArray]:
        """The n + 1 rows of ``count`` windows: Φ (count, n + 1, 4), y (count, n + 1) (module docstring)."""
        n, lo, w = self.n, self.l_o, self.window
        lW = lo * self._F.T  # l_o W, W = Fᵀ
        c, s = np.cos(th), np.sin(th)
        px = v[:, None] + (s * dth) @ lW.T
        py = (c * dth) @ lW.T
        vn = px * s + py * c
        vt = -px * c + py * s
        Wpx, Wpy = px @ lW, py @ lW
        rot = lo * lo / 3.0
        mom = np.concatenate((s * Wpx + c * Wpy + rot * dth, px.sum(axis=1)[:, None]), axis=1)  # ∂T̃/∂(θ', v)
        dT = np.concatenate((dth * (c * Wpx - s * Wpy), np.zeros((len(t), 1))), axis=1)  # ∂T̃/∂(θ, x_o)

        def generalised(fx: FloatArray, fy: FloatArray) -> FloatArray:
            return np.concatenate((s * (fx @ lW) + c * (fy @ lW), fx.sum(axis=1)[:, None]), axis=1)

        q_n = generalised(-vn * s, -vn * c)
        q_n[:, :n] -= rot * dth
        q_t = generalised(vt * c, -vt * s)
        stiff = np.concatenate((th @ self._K1.T, np.zeros((len(t), 1))), axis=1)
        f = np.stack((-dT, -q_n, -q_t, stiff), axis=2)  # (K, n + 1, 4): the integrands; m_o's without its momentum
        h = np.diff(t)
        step = 0.5 * h[:, None, None] * (f[:-1] + f[1:])
        phi = step.reshape(count, w, n + 1, 4).sum(axis=1)
        a, b = np.arange(count) * w, (np.arange(count) + 1) * w
        phi[:, :, 0] += mom[b] - mom[a]
        y = np.zeros((count, n + 1))
        y[:, :n] = (h[:, None] * tau[:-1]).reshape(count, w, n).sum(axis=1) @ self._B.T
        return phi, y
