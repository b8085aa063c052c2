"""Start fliptail processes on a private ROS domain and clean every one of them up."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fliptail_control.app.processes import node_command, stop_processes

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "config" / "fliptail.yaml"
_next_domain = [os.getpid() % 50]
# pytest-xdist workers (gw0, gw1, ...) take disjoint slices of the domains 100..229
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
_SLICE = 130 // max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))


#: The graph tests run Fig. 8's three set points for this many seconds each instead of the paper's 100 (the
#: user's config/fig8.yaml keeps 100): each segment's last 10 periods are as close to its target at 60 s
#: (lockstep, 100 Hz, measured: law (12) alone -1.0 %, -1.2 %, +0.04 % of the designs' speeds, all within
#: 0.01 m/s of Fig. 7's; with the speed loop -0.06 %, +0.006 %, +0.05 %), and the batch runs 40 % fewer steps.
FIG8_SEGMENT = 60.0


def fig8_scenario(directory: Path) -> Path:
    """config/fig8.yaml with its set points :data:`FIG8_SEGMENT` s apart, written into ``directory``."""
    import yaml

    scenario = yaml.safe_load((ROOT / "config" / "fig8.yaml").read_text())
    old = scenario["duration"] / len(scenario["steps"])
    for step in scenario["steps"]:
        step["t"] = step["t"] / old * FIG8_SEGMENT
    scenario["duration"] = FIG8_SEGMENT * len(scenario["steps"])
    path = directory / "fig8.yaml"
    path.write_text(yaml.safe_dump(scenario))
    return path


def private_domain() -> int:
    """A ROS_DOMAIN_ID used by no other test of this run (and unlikely by another run): each pytest-xdist worker
    draws from its own slice of 100..229."""
    _next_domain[0] += 1
    return 100 + _WORKER * _SLICE + (_next_domain[0] % _SLICE)


def graph_env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")


class Watch:
    """The simulator's and the designer's latched status read in this process (a :class:`ros_client.Client` off the
    streams): a look costs nothing, where ``fliptail status`` starts an interpreter and discovers the graph (1-2 s, in
    which a lockstep run swims 5-10 s)."""

    def __init__(self, domain: int) -> None:
        from ros_client import Client

        from fliptail_control.ros.graph_client import Latest
        from fliptail_sim import wire

        self.client = Client(domain, name="test_watch", states=False)
        self.sim = Latest(self.client.node, wire.SIM_STATUS)
        self.design = Latest(self.client.node, wire.DESIGN)

    def close(self) -> None:
        self.client.close()


class Procs:
    """Processes started by a test; ``close`` stops all of them (SIGINT, then SIGTERM, SIGKILL).

    A node's output goes to a file of its own (:meth:`log`), not to a pipe: nobody reads a node's pipe while the test
    runs, and a node that had written 64 KiB into one would block in its next log line. The files are removed at
    ``close`` unless FLIPTAIL_KEEP_TEST_LOGS is set (then their directory is printed)."""

    def __init__(self, domain: int) -> None:
        self.domain = domain
        self.env = graph_env(domain)
        self.procs: dict[str, subprocess.Popen] = {}
        self._watch: Watch | None = None
        self.logdir = Path(tempfile.mkdtemp(prefix=f"fliptail-test-{domain}-"))

    def start(self, name: str, cmd: list[str], **kw) -> subprocess.Popen:
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        p = subprocess.Popen(cmd, env=self.env, start_new_session=True, text=True, **kw)
        self.procs[name] = p
        return p

    def node(self, name: str, module: str, *params: str) -> subprocess.Popen:
        args = node_command(module, ["--params-file", str(PARAMS)])
        for p in params:
            args += ["-p", p]
        with open(self.logdir / f"{name}.log", "w") as out:  # the child keeps its own descriptor
            return self.start(name, args, stdout=out, stderr=subprocess.STDOUT)

    def log(self, name: str, chars: int = 3000) -> str:
        """The last ``chars`` characters node ``name`` has written (stdout and stderr), for a failing assertion."""
        path = self.logdir / f"{name}.log"
        text = path.read_text(errors="replace") if path.exists() else ""
        return f"--- {name}'s last output ---\n{text[-chars:]}"

    def exit_status(self, name: str, timeout: float) -> int:
        """The exit status of node ``name`` once it ends; one that has not ended within ``timeout`` s is asked for its
        threads' stacks (SIGUSR1: fliptail_sim.ros.running registers faulthandler for it) and the assertion carries
        them with its output."""
        p = self.procs[name]
        try:
            return p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGUSR1)
            time.sleep(1.0)
            raise AssertionError(f"the {name} did not end within {timeout:g} s; its stacks are at the end of its "
                                 f"output:\n{self.log(name, chars=20000)}") from None

    def up(self, *args: str) -> subprocess.Popen:
        """``fliptail up`` on this domain, quiet, as process "up"."""
        return self.start("up", [sys.executable, "-m", "fliptail_control.cli", "up", "--domain-id", str(self.domain),
                                 "--quiet", *args])

    def run_up(self, *args: str, timeout: float = 600) -> tuple[dict, str]:
        """``fliptail up --json`` to its end: its report and its stderr (it must exit 0)."""
        p = self.up("--json", *args)
        out, err = p.communicate(timeout=timeout)
        assert p.returncode == 0, err[-3000:]
        return json.loads(out), err

    def cli(self, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "fliptail_control.cli", *args], env=self.env, capture_output=True,
                              text=True, timeout=timeout)

    def status(self) -> dict:
        p = self.cli("status", "--json", "--timeout", "10")
        return json.loads(p.stdout) if p.returncode == 0 else {}

    def watch(self) -> Watch:
        """This test's :class:`Watch` on the graph (made at the first look)."""
        if self._watch is None:
            self._watch = Watch(self.domain)
        return self._watch

    def sim(self, fresh: bool = False, timeout: float = 30.0) -> dict:
        """The simulator's last status values (empty before the first), read by this process's :class:`Watch`; with
        ``fresh``, those of a status published after this call (the simulator's status_period apart)."""
        latest = self.watch().sim
        if fresh:
            seen, end = latest.count, time.monotonic() + timeout
            while latest.count <= seen + 1 and time.monotonic() < end:  # +1: one may be on its way as we look
                time.sleep(0.02)
            assert latest.count > seen + 1, f"no status from the simulator within {timeout} s"
        return latest.values()

    def design(self) -> dict:
        """The designer's last latched design values (empty before the first), read by this process's :class:`Watch`."""
        return self.watch().design.values()

    def design_count(self) -> int:
        """How many design messages the :class:`Watch` has had."""
        return self.watch().design.count

    def wait_sim_time(self, t: float, timeout: float = 300) -> dict:
        """The simulator's status once its sim_time is at least ``t``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            s = self.sim()
            if float(s.get("sim_time", -1)) >= t:
                return s
            time.sleep(0.05)
        raise AssertionError(f"simulation did not reach t = {t} s within {timeout} s")

    def close(self) -> None:
        if self._watch is not None:
            self._watch.close()
            self._watch = None
        stop_processes(self.procs.values())
        for p in self.procs.values():
            for s in (p.stdout, p.stderr):
                if s:
                    s.close()
        if os.environ.get("FLIPTAIL_KEEP_TEST_LOGS"):
            print(f"\nthe nodes' output of domain {self.domain}: {self.logdir}")
        else:
            shutil.rmtree(self.logdir, ignore_errors=True)


def graph_pids(domain: int, module: str = "fliptail") -> list[int]:
    """PIDs of live processes running ``module`` with ROS_DOMAIN_ID = domain (read from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().decode(errors="replace").split("\0")
            env = (d / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        # pytest itself (and its xdist workers) runs with the same environment: leave it out by its program name,
        # not by "pytest" anywhere on the line (a node's --params-file under pytest's tmp_path has it too)
        runner = any(Path(a).name.startswith(("pytest", "py.test")) for a in argv[:3])
        if module in " ".join(argv) and f"ROS_DOMAIN_ID={domain}".encode() in env and not runner:
            out.append(int(d.name))
    return out
