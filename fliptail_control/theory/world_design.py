"""Design for the world as identified: when the estimate of :mod:`~fliptail_control.theory.identification` may be
designed for, and which body it names.

Theorem 4.1 holds on the body the gains are for. Law (12) with the gains of the identified body (J, K_o, Λ from the
identified m_o, μ_n, μ_t, κ) cancels the world's skew, not the model's, so in a bilinear world the gait is the
design's natural oscillation and swims at its design speed: the speed loop then needs almost no integral action,
and the gait's shape matches the design. That holds only for an estimate the data support, of a world the bilinear
model describes:

* every parameter's standard error is under ``IDENTIFY_STD`` of its value (μ_t's, which may be 0, of μ_n);
* the fit residual is under ``IDENTIFY_RESIDUAL``: on the exact body the estimate is an effective bilinear body
  (``fliptail simulate --model nonlinear`` worlds fit to 8-24 %, with κ uncertain by 10 %), and designing for it
  would trade a known model for a wrong one;
* it lies inside the identification ranges (:data:`IDENTIFY_RANGES`, factors on the model's values), the same
  ranges the controller's gain check accepts a body from;
* it differs from the body designed for by more than ``REDESIGN_CHANGE`` (relative; μ_t against μ_n), so that
  a redesign answers a change of the world, not the estimate's last digits.
"""

from __future__ import annotations

from fliptail_control.theory.identification import PARAMETERS, WorldEstimate
from fliptail_sim.fliptail import FliptailParameters
from fliptail_sim.validation import ConfigError, FliptailError, choice

__all__ = ["IDENTIFY_HORIZON", "IDENTIFY_RANGES", "IDENTIFY_RESIDUAL", "IDENTIFY_STD", "PRIORITIES", "REDESIGN_CHANGE",
           "body_change", "checked_priority", "designable_body", "in_ranges", "not_designable"]

IDENTIFY_STD = 0.01
#: The estimator's sliding window in the loop (s): short enough to follow a world that changes (the estimate is the
#: new world's once the window holds only it), long enough for a standard error under IDENTIFY_STD.
IDENTIFY_HORIZON = 10.0
IDENTIFY_RESIDUAL = 0.02
REDESIGN_CHANGE = 0.01
#: What a loop that identifies its world keeps where no natural oscillation of the identified body reaches the target
#: (a low-drag world; the model's law still does, with a gait that is not the world's natural oscillation): "speed"
#: (the default) keeps the model's design and reaches the target; "shape" designs for the world all the same, swims
#: its natural oscillation at the identified path's end and reports the target out of reach.
PRIORITIES = ("speed", "shape")
#: The bodies the identified design may be for: each parameter as a factor of the model's (μ_t of μ_n, since the
#: model's may be 0). The controller declares the same ranges and refuses gains for a body outside them.
IDENTIFY_RANGES: dict[str, tuple[float, float]] = {"m_o": (0.25, 4.0), "mu_n": (0.25, 4.0), "mu_t": (0.0, 1.0),
                                                   "kappa": (0.25, 4.0)}


def checked_priority(priority: str, identify: bool) -> str:
    """``priority`` (``--identify-priority``), refused with the reason unless it is one of :data:`PRIORITIES` and,
    other than the default "speed", comes with the identification (``identify``) it is a setting of."""
    choice("--identify-priority", priority, PRIORITIES, ConfigError)
    if priority != "speed" and not identify:
        raise ConfigError("--identify-priority is the identification's: give --identify too")
    return priority


def body_change(a: FliptailParameters, b: FliptailParameters) -> float:
    """The largest relative difference of m_o, μ_n, κ between two bodies, and of μ_t against μ_n."""
    out = 0.0
    for name in PARAMETERS:
        x, y = getattr(a, name), getattr(b, name)
        scale = a.mu_n if name == "mu_t" else abs(x)
        out = max(out, abs(y - x) / scale)
    return out


def in_ranges(body: FliptailParameters, model: FliptailParameters,
              ranges: dict[str, tuple[float, float]] = IDENTIFY_RANGES) -> str | None:
    """None when ``body`` lies inside the identification ranges around ``model`` (same geometry), else why not."""
    if body.n != model.n or body.l_o != model.l_o:
        return f"the body has n = {body.n}, l_o = {body.l_o:g} m; the geometry is n = {model.n}, l_o = {model.l_o:g} m"
    for name in PARAMETERS:
        lo, hi = ranges[name]
        ref = model.mu_n if name == "mu_t" else getattr(model, name)
        value = getattr(body, name)
        if not lo * ref <= value <= hi * ref:
            of = "μ_n" if name == "mu_t" else name
            return (f"{name} = {value:.6g} is outside the identification range {lo:g}…{hi:g} × the model's {of} "
                    f"({lo * ref:.6g}…{hi * ref:.6g})")
    return None


def not_designable(estimate: WorldEstimate | None, model: FliptailParameters, in_use: FliptailParameters) -> str | None:
    """Why the estimate may not be designed for (module docstring), or None when it may: the one test
    :func:`designable_body` applies, worded for a report."""
    return _verdict(estimate, model, in_use)[1]


def designable_body(estimate: WorldEstimate | None, model: FliptailParameters,
                    in_use: FliptailParameters) -> FliptailParameters | None:
    """The identified body to design for, or None (:func:`not_designable` says why)."""
    return _verdict(estimate, model, in_use)[0]


def _verdict(estimate: WorldEstimate | None, model: FliptailParameters,
             in_use: FliptailParameters) -> tuple[FliptailParameters | None, str | None]:
    """(the identified body, None) when the estimate may be designed for, else (None, why not)."""
    if estimate is None:
        return None, "no estimate yet (the data do not support one)"
    if estimate.residual > IDENTIFY_RESIDUAL:
        return None, (f"the bilinear model fits this world to {100 * estimate.residual:.3g} %, more than "
                      f"{100 * IDENTIFY_RESIDUAL:g} %")
    if (why := estimate.uncertain(IDENTIFY_STD)) is not None:
        return None, why
    try:
        body = estimate.body(model)
    except FliptailError as exc:
        return None, f"the estimate is not a body: {exc}"
    if (why := in_ranges(body, model)) is not None:
        return None, why
    if body_change(in_use, body) <= REDESIGN_CHANGE:
        return None, f"it is the body designed for, to {100 * REDESIGN_CHANGE:g} %"
    return body, None
