"""Loop timing statistics (runtime/stats.py): the histogram's percentiles against numpy's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from antx_offboard.runtime.stats import Histogram, LoopStats


@pytest.mark.parametrize("seed", range(5))
def test_histogram_percentiles_bracket_numpys_within_one_bin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    xs = 10 ** rng.uniform(-6.5, 0.5, size=int(rng.integers(1, 3000)))
    h = Histogram()
    for x in xs:
        h.add(float(x))
    pcts = (0.0, 1.0, 50.0, 90.0, 99.0, 99.9, 100.0)
    got = h.percentiles(*pcts)
    for pct, g in zip(pcts, got):
        # the sample of rank ceil(n p / 100) (numpy's inverted CDF): the histogram gives the
        # upper edge of its 1 % bin, capped at the largest sample (samples under 1 us: 1 us)
        s = float(np.percentile(xs, pct, method="inverted_cdf"))
        assert g == h.percentile(pct)
        assert max(s, 0.0) <= g * (1 + 1e-12) or s <= 1e-6
        assert g <= max(s * 1.01 * (1 + 1e-12), 1e-6 * 1.01)


def test_empty_histogram_and_summary_are_nan() -> None:
    assert math.isnan(Histogram().percentile(50))
    s = LoopStats(0.004).summary()
    assert math.isnan(s.latency_ms_p50) and math.isnan(s.rate_hz)


def test_loop_summary_by_hand() -> None:
    st = LoopStats(0.01)
    for k, t in enumerate([0.0, 0.01, 0.02, 0.04, 0.05]):    # one 20 ms gap: a miss
        st.tick(t, 0.002 if k != 4 else 0.02, 0.001)          # the last overruns 10 ms
    s = st.summary()
    assert s.ticks == 5 and s.rate_hz == pytest.approx(4 / 0.05)
    assert s.overruns == 1 and s.deadline_miss_pct == pytest.approx(100 * 2 / 5)
    assert 1.0 <= s.latency_ms_p50 <= 1.01 and 2.0 <= s.compute_us_p50 / 1e3 <= 2.02
    assert 20.0 <= s.compute_us_p99 / 1e3 <= 20.2
