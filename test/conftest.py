import signal
import time

import numpy as np
import pytest

from fliptail_sim import FliptailParameters

# The graph tests send SIGINT to `fliptail up` as a terminal's Ctrl-C would. A runner that starts the suite in the
# background (a non-interactive shell's `cmd &`) leaves SIGINT ignored, an ignored SIGINT is inherited across exec,
# and one that reaches `up` before its `main` takes SIGINT is discarded by the kernel (a fresh-clone CI run, started
# that way: SIGINT at 0.78 s, and `up` ran its full 300 s to exit 0). The children get SIGINT as a terminal leaves it.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def procs():
    """Processes of one graph test on a private ROS domain, every one stopped at the end (graph_helpers.Procs)."""
    from graph_helpers import Procs, private_domain

    p = Procs(private_domain())
    yield p
    p.close()


@pytest.fixture
def context(monkeypatch):
    """An rclpy context of this process on a private localhost-only domain, without signal handlers (tests that run
    nodes in-process: test_spinning, test_controller_link)."""
    import rclpy
    from graph_helpers import private_domain
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=private_domain(), signal_handler_options=SignalHandlerOptions.NO)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope="session")
def up_runs(request, tmp_path_factory):
    """Every ``@pytest.mark.up_run`` run of this session's selected tests, run to its end, two at a time
    (graph_batch.py), the first time a test asks for one."""
    from graph_batch import Batch

    runs: dict = {}
    for item in request.session.items:
        for mark in item.iter_markers("up_run"):
            runs[mark.args[0]] = float(mark.kwargs.get("wall", 30.0))
    batch = Batch(tmp_path_factory.mktemp("up-runs"))
    try:
        start = time.monotonic()
        batch.run(list(runs.items()))
        report = request.config.pluginmanager.get_plugin("terminalreporter")
        capture = request.config.pluginmanager.get_plugin("capturemanager")
        if report is not None and capture is not None:  # beside --durations: what each run cost, and the batch
            with capture.global_and_fixture_disabled():
                report.write_line(f"\n{batch.summary()}\n  up runs, two at a time: {time.monotonic() - start:.1f} s wall")
        yield batch
    finally:
        batch.close()


@pytest.fixture
def up_run(request, up_runs):
    """The result (graph_batch.UpResult) of the run this test names with ``@pytest.mark.up_run(args, wall=...)``."""
    (mark,) = request.node.iter_markers("up_run")
    return up_runs.result(mark.args[0])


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


def noisy_streams(tr, seed: int = 7):
    """θ, θ', v of a trajectory with the issue's sensor noise: σ = 0.5° on the angles, 2 % of their RMS on the rates
    and the head velocity, seeded."""
    rng = np.random.default_rng(seed)
    th = tr.theta + rng.normal(0.0, np.radians(0.5), tr.theta.shape)
    dth = tr.dtheta + rng.normal(0.0, 1.0, tr.dtheta.shape) * 0.02 * np.sqrt(np.mean(tr.dtheta**2, axis=0))
    v = tr.v + rng.normal(0.0, 1.0, tr.v.shape) * 0.02 * np.sqrt(np.mean(tr.v**2))
    return th, dth, v
