"""The bodies a simulated world can be: the one place that turns a body and a model name into a plant."""

from __future__ import annotations

from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import BilinearPlant, Plant
from fliptail_sim.validation import ConfigError, choice

#: The simulated bodies: the bilinear model (1)-(2), and the nonlinear fliptail of Section V.D.
MODELS: tuple[str, ...] = ("bilinear", "nonlinear")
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


def make_plant(body: FliptailParameters, model: str = "bilinear") -> Plant:
    """The plant of ``body``: :class:`~fliptail_sim.plant.BilinearPlant` of its model (1)-(2) (``bilinear``) or the
    exact chain :class:`~fliptail_sim.nonlinear.NonlinearFliptail` (``nonlinear``)."""
    if choice("model", model, MODELS, ConfigError) == "bilinear":
        return BilinearPlant(body.model())
    from fliptail_sim.nonlinear import NonlinearFliptail

    return NonlinearFliptail(body)
