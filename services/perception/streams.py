"""Raw sensor samples on sim time -> a filtered stream at a fixed rate (pure core).

The sim publishes raw scale and hotplate samples stamped with sim time, at whatever rate it
runs them. ``FixedRateStream`` turns them into one filtered output per tick of a fixed grid on
sim time (``k / rate_hz``), which is the rate ``StreamFilter`` was tuned for: each tick feeds the
newest raw sample stamped at or before it (zero-order hold), and the output is stamped with
that raw sample's sim time, so that ``delay_s`` (the filter's group delay) is the delay
relative to the stamp, whatever the raw rate.

Sim time that goes backwards (a sim reset) or jumps by more than ``max_gap_s`` restarts the
filter: output across a reset or a long pause would blend two unrelated signals.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.base import Header
from schemas.perception import ScaleReading, TemperatureReading
from schemas.sim import HotplateRaw, ScaleRaw
from services.perception.filters import SCALE_FILTER, TEMPERATURE_FILTER, FilterConfig, StreamFilter


@dataclass(frozen=True)
class FilteredSample:
    """One output tick: stamp_ns is the sim time of the raw sample used; tick_ns the grid time."""

    stamp_ns: int
    tick_ns: int
    value: float
    raw: float
    settled: bool
    delay_s: float


class FixedRateStream:
    """Resample a raw stream onto the ``config.rate_hz`` grid of sim time and filter it."""

    def __init__(self, config: FilterConfig, max_gap_s: float = 1.0) -> None:
        if max_gap_s <= 0:
            raise ValueError(f"max_gap_s must be > 0, got {max_gap_s}")
        self.config = config
        self.filter = StreamFilter(config)
        self.period_ns = round(1e9 / config.rate_hz)
        self.max_gap_ns = round(max_gap_s * 1e9)
        self._next_tick: int | None = None
        self._last: tuple[int, float] | None = None
        self.restarts = 0

    def _restart(self, stamp_ns: int) -> None:
        self.filter.reset()
        # the first tick at or after the first sample: ceil(stamp / period) * period
        self._next_tick = -(-stamp_ns // self.period_ns) * self.period_ns
        self._last = None

    def push(self, stamp_ns: int, raw: float) -> list[FilteredSample]:
        """Feed one raw sample (sim time ns, value); returns the ticks it completes, oldest first.

        A tick is complete once a sample at or after it has arrived, so the output runs one raw
        sample behind; every tick between the previous sample and this one gets the previous
        sample (the newest at or before it), a tick equal to this stamp gets this sample.
        """
        if self._next_tick is None or (self._last is not None and (
            stamp_ns < self._last[0] or stamp_ns - self._last[0] > self.max_gap_ns
        )):
            if self._next_tick is not None:
                self.restarts += 1
            self._restart(stamp_ns)
        assert self._next_tick is not None
        out: list[FilteredSample] = []
        while self._next_tick <= stamp_ns:
            held = (stamp_ns, raw) if self._next_tick == stamp_ns or self._last is None else self._last
            y = self.filter.update(held[1])
            out.append(FilteredSample(held[0], self._next_tick, y, held[1], self.filter.settled, self.filter.delay_s()))
            self._next_tick += self.period_ns
        self._last = (stamp_ns, float(raw))
        return out


class SensorStreams:
    """The sim's raw scale and hotplate samples -> perception's filtered readings, each stamped with
    the sim time of its raw sample and carrying the filter's group delay. The perception service
    publishes what these return; an in-process lab (``services/skills/lab_stepped.py``) reads them."""

    def __init__(self) -> None:
        self.scale = FixedRateStream(SCALE_FILTER)
        self.temperature = FixedRateStream(TEMPERATURE_FILTER)

    def on_scale(self, msg: ScaleRaw) -> list[ScaleReading]:
        return [ScaleReading(header=Header(stamp_ns=s.stamp_ns), mass_g=s.value, raw_g=s.raw, settled=s.settled,
                             delay_s=s.delay_s) for s in self.scale.push(msg.header.stamp_ns, msg.mass_g)]

    def on_hotplate(self, msg: HotplateRaw) -> list[TemperatureReading]:
        return [TemperatureReading(header=Header(stamp_ns=s.stamp_ns), temp_c=s.value, raw_c=s.raw, delay_s=s.delay_s)
                for s in self.temperature.push(msg.header.stamp_ns, msg.plate_temp_c)]
