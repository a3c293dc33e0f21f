"""Fixed-rate resampling of raw sensor samples on sim time (services/perception/streams.py)."""

from __future__ import annotations

import pytest

from services.perception.filters import FilterConfig, StreamFilter
from services.perception.streams import FixedRateStream

CFG = FilterConfig(rate_hz=10.0, median_window=3, tau_s=0.2, settle_band=0.1, settle_time_s=0.3)
MS = 1_000_000


def test_ticks_hold_the_newest_sample_at_or_before_them() -> None:
    s = FixedRateStream(CFG)
    # first sample at 150 ms: the grid starts at 200 ms, nothing is complete yet
    assert s.push(150 * MS, 1.0) == []
    # a sample at 370 ms completes the ticks at 200 and 300 ms, both with the 150 ms sample
    out = s.push(370 * MS, 5.0)
    assert [o.tick_ns for o in out] == [200 * MS, 300 * MS]
    assert [(o.stamp_ns, o.raw) for o in out] == [(150 * MS, 1.0), (150 * MS, 1.0)]
    # a sample exactly on a tick is that tick's input
    out = s.push(400 * MS, 9.0)
    assert [(o.tick_ns, o.stamp_ns, o.raw) for o in out] == [(400 * MS, 400 * MS, 9.0)]
    # the filter saw 1, 1, 9 at 10 Hz: replay them through a fresh filter
    f = StreamFilter(CFG)
    expect = [f.update(x) for x in (1.0, 1.0, 9.0)]
    assert out[0].value == pytest.approx(expect[-1])
    assert out[0].delay_s == pytest.approx(CFG.predicted_delay_s())


def test_a_sim_reset_or_long_gap_restarts_the_filter() -> None:
    s = FixedRateStream(CFG, max_gap_s=1.0)
    for k in range(10):
        s.push(k * 100 * MS, 100.0)
    # sim time back to 0 (a reset): the old level must not leak into the new stream
    assert s.push(0, 0.0)[0].value == 0.0 and s.restarts == 1
    s.push(100 * MS, 0.0)
    # 5 s of silence: restart again rather than emit 50 held ticks
    out = s.push(5_100 * MS, 3.0)
    assert s.restarts == 2 and [o.value for o in out] == [3.0]
    with pytest.raises(ValueError, match="max_gap_s"):
        FixedRateStream(CFG, max_gap_s=0)
