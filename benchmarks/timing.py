"""The one timing rule of the benchmark scripts: the shortest wall time of several calls (the least disturbed by
the rest of the machine; every script then prints ratios of such times measured in the same run)."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(run: Callable[[], object], repeats: int = 3) -> float:
    """The shortest wall time of ``repeats`` calls of ``run`` (s)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return best


class Steal:
    """The share of the machine's CPU time the hypervisor gave to other guests (Linux ``/proc/stat``'s *steal*) between
    :meth:`start` and :meth:`share`: on a shared virtual machine a realtime figure measured while a tenth of the CPU
    went elsewhere is not the same figure as on a quiet hour, so the benchmarks print it beside their rows. NaN where
    ``/proc/stat`` is not there."""

    def __init__(self) -> None:
        self.start()

    @staticmethod
    def _ticks() -> tuple[int, int] | None:
        try:
            with open("/proc/stat") as f:
                fields = [int(x) for x in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        # user nice system idle iowait irq softirq steal (guest time is already in user)
        return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])

    def start(self) -> None:
        self._at = self._ticks()

    def share(self) -> float:
        """Steal over all CPU time since :meth:`start` (0-1; NaN without ``/proc/stat``)."""
        now = self._ticks()
        if now is None or self._at is None or now[1] <= self._at[1]:
            return float("nan")
        return (now[0] - self._at[0]) / (now[1] - self._at[1])
