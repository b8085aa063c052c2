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


@pytest.fixture(scope="session")
def slow_exact_reach():
    """``fliptail reach --model nonlinear --world mu_n=0.25`` (the issue's slow exact world), made once per session:
    the ground truth of the world's best (test_reach.py, test_world_aware_loop.py)."""
    from fliptail_control.offline.reach import ReachSettings, reach_map

    return reach_map(FliptailParameters(), FliptailParameters(mu_n=0.25), ReachSettings(model="nonlinear"))


def wrap_deg(x):
    """Angle difference in degrees wrapped to (-180, 180]."""
    return np.degrees(np.angle(np.exp(1j * np.radians(x))))
