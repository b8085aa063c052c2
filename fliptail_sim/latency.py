"""Latency percentiles over a whole run in constant memory and time: a histogram on log-spaced bins.

The simulator measures the wall time from each state's publication to its first answer. Its status gave the p50/p99
of the last 5,000 answers (np.percentile over a deque): at 200 Hz that is the last 25 s of a 60 s run, at 1 kHz the
last 5 s, and the percentile cost about 90 µs of the simulator's CPU at every status (five a second under
``fliptail up``), on the loop's hot thread. The histogram holds every answer of the run; a percentile is a cumulative
sum over its bins.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LatencyHistogram"]

#: Bins per decade: each bin spans a factor 10**(1/BINS_PER_DECADE) (1.16 %), and a percentile is the geometric centre
#: of the bin it falls in, within 0.58 % of the sample it names.
BINS_PER_DECADE = 200
#: The range of the bins, s: 1 µs to 1,000 s (smaller and larger samples are counted in the first and last bin).
LOWEST, HIGHEST = 1e-6, 1e3


class LatencyHistogram:
    """Counts of latencies (s) on log-spaced bins; :meth:`percentile` over all of them."""

    def __init__(self) -> None:
        self.counts = np.zeros(round(math.log10(HIGHEST / LOWEST) * BINS_PER_DECADE), dtype=np.int64)
        self.count = 0

    def add(self, seconds: float) -> None:
        """One latency sample."""
        x = seconds / LOWEST
        i = int(math.log10(x) * BINS_PER_DECADE) if x > 1.0 else 0
        self.counts[min(i, len(self.counts) - 1)] += 1
        self.count += 1

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0-100) of the samples, s (NaN without any): the geometric centre of its bin."""
        if not self.count:
            return math.nan
        rank = q / 100.0 * self.count
        i = int(np.searchsorted(np.cumsum(self.counts), max(rank, 1.0), side="left"))
        return LOWEST * 10 ** ((i + 0.5) / BINS_PER_DECADE)
