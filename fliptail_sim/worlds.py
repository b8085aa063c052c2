"""The bodies a simulated world can be: the one place that turns a body and a model name into a plant."""

from __future__ import annotations

from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.plant import BilinearPlant, Plant
from fliptail_sim.validation import ConfigError, choice

#: The simulated bodies: the bilinear model (1)-(2), and the nonlinear fliptail of Section V.D.
MODELS: tuple[str, ...] = ("bilinear", "nonlinear")


def make_plant(body: FliptailParameters, model: str = "bilinear") -> Plant:
    """The plant of ``body``: :class:`~fliptail_sim.plant.BilinearPlant` of its model (1)-(2) (``bilinear``) or the
    exact chain :class:`~fliptail_sim.nonlinear.NonlinearFliptail` (``nonlinear``)."""
    if choice("model", model, MODELS, ConfigError) == "bilinear":
        return BilinearPlant(body.model())
    from fliptail_sim.nonlinear import NonlinearFliptail

    return NonlinearFliptail(body)
