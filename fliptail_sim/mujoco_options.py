"""What a MuJoCo world adds to the body, its water and its head: the options alone, without MuJoCo, numba or the
plant (:mod:`fliptail_sim.mujoco_world` builds the world), so that the CLI and the parameter declarations can name
and check them cheaply."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

from fliptail_sim.validation import ConfigError, choice, in_range

#: The water a MuJoCo world swims in: the paper's resistive forces, or MuJoCo's ellipsoid model.
FLUIDS: tuple[str, ...] = ("rft", "ellipsoid")
#: The head's joints: the paper's slide along x, or free in the plane (x, y, yaw).
HEADS: tuple[str, ...] = ("slide", "planar")
#: The range, unit and description of each numeric option (the simulator node declares the same).
OPTION_RANGES: dict[str, tuple[float, float, str, str]] = {
    "link_thickness": (1e-4, 1.0, "m", "ellipsoid water: a link's thickness across it in the swimming plane"),
    "link_width": (1e-4, 1.0, "m", "ellipsoid water: a link's width out of the swimming plane"),
    "fluid_density": (1.0, 1e4, "kg/m³", "ellipsoid water: the fluid's density"),
    "fluid_viscosity": (0.0, 10.0, "Pa·s", "ellipsoid water: the fluid's dynamic viscosity"),
}
#: What each choice option means (the simulator node's parameter descriptions).
CHOICE_DESCRIPTIONS: dict[str, str] = {
    "fluid": "MuJoCo world's water: rft (the paper's resistive forces, as dampers on every link's centre in the MJCF) or ellipsoid "
             "(MuJoCo's own fluid model)",
    "head": "MuJoCo world's head: slide (along x, the paper's) or planar (free in x, y and yaw)",
}


@dataclass(frozen=True)
class MujocoOptions:
    """What a MuJoCo world adds to the body: its water and its head (see the module's docstring)."""

    fluid: str = "rft"
    head: str = "slide"
    link_thickness: float = 0.01
    link_width: float = 0.04
    fluid_density: float = 1000.0
    fluid_viscosity: float = 8.9e-4

    #: The option names, as the simulator's parameters and ``--world`` keys call them.
    NAMES: ClassVar[tuple[str, ...]] = ("fluid", "head", "link_thickness", "link_width", "fluid_density",
                                        "fluid_viscosity")

    def __post_init__(self) -> None:
        object.__setattr__(self, "fluid", choice("fluid", self.fluid, FLUIDS, ConfigError))
        object.__setattr__(self, "head", choice("head", self.head, HEADS, ConfigError))
        for name, (lo, hi, unit, _) in OPTION_RANGES.items():
            object.__setattr__(self, name, in_range(name, getattr(self, name), lo, hi, unit, ConfigError))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> MujocoOptions:
        """From a mapping holding some of :attr:`NAMES` (other keys are ignored; every value is validated)."""
        return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})

    def as_dict(self) -> dict[str, Any]:
        """The options by name."""
        return {k: getattr(self, k) for k in self.NAMES}
