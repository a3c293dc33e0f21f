"""``play FILE``: republish a recording with its original timing, under a prefix or a remap.

Message i is sent at ``t0 + (log_time_i - log_time_first) / rate`` on a monotonic clock, so timing
errors do not accumulate. Payload, encoding and attachment go out byte for byte, through declared
publishers with BLOCK congestion control (a replay must not drop what the recording kept).
A replay onto the live root (``lab/...``) is refused unless ``--allow-live``: that is what keeps
a replay from colliding with live services by accident.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TextIO

import zenoh
from mcap.reader import make_reader

from recorder.errors import EXIT_BUS, EXIT_USAGE, RecorderError
from recorder.keys import KeyFilter, Remapper, under
from recorder.mcapio import READ_ERRORS, Scan, channel_part, check_file, describe_truncation
from services.runtime.bus import Bus, BusUnavailable
from services.runtime.config import BusConfig

_SPIN_S = 0.05  # waits shorter than this use time.sleep; longer ones wait on the stop event
# Stay idle a moment after the last put: closing the session at once competes for the CPU with
# Zenoh's send thread and delayed the last message by up to 5 ms on a busy 2-core machine.
_LINGER_S = 0.2


@dataclass(frozen=True)
class PlayOptions:
    """path: the MCAP file; rate: playback speed factor (2 = twice as fast); start_offset_s: skip the
    first seconds of the recording; include/exclude: key expressions on the recorded keys;
    prefix/remap: where the messages go (``recorder.keys.Remapper``: under a prefix, or one root to
    another); loop: start again at the end until stopped; allow_live: let messages go onto the live
    root (off by default: module docstring); delay_s: wait before the first message, s; progress_s:
    stderr progress period, s (0: off)."""

    path: str
    rate: float = 1.0
    loop: bool = False
    start_offset_s: float = 0.0
    include: Sequence[str] = ()
    exclude: Sequence[str] = ()
    prefix: str | None = None
    remap: Sequence[str] = ()
    allow_live: bool = False
    delay_s: float = 0.0
    progress_s: float = 1.0


@dataclass
class PlayStats:
    published: int = 0
    loops: int = 0
    wall_s: float = 0.0
    truncated: bool = False
    max_late_ms: float = 0.0  # the worst delay of a put after its due time (sender side)
    late_over_1ms: int = 0
    skipped_invalid: int = 0


def _recorded_keys(path: str) -> list[str] | None:
    """Every key in a complete file's summary (None when there is no readable summary)."""
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except READ_ERRORS:
            return None
    if summary is None:
        return None
    return sorted({channel_part(ch)[0] for ch in summary.channels.values()})


class LiveGuard:
    """Refuses a target key under the live root unless allowed (checked before anything is sent)."""

    def __init__(self, root: str, allow: bool) -> None:
        self.root, self.allow = root, allow
        self._ok: set[str] = set()

    def check(self, src: str, dst: str) -> None:
        if dst in self._ok:
            return
        if not self.allow and under(dst, self.root):
            raise RecorderError(
                f"refusing to replay {src} onto the live root {self.root!r} (as {dst}): it would collide with "
                f"live services. Use --prefix replay (-> replay/{src}), --remap {self.root}=replay, "
                f"or --allow-live if you mean it", EXIT_USAGE)
        self._ok.add(dst)


