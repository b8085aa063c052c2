import numpy as np
import pytest

from fliptail_sim import FliptailParameters


@pytest.fixture
def procs():
    """Processes of one graph test on a private ROS domain, every one stopped at the end (graph_helpers.Procs)."""
    from graph_helpers import Procs, private_domain

    p = Procs(private_domain())
    yield p
    p.close()


@pytest.fixture(scope="session")
def body() -> FliptailParameters:
    return FliptailParameters()


@pytest.fixture(scope="session")
def model(body):
    return body.model()


def wrap_deg(x):
    """Angle difference in degrees wrapped to (-180, 180]."""
    return np.degrees(np.angle(np.exp(1j * np.radians(x))))
