"""Scale and temperature filters on synthetic noisy signals (seeded)."""

from __future__ import annotations

import numpy as np
import pytest

from services.perception.filters import (
    SCALE_FILTER,
    TEMPERATURE_FILTER,
    FilterConfig,
    StreamFilter,
    measure_ramp_delay_s,
)


def test_noise_reduction_on_a_constant_weight() -> None:
    rng = np.random.default_rng(0)
    f = StreamFilter(SCALE_FILTER)
    raw = 50.0 + rng.normal(0, 0.1, 2000)
    out = np.array([f.update(x) for x in raw])[200:]
    assert abs(out.mean() - 50.0) < 0.01
    # A first-order low-pass alone passes sqrt(a / (2 - a)) of white noise; the median only helps.
    a = SCALE_FILTER.alpha
    assert out.std() < np.sqrt(a / (2 - a)) * raw.std()
    assert out.std() < 0.45 * raw.std()


def test_median_rejects_isolated_spikes() -> None:
    f = StreamFilter(TEMPERATURE_FILTER)
    for _ in range(100):
        f.update(80.0)
    out = [f.update(x) for x in (80.0, 130.0, 80.0, 80.0, 30.0, 80.0, 80.0)]
    assert max(abs(y - 80.0) for y in out) < 1e-9


def test_step_response_and_settled_flag() -> None:
    c = SCALE_FILTER
    rng = np.random.default_rng(1)
    f = StreamFilter(c)
    for _ in range(100):
        f.update(rng.normal(0, 0.01))
    assert f.settled
    # The flag lags the input by the median's dead time, (N - 1) / 2 samples, then drops.
    ys = [f.update(20.0) for _ in range((c.median_window - 1) // 2 + 1)]
    assert not f.settled
    n = len(ys)
    while not f.settled:
        ys.append(f.update(20.0 + rng.normal(0, 0.01)))
        n += 1
        assert n < 200
    ys_a = np.array(ys)
    # After the median's (N-1)/2-sample dead time the low-pass rises as 1 - (1-a)^k.
    k = int(np.argmax(ys_a > 10.0))
    a = c.alpha
    expect_half = (c.median_window - 1) // 2 + int(np.ceil(np.log(0.5) / np.log(1 - a))) - 1
    assert abs(k - expect_half) <= 1
    assert abs(ys_a[-1] - 20.0) < c.settle_band
    # Settled needs a full settle window of outputs within the band.
    assert n * (1 / c.rate_hz) >= c.settle_time_s


@pytest.mark.parametrize("cfg", [SCALE_FILTER, TEMPERATURE_FILTER, FilterConfig(20.0, 1, 0.2, 0.1, 1.0)])
def test_measured_delay_matches_prediction(cfg: FilterConfig) -> None:
    assert measure_ramp_delay_s(cfg) == pytest.approx(cfg.predicted_delay_s(), rel=1e-4)
    assert StreamFilter(cfg).delay_s() == cfg.predicted_delay_s()


def test_delay_by_hand() -> None:
    # 10 Hz, 3-sample median (1 sample), tau = 1/(10 ln 2) so a = 1/2 and (1-a)/a = 1 sample.
    c = FilterConfig(10.0, 3, 1 / (10 * np.log(2)), 0.1, 1.0)
    assert c.alpha == pytest.approx(0.5)
    assert c.predicted_delay_s() == pytest.approx(0.2)


def test_noisy_ramp_lag_is_the_published_delay() -> None:
    c = SCALE_FILTER
    rng = np.random.default_rng(2)
    f = StreamFilter(c)
    t = np.arange(1000) / c.rate_hz
    y = np.array([f.update(2.0 * ti + rng.normal(0, 0.05)) for ti in t])
    lag = np.mean((2.0 * t[500:] - y[500:]) / 2.0)
    assert lag == pytest.approx(f.delay_s(), abs=0.01)


def test_bad_configs_are_refused() -> None:
    with pytest.raises(ValueError, match="odd"):
        FilterConfig(10.0, 4, 1.0, 0.1, 1.0)
    with pytest.raises(ValueError):
        FilterConfig(0.0, 3, 1.0, 0.1, 1.0)
