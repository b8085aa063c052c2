"""The bodies a simulated world can be: the one place that turns a body and a model name into a plant."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.validation import ConfigError, choice

if TYPE_CHECKING:  # the plants load when one is made: the CLI names MODELS without numba's start-up
    from fliptail_sim.plant import Plant

#: The simulated bodies: the bilinear model (1)-(2), the nonlinear fliptail of Section V.D, and the fliptail in
#: MuJoCo (:mod:`fliptail_sim.mujoco_world`, with its own water and head options).
MODELS: tuple[str, ...] = ("bilinear", "nonlinear", "mujoco")
#: What of a world may change during a run (the water's drag, the body's stiffness and mass; not its geometry): the
#: simulator's parameters of these names are writable, scenario steps set them with ``world:``, and the offline loop
#: takes the same changes as a schedule.
WORLD_PARAMETERS: tuple[str, ...] = ("m_o", "mu_n", "mu_t", "kappa")


def changed_world(body: FliptailParameters, changes: dict[str, float]) -> FliptailParameters:
    """``body`` with the world parameters of ``changes``; ConfigError naming what may change, FliptailError (a
    ConfigError) naming a value out of its range."""
    unknown = sorted(set(changes) - set(WORLD_PARAMETERS))
    if unknown:
        raise ConfigError(f"a world change sets {', '.join(unknown)}; during a run a world may change "
                          f"{', '.join(WORLD_PARAMETERS)}")
    return FliptailParameters.from_mapping({**{k: getattr(body, k) for k in body.FIELDS},
                                            **{k: float(v) for k, v in changes.items()}})


def make_plant(body: FliptailParameters, model: str = "bilinear", options: Mapping[str, Any] | None = None) -> Plant:
    """The plant of ``body``: :class:`~fliptail_sim.plant.BilinearPlant` of its model (1)-(2) (``bilinear``), the
    exact chain :class:`~fliptail_sim.nonlinear.NonlinearFliptail` (``nonlinear``) or the body in MuJoCo,
    :class:`~fliptail_sim.mujoco_world.MujocoPlant` (``mujoco``; ``options``: its
    :class:`~fliptail_sim.mujoco_world.MujocoOptions` by name, refused for the other two)."""
    kind = choice("model", model, MODELS, ConfigError)
    if options and kind != "mujoco":
        raise ConfigError(f"{', '.join(sorted(options))} belong to a MuJoCo world (model mujoco), not to model {kind}")
    if kind == "bilinear":
        from fliptail_sim.plant import BilinearPlant

        return BilinearPlant(body.model())
    if kind == "nonlinear":
        from fliptail_sim.nonlinear import NonlinearFliptail

        return NonlinearFliptail(body)
    from fliptail_sim.mujoco_options import MujocoOptions
    from fliptail_sim.mujoco_world import MujocoPlant

    return MujocoPlant(body, MujocoOptions.from_mapping(options or {}))


def hand_over(previous: Plant, plant: Plant) -> Plant:
    """``plant``, taking over what ``previous`` holds beyond the stack's state (a MuJoCo world's full state) when the
    world changes during a run; the other plants hold nothing beyond it."""
    take_over = getattr(plant, "take_over", None)
    if take_over is not None:
        take_over(previous)
    return plant
