"""Fuzz, part 3: combinations of designer requests (issue 22, item 1), ROS-free.

Seeded combinations of strategy, α, η, κ_eff and target speed, two to four at a time, go to the designer's policy
(:func:`fliptail_control.policy.requests.decide`) from the default design in force, with the simulator's limits. Every
accepted request is then swum by an independent run, the simulator's own stepping (:class:`fliptail_sim.stepping.Stepper`:
law (12) sampled at 200 Hz, the torque saturated at its limit, the envelope checked at every step), for 20 s from the
gait in force: the run is accepted only if every accepted request keeps the body inside the envelope. It prints how
many were tried, refused (each with a reason) and accepted.
"""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

from fliptail_control.policy.requests import DEFAULTS, decide
from fliptail_control.policy.safety import GaitLimits
from fliptail_control.theory.design import design_amplitude
from fliptail_sim import FliptailParameters
from fliptail_sim.plant import BilinearPlant, random_initial_state
from fliptail_sim.stepping import Stepper, SteppingConfig
from fliptail_sim.validation import FliptailError

SEED = 2215
BODY = FliptailParameters()
BASE = {"target_speed": 0.3, "strategy": "amplitude", "alpha": 1.25, "eta": 2.0, "method": "exact", **DEFAULTS}
CHOICES = {
    "strategy": ["amplitude", "stiffness"],
    "alpha": [0.3, 1.25, 2.0, 3.0, 4.5, 6.0, 8.0, 10.0],
    "eta": [0.0, 0.5, 2.0, 10.0, 30.0, 60.0, 100.0],
    "target_kappa_eff": [0.0, 0.5, 1.0, 3.0, 5.0, 10.0, 20.0],
    "target_speed": [0.05, 0.15, 0.26, 0.3, 0.35, 0.5],
}


def _run(state, law, limits: GaitLimits, seconds: float) -> tuple[np.ndarray, str | None]:
    """``seconds`` of ``law`` in the simulator's stepping from ``state``: the state at the end, and what left the
    envelope (or None)."""
    n = BODY.n
    names = tuple(f"joint_{i + 1}" for i in range(n))
    config = SteppingConfig(mode="lockstep", period_ns=round(limits.control_period * 1e9), plant_step=limits.plant_step,
                            names=names, torque_limit=limits.torque_limit, envelope=limits.envelope)
    stepper = Stepper(BilinearPlant(BODY.model()), state, config, lambda _ns: None)
    stepper.start()
    for k in range(round(seconds / limits.control_period)):
        x = stepper.state
        stepper.on_command(stepper.stamp_ns, list(law.torque(x[:n], x[n:2 * n], x[2 * n])), names, True)
        if stepper.failure is not None:
            return stepper.state, f"t = {k * limits.control_period:.3f} s: {stepper.failure}"
    return stepper.state, None


_IN_FORCE: dict[str, np.ndarray] = {}  # the state after 20 s of a design in force (the same for every request)


def swim(design_in_force, design, limits: GaitLimits, seconds: float = 20.0) -> str | None:
    """The simulator's stepping: 20 s of the design in force from a random state, then ``seconds`` of ``design``;
    what left the envelope, or None. The first 20 s are run once per design in force."""
    key = json.dumps(design_in_force.summary(), sort_keys=True, default=str)
    if key not in _IN_FORCE:
        state, left = _run(random_initial_state(BODY.n, 0), design_in_force.law(), limits, 20.0)
        assert left is None, f"the design in force left the envelope: {left}"
        _IN_FORCE[key] = state
    left = _run(_IN_FORCE[key], design.law(), limits, seconds)[1]
    return None if left is None else f"after the design in force's 20 s, {left}"


@pytest.fixture
def designers_checks():
    """The switch checks as the designer node runs them: on the compiled loop once its kernel is loaded."""
    from fliptail_control.policy.safety import KERNEL_LOADED, load_kernel

    load_kernel(design_amplitude(BODY, 0.3), GaitLimits())
    yield
    KERNEL_LOADED.clear()


def test_every_accepted_combination_keeps_the_body_inside(capsys, designers_checks):
    rng = random.Random(SEED)
    limits = GaitLimits()
    in_force = design_amplitude(BODY, 0.3)
    tried = refused = accepted = 0
    for _ in range(70):
        keys = rng.sample(sorted(CHOICES), rng.randint(2, 4))
        changes = {k: rng.choice(CHOICES[k]) for k in keys}
        tried += 1
        try:
            d = decide(BODY, BASE, in_force, changes, limits=limits)
        except FliptailError as exc:
            assert str(exc).strip(), changes
            refused += 1
            continue
        accepted += 1
        left = swim(in_force, d.design, limits)
        assert left is None, f"accepted {changes} but the simulator's run left the envelope: {left}"
    with capsys.disabled():
        print(f"\n  fuzz designer combinations: tried {tried}, refused with a reason {refused}, accepted {accepted}, "
              "every accepted one swum inside the envelope")
    assert accepted >= 10 and refused >= 10


@pytest.mark.parametrize("changes", [{"strategy": "stiffness", "alpha": 10.0, "target_speed": 0.26},
                                     {"target_speed": 0.26, "eta": 100.0}])
def test_the_attack_rounds_requests_would_have_left_the_envelope(changes):
    """The independent run agrees with the refusals: the requests the attack round found do leave the envelope."""
    from fliptail_control.policy.requests import design_from_values

    d = design_from_values(BODY, {**BASE, **changes})
    assert swim(design_amplitude(BODY, 0.3), d, GaitLimits()) is not None
    assert np.isfinite(d.oscillation.omega)
