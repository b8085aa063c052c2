"""fliptail_sim: the swimming body (model matrices, plants) and the simulator node.

The names below load on first use (PEP 562), so that importing a light submodule such as
:mod:`fliptail_sim.ros.start` does not pull in numpy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "STIFFNESS_PER_KAPPA": "fliptail_sim.fliptail",
    "FliptailParameters": "fliptail_sim.fliptail",
    "fliptail_model": "fliptail_sim.fliptail",
    "AssumptionViolation": "fliptail_sim.model",
    "LocomotorModel": "fliptail_sim.model",
    "ModelError": "fliptail_sim.model",
    "BilinearPlant": "fliptail_sim.plant",
    "make_state": "fliptail_sim.plant",
}

if TYPE_CHECKING:
    from fliptail_sim.fliptail import STIFFNESS_PER_KAPPA, FliptailParameters, fliptail_model
    from fliptail_sim.model import AssumptionViolation, LocomotorModel, ModelError
    from fliptail_sim.plant import BilinearPlant, make_state

__all__ = [
    "STIFFNESS_PER_KAPPA",
    "AssumptionViolation",
    "BilinearPlant",
    "FliptailParameters",
    "LocomotorModel",
    "ModelError",
    "fliptail_model",
    "make_state",
]


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'fliptail_sim' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
