"""fliptail_sim: the swimming body (model matrices, plants) and the simulator node."""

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
