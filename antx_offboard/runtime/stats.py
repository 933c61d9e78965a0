"""Loop timing statistics in constant memory (fixed-bin histograms, 10 us resolution)."""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass
from itertools import accumulate

__all__ = ["Histogram", "LoopStats", "LoopSummary"]


class Histogram:
    """Log-spaced bins (1 % wide) from 1 us to ``max_s``: O(1) memory, percentiles to 1 %.

    Written by hand because the loop must not keep every sample (a 10-minute flight at 1 kHz
    would be 600k floats per statistic) and numpy's percentile needs them all.
    """

    _GROWTH = 1.01

    def __init__(self, max_s: float = 10.0, min_s: float = 1e-6) -> None:
        self.min_s = min_s
        self._log_g = math.log(self._GROWTH)
        self.bins = [0] * (int(math.log(max_s / min_s) / self._log_g) + 2)
        self.count = 0
        self.max_seen = 0.0

    def add(self, seconds: float) -> None:
        if seconds > self.max_seen:
            self.max_seen = seconds
        if seconds <= self.min_s:
            i = 0
        else:
            i = min(int(math.log(seconds / self.min_s) / self._log_g) + 1, len(self.bins) - 1)
        self.bins[i] += 1
        self.count += 1

    def percentile(self, pct: float) -> float:
        """Upper edge of the bin holding the pct-th percentile [s] (NaN when empty)."""
        return self.percentiles(pct)[0]

    def percentiles(self, *pcts: float) -> tuple[float, ...]:
        """:meth:`percentile` of each of ``pcts``, from one pass over the bins."""
        if self.count == 0:
            return (math.nan,) * len(pcts)
        # the first bin whose running count reaches the target (accumulate and bisect in C: a
        # Python walk over the ~1600 bins took ~0.15 ms per percentile, 0.8 ms per summary)
        acc = list(accumulate(self.bins))
        out = []
        for pct in pcts:
            i = bisect_left(acc, max(1, math.ceil(self.count * pct / 100.0)))
            out.append(self.max_seen if i >= len(acc) else min(self.min_s * self._GROWTH ** i, self.max_seen))
        return tuple(out)


@dataclass(frozen=True)
class LoopSummary:
    rate_hz: float
    ticks: int
    deadline_miss_pct: float
    overruns: int
    period_jitter_ms_p99: float
    latency_ms_p50: float
    latency_ms_p99: float
    compute_us_p50: float
    compute_us_p99: float

    def as_dict(self) -> dict[str, float]:
        return {
            "rate_hz": self.rate_hz, "ticks": self.ticks, "deadline_miss_pct": self.deadline_miss_pct,
            "overruns": self.overruns, "period_jitter_ms_p99": self.period_jitter_ms_p99,
            "latency_ms_p50": self.latency_ms_p50, "latency_ms_p99": self.latency_ms_p99,
            "compute_us_p50": self.compute_us_p50, "compute_us_p99": self.compute_us_p99,
        }


class LoopStats:
    """Per-tick timing: period (tick-to-tick), compute time, telemetry-to-setpoint latency.

    A deadline miss is a tick that came more than half a period late (interval > 1.5 T) or
    whose compute overran the period. Times in seconds of whichever clock the loop runs on.
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.jitter = Histogram()
        self.latency = Histogram()
        self.compute = Histogram()
        self.ticks = 0
        self.misses = 0
        self.overruns = 0
        self._last: float | None = None
        self._first: float | None = None
        self._end: float | None = None

    def tick(self, start_s: float, compute_s: float, latency_s: float | None) -> None:
        self.ticks += 1
        if self._first is None:
            self._first = start_s
        if self._last is not None:
            interval = start_s - self._last
            self.jitter.add(abs(interval - self.period_s))
            if interval > 1.5 * self.period_s:
                self.misses += 1
        self._last = start_s
        self._end = start_s
        self.compute.add(compute_s)
        if compute_s > self.period_s:
            self.overruns += 1
            self.misses += 1
        if latency_s is not None:
            self.latency.add(latency_s)

    def summary(self) -> LoopSummary:
        span = (self._end - self._first) if (self._first is not None and self._end is not None) else 0.0
        rate = (self.ticks - 1) / span if span > 0 else math.nan
        miss = 100.0 * self.misses / self.ticks if self.ticks else math.nan
        lat50, lat99 = self.latency.percentiles(50, 99)
        cpu50, cpu99 = self.compute.percentiles(50, 99)
        return LoopSummary(
            rate_hz=rate, ticks=self.ticks, deadline_miss_pct=miss, overruns=self.overruns,
            period_jitter_ms_p99=1e3 * self.jitter.percentile(99),
            latency_ms_p50=1e3 * lat50, latency_ms_p99=1e3 * lat99,
            compute_us_p50=1e6 * cpu50, compute_us_p99=1e6 * cpu99,
        )