def play(opts: PlayOptions, cfg: BusConfig, stop: threading.Event, err: TextIO) -> PlayStats:
    """Replay ``opts.path``; returns when it is done (or stopped). Raises RecorderError on bad input."""
    if not opts.rate > 0:
        raise RecorderError(f"--rate must be > 0, got {opts.rate}", EXIT_USAGE)
    if opts.start_offset_s < 0:
        raise RecorderError(f"--start-offset must be >= 0, got {opts.start_offset_s}", EXIT_USAGE)
    keep = KeyFilter(opts.include, opts.exclude)
    remap = Remapper.parse(opts.prefix, opts.remap)
    guard = LiveGuard(cfg.root, opts.allow_live)
    check_file(opts.path)
    keys = _recorded_keys(opts.path)
    total = None
    if keys is not None:
        for k in keys:
            if keep(k):
                guard.check(k, remap(k))
    try:
        bus = Bus.open(cfg)
    except BusUnavailable as exc:
        raise RecorderError(str(exc), EXIT_BUS) from None
    stats = PlayStats()
    pubs: dict[str, Any] = {}
    t_start = time.monotonic()
    try:
        for k in keys or ():  # declare up front, so no declaration delays the first message of a key
            if keep(k):
                pubs[remap(k)] = _declare(bus.session, remap(k))
        if opts.delay_s > 0:
            stop.wait(opts.delay_s)
        while not stop.is_set():
            scan = Scan(opts.path)
            n = _play_once(scan, opts, keep, remap, guard, bus.session, pubs, stop, err, stats, total, t_start)
            stats.truncated = stats.truncated or scan.truncated
            if scan.truncated and stats.loops == 0:
                print(f"warning: {describe_truncation(opts.path, scan)}; played what was readable",
                      file=err, flush=True)
            stats.loops += 1
            total = n if total is None else total
            if not opts.loop or n == 0:
                break
    finally:
        time.sleep(_LINGER_S)
        for p in pubs.values():
            p.undeclare()
        bus.close()
    stats.wall_s = time.monotonic() - t_start
    print(f"played {stats.published:,d} messages in {stats.wall_s:.1f} s ({stats.loops} pass"
          f"{'es' if stats.loops != 1 else ''}, rate {opts.rate:g}x; worst send delay {stats.max_late_ms:.1f} ms, "
          f"{stats.late_over_1ms} sent > 1 ms late)", file=err, flush=True)
    return stats


def _declare(session: zenoh.Session, key: str) -> Any:
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE, express=True)


def _play_once(scan: Scan, opts: PlayOptions, keep: KeyFilter, remap: Remapper, guard: LiveGuard,
               session: zenoh.Session, pubs: dict[str, Any], stop: threading.Event, err: TextIO,
               stats: PlayStats, total: int | None, t_start: float) -> int:
    first_log: int | None = None
    base_log = 0
    base_wall = 0.0
    n = 0
    next_progress = time.monotonic() + opts.progress_s
    for r in scan.samples():
        if first_log is None:
            first_log = r.log_time_ns
        if r.kind == "invalid":  # a payload that did not decode is evidence, never replayed
            stats.skipped_invalid += 1
            continue
        if r.log_time_ns - first_log < opts.start_offset_s * 1e9 or not keep(r.key):
            continue
        dst = remap(r.key)
        guard.check(r.key, dst)
        if n == 0:
            base_log, base_wall = r.log_time_ns, time.perf_counter()
        due = base_wall + (r.log_time_ns - base_log) / 1e9 / opts.rate
        while True:
            dt = due - time.perf_counter()
            if dt <= 0 or stop.is_set():
                break
            if dt > _SPIN_S:
                stop.wait(dt - _SPIN_S / 2)
            else:
                time.sleep(dt)
        if stop.is_set():
            break
        pub = pubs.get(dst)
        if pub is None:
            pub = pubs[dst] = _declare(session, dst)
        if r.kind == "delete":
            pub.delete()
        else:
            pub.put(r.payload, encoding=r.encoding or None, attachment=r.attachment)
        late_ms = (time.perf_counter() - due) * 1e3
        stats.max_late_ms = max(stats.max_late_ms, late_ms)
        stats.late_over_1ms += late_ms > 1.0
        n += 1
        stats.published += 1
        if opts.progress_s > 0 and time.monotonic() >= next_progress:
            played_s = (r.log_time_ns - base_log) / 1e9
            of = f"/{total:,d}" if total is not None else ""
            print(f"[play] pass {stats.loops + 1}  {n:,d}{of} msgs  recording t={played_s:.1f} s"
                  f"  wall {time.monotonic() - t_start:.1f} s  rate {opts.rate:g}x", file=err, flush=True)
            next_progress = time.monotonic() + opts.progress_s
    return n
