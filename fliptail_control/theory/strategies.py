"""The designer's strategies, by name: how a design picks its operating point (:mod:`.design`). A module of its own
so that the command line and the parameter descriptions name them without importing the numerics."""

from __future__ import annotations

__all__ = ["STRATEGIES", "STRATEGY_TEXT"]

#: amplitude: α solved at the body's κ (Table I); stiffness: α fixed, the uniform k_c solved (Figs. 7-8); efficient:
#: one k_c,i per motor, the natural oscillation of least power at the target (issue 20, theory/efficient.py).
STRATEGIES: tuple[str, ...] = ("amplitude", "stiffness", "efficient")
STRATEGY_TEXT = ("amplitude solves α at the body's κ; stiffness solves k_c at the fixed alpha; efficient chooses one "
                 "k_c,i per motor for the natural oscillation of least power at the target")
