"""The fliptail locomotor of Section V.A as an instance of the class (1)-(2).

Two mirror chains of n links behind the head; link mass m_o, length 2 l_o, inertia m_o l_o²/3,
joint stiffness k_o = 2.5e-4 κ N·m/rad, resistive coefficients μ_n (normal), μ_t (tangential):

    F = upper triangular, 1 on the diagonal, 2 above it
    B = upper bidiagonal, 1 on the diagonal, -1 above it
    J = m_o l_o² (F Fᵀ + I/3)          D = (μ_n / m_o) J
    K_o = k_o B Bᵀ                      Λ = l_o (μ_n − μ_t) F
    c = μ_t / m_o     C = μ_n I / m     m = n m_o
    S = (l_o / n) diag(F e)             Q = (l_o / m) ((μ_n − μ_t) F + μ_t diag(F e))

μ_n defaults to 0.5 N·s/m, not the printed 0.2: only 0.5 reproduces Table I (PAPER-NOTES.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np

from fliptail_sim.model import LocomotorModel
from fliptail_sim.validation import FloatArray, ModelError, in_range, integer

#: k_o = STIFFNESS_PER_KAPPA * κ (N·m/rad), Section V.A.
STIFFNESS_PER_KAPPA = 2.5e-4
#: The most links per chain a body may have (the design's eigen-analysis stays fast and well conditioned).
MAX_LINKS = 64
#: The range and unit of each physical parameter (the nodes declare the same ranges): wide enough for any
#: swimmer of this kind, narrow enough that J, K and M = J⁻¹K stay finite doubles.
BODY_RANGES: dict[str, tuple[float, float, str]] = {
    "m_o": (1e-6, 100.0, "kg"), "l_o": (1e-6, 10.0, "m"), "mu_n": (1e-9, 100.0, "N·s/m"), "mu_t": (0.0, 100.0, "N·s/m"),
    "kappa": (1e-6, 1e4, ""),
}


@dataclass(frozen=True)
class FliptailParameters:
    """Physical parameters of the fliptail (Section V.A); defaults reproduce Table I."""

    n: int = 5
    m_o: float = 0.04
    l_o: float = 0.05
    mu_n: float = 0.5
    mu_t: float = 0.01
    kappa: float = 5.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "n", integer("n (links per chain)", self.n, 2, MAX_LINKS, ModelError))
        for name, (lo, hi, unit) in BODY_RANGES.items():
            object.__setattr__(self, name, in_range(name, getattr(self, name), lo, hi, unit, ModelError))
        if self.mu_t >= self.mu_n:
            raise ModelError(
                f"mu_t must be smaller than mu_n (anisotropic drag drives the swimmer), got "
                f"mu_t = {self.mu_t:g}, mu_n = {self.mu_n:g}"
            )

    #: Field names, as the ROS parameters of every node call them.
    FIELDS: ClassVar[tuple[str, ...]] = ("n", "m_o", "l_o", "mu_n", "mu_t", "kappa")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> FliptailParameters:
        """From a parameter mapping with the keys of FIELDS (extra keys are ignored; every value is validated)."""
        return cls(*(values[k] for k in cls.FIELDS))

    @property
    def k_o(self) -> float:
        """Joint stiffness k_o = 2.5e-4 κ N·m/rad."""
        return STIFFNESS_PER_KAPPA * self.kappa

    @classmethod
    def from_stiffness(cls, k_o: float, **kwargs: Any) -> FliptailParameters:
        """Build from k_o in N·m/rad instead of κ."""
        return cls(kappa=float(k_o) / STIFFNESS_PER_KAPPA, **kwargs)

    def model(self) -> LocomotorModel:
        """The bilinear model (1)-(2) of this body (Section V.A): one per parameter set, shared (its matrices are
        read-only), so that what it keeps (the spectra of M(v_o)) serves every design of this body."""
        return _shared_model(self)


def chain_matrices(n: int) -> tuple[FloatArray, FloatArray]:
    """F (1 on the diagonal, 2 above) and B (1 on the diagonal, −1 on the superdiagonal)."""
    F = np.eye(n) + 2.0 * np.triu(np.ones((n, n)), 1)
    B = np.eye(n) - np.eye(n, k=1)
    return F, B


@lru_cache(maxsize=256)
def _shared_model(p: FliptailParameters) -> LocomotorModel:
    return fliptail_model(p)


def fliptail_model(p: FliptailParameters | None = None) -> LocomotorModel:
    """The matrices of Section V.A for parameters ``p`` (defaults: Table I, κ = 5)."""
    p = p or FliptailParameters()
    n = p.n
    F, B = chain_matrices(n)
    e = np.ones(n)
    m = n * p.m_o
    J = p.m_o * p.l_o**2 * (F @ F.T + np.eye(n) / 3.0)
    Fe = np.diag(F @ e)
    return LocomotorModel(
        J=J,
        mu=p.mu_n / p.m_o,
        K_o=p.k_o * (B @ B.T),
        Lam=p.l_o * (p.mu_n - p.mu_t) * F,
        B=B,
        c=p.mu_t / p.m_o,
        C=p.mu_n * np.eye(n) / m,
        S=(p.l_o / n) * Fe,
        Q=(p.l_o / m) * ((p.mu_n - p.mu_t) * F + p.mu_t * Fe),
    )
