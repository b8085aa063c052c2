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
