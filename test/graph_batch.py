"""Lockstep ``fliptail up`` runs whose checks read only what the run leaves (its report, its stderr, its bag), run
two at a time before those checks.

A lockstep run's numbers do not depend on the wall clock (the simulator waits for every answer), so two graphs on
two private ROS domains can share the machine's two cores without changing what is checked: each one alone uses
about 1.1 cores, mostly one process waiting for the other. Tests that time something against the wall clock (the
watchdog, realtime pace, a kill mid-run) do not belong here and start their own graph.

A test names its run with ``@pytest.mark.up_run(args, wall=...)``: ``args(directory)`` gives ``fliptail up``'s
arguments (the directory is the run's own, for its bag and files), ``wall`` the seconds it took alone (so the
longest go first). The ``up_run`` fixture hands the test its :class:`UpResult`; the session's first such test
starts every run the session selected (conftest.py), so that no run competes with a test timing the wall clock.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from graph_helpers import Procs, private_domain

#: Graphs run at once: the machine has two cores.
PARALLEL = 2
#: Wall seconds one run may take.
TIMEOUT = 1500.0

Args = Callable[[Path], list[str]]


@dataclass
class UpResult:
    """What one ``fliptail up --json`` run left: its exit status, report, stderr and directory (its bag and files)."""

    args: list[str]
    directory: Path
    returncode: int | None = None
    out: str = ""
    err: str = ""
    wall: float = 0.0

    @property
    def report(self) -> dict:
        """The run's --json report; a run that failed fails the test that reads it, with its stderr."""
        assert self.returncode == 0, f"fliptail up {' '.join(self.args)} exited {self.returncode}:\n{self.err[-3000:]}"
        return json.loads(self.out)


class Batch:
    """Runs of :data:`Args`, each on its own private ROS domain, :data:`PARALLEL` at a time."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.results: dict[Args, UpResult] = {}
        self.procs: list[Procs] = []

    def run(self, runs: list[tuple[Args, float]]) -> None:
        """Run every one of ``runs`` (args, wall estimate) to its end, the longest first."""
        jobs = []
        for k, (args, _) in enumerate(sorted(runs, key=lambda r: -r[1])):
            directory = self.root / f"{k:02d}-{args.__name__.strip('_')}"
            directory.mkdir()
            result = UpResult(args(directory), directory)
            procs = Procs(private_domain())  # drawn here, in one thread: every run has its own domain
            self.procs.append(procs)
            self.results[args] = result
            jobs.append((procs, result))
        with ThreadPoolExecutor(max_workers=PARALLEL) as pool:
            for _ in pool.map(lambda job: self._one(*job), jobs):
                pass

    @staticmethod
    def _one(procs: Procs, result: UpResult) -> None:
        start = time.monotonic()
        p = procs.up("--json", *result.args)
        try:
            result.out, result.err = p.communicate(timeout=TIMEOUT)
            result.returncode = p.returncode
        except Exception as exc:  # a run that hangs is that run's failure, not the others'
            result.err = f"{type(exc).__name__}: {exc}"
        finally:
            procs.close()
            result.wall = time.monotonic() - start

    def summary(self) -> str:
        """One line per run: its wall seconds beside the two-at-a-time batch's (for --durations-like tuning)."""
        return "\n".join(f"  up run {r.directory.name}: {r.wall:.1f} s wall, exit {r.returncode}" for r in self.results.values())

    def result(self, args: Args) -> UpResult:
        return self.results[args]

    def close(self) -> None:
        for procs in self.procs:
            procs.close()
