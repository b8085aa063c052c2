"""The simulator's sensor noise (issue 18, item 1): white, seeded, on what it publishes only."""

from __future__ import annotations

import numpy as np
import pytest

from fliptail_sim.ros.simulator_node import SensorNoise
from fliptail_sim.validation import ConfigError


def test_no_noise_is_none_and_bad_sigmas_are_refused():
    assert SensorNoise.from_parameters([0.0, 0.0, 0.0], 0) is None
    for bad in ([0.1, 0.1], [-0.1, 0.0, 0.0], [float("nan"), 0.0, 0.0]):
        with pytest.raises(ConfigError, match="sensor_noise must be three finite σ ≥ 0"):
            SensorNoise.from_parameters(bad, 0)


def test_the_readings_scatter_by_sigma_and_repeat_with_the_seed():
    sigma = (np.radians(0.5), 0.02, 0.004)
    a, b = SensorNoise(sigma, 3), SensorNoise(sigma, 3)
    th, dth, v = np.full(5, 0.2), np.full(5, -1.0), 0.3
    ra = [a.measure(th, dth, v) for _ in range(4000)]
    rb = [b.measure(th, dth, v) for _ in range(4000)]
    assert all(np.array_equal(x[0], y[0]) and x[2] == y[2] for x, y in zip(ra, rb, strict=True))  # seeded
    for i, s in enumerate(sigma):
        err = np.array([np.atleast_1d(r[i]) for r in ra]) - np.atleast_1d((th, dth, v)[i])
        assert np.std(err) == pytest.approx(s, rel=0.05) and abs(np.mean(err)) < 0.1 * s
    assert np.array_equal(th, np.full(5, 0.2))  # the state itself is not touched
