"""``record``: subscribe to ``<root>/**`` (or the ``--include`` patterns) and write every sample to MCAP.

The Zenoh callback copies the sample's bytes, stamps the receipt time and enqueues; it never
writes a file and never calls Zenoh. One writer thread drains the queue, filters, writes, and
flushes the open chunk every ``flush_s`` so that a ``kill -9`` loses at most about that much.
If the writer falls behind by more than ``backlog_mib``, callbacks wait for it (back-pressure to
the publishers, which use BLOCK congestion control) rather than drop or exhaust memory.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

import zenoh

from recorder.errors import EXIT_BUS, RecorderError
from recorder.keys import KeyFilter, key_expr
from recorder.mcapio import McapSink
from services.runtime.bus import Bus, BusUnavailable
from services.runtime.config import BusConfig

_STOP = object()


@dataclass(frozen=True)
class RecordOptions:
    """out: the MCAP path; force: overwrite an existing ``out`` (refused otherwise);
    include/exclude: key expressions (include defaults to ``<root>/**``); duration_s / max_messages:
    stop by itself (None: until SIGINT/SIGTERM); flush_s: timer flush period, s (a ``kill -9`` loses
    at most about that much); chunk_kib: MCAP chunk size, KiB; compression: the chunks' compression,
    a key of ``mcapio.COMPRESSIONS``; progress_s: stderr progress period, s (0: off); backlog_mib:
    the queue the writer may fall behind by, MiB, before callbacks wait for it (module docstring)."""

    out: str
    force: bool = False
    include: Sequence[str] = ()
    exclude: Sequence[str] = ()
    duration_s: float | None = None
    max_messages: int | None = None
    flush_s: float = 0.5
    chunk_kib: int = 256
    compression: str = "zstd"
    progress_s: float = 1.0
    backlog_mib: int = 1024


@dataclass
class RecordStats:
    samples: int = 0
    channels: int = 0
    wall_s: float = 0.0
    size_bytes: int = 0
    filtered: int = 0
    per_key: dict[str, int] = field(default_factory=dict)


def subscription_patterns(include: Sequence[str]) -> list[str]:
    """The include patterns to subscribe to, without those another pattern already covers."""
    kes = [(p, key_expr(p, "--include")) for p in dict.fromkeys(include)]
    keep = []
    for i, (p, ke) in enumerate(kes):
        if not any(j != i and other.includes(ke) and (not ke.includes(other) or j < i)
                   for j, (_, other) in enumerate(kes)):
            keep.append(p)
    return keep


class _Backlog:
    """Bytes waiting in the queue; ``reserve`` blocks while more than ``limit`` are waiting."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.bytes = 0
        self.peak = 0
        self._cv = threading.Condition()

    def reserve(self, n: int) -> None:
        with self._cv:
            while self.bytes > self.limit:
                self._cv.wait(0.05)
            self.bytes += n
            self.peak = max(self.peak, self.bytes)

    def release(self, n: int) -> None:
        with self._cv:
            self.bytes -= n
            if self.bytes <= self.limit:
                self._cv.notify_all()


def _fmt_size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000
    return f"{n:.1f} GB"


def record(opts: RecordOptions, cfg: BusConfig, stop: threading.Event, err: TextIO) -> RecordStats:
    """Record until ``stop`` is set, ``duration_s`` passes or ``max_messages`` are written.

    Raises RecorderError for a bad filter, an existing ``out`` without ``force``, or no router.
    """
    root = cfg.root
    include = list(opts.include) or [f"{root}/**"]
    keep = KeyFilter(include, opts.exclude)
    patterns = subscription_patterns(include)
    pattern_kes = [zenoh.KeyExpr(p) for p in patterns]
    sink = McapSink(opts.out, root=root, force=opts.force, chunk_size=opts.chunk_kib * 1024,
                    compression=opts.compression,
                    metadata={"root": root, "include": " ".join(include), "exclude": " ".join(opts.exclude),
                              "endpoint": cfg.endpoint, "started_ns": str(time.time_ns())})
    try:
        bus = Bus.open(cfg)
    except BusUnavailable as exc:
        sink.close()
        os.unlink(opts.out)
        raise RecorderError(str(exc), EXIT_BUS) from None

    q: queue.SimpleQueue[Any] = queue.SimpleQueue()
    backlog = _Backlog(opts.backlog_mib * 1024 * 1024)
    stats = RecordStats()
    write_error: list[BaseException] = []
    dup_cache: dict[tuple[int, str], bool] = {}

    def duplicate(idx: int, key: str) -> bool:
        # a sample that matches several subscriptions arrives once per subscription: keep the first
        hit = dup_cache.get((idx, key))
        if hit is None:
            ke = zenoh.KeyExpr(key)
            hit = dup_cache[(idx, key)] = any(pattern_kes[j].includes(ke) for j in range(idx))
        return hit

    def writer() -> None:
        next_flush = time.monotonic() + opts.flush_s
        try:
            while True:
                try:
                    item = q.get(timeout=max(next_flush - time.monotonic(), 0.0))
                except queue.Empty:
                    item = None
                if item is _STOP:
                    return
                if item is not None:
                    idx, t_ns, key, enc, payload, att, is_delete = item
                    backlog.release(len(payload) + (len(att) if att else 0))
                    if idx and duplicate(idx, key):
                        continue
                    if opts.max_messages is not None and sink.samples >= opts.max_messages:
                        continue  # arrived after the last one we were asked for
                    if not keep(key):
                        stats.filtered += 1
                        continue
                    sink.write(key, enc, payload, att, t_ns, delete=is_delete)
                    if opts.max_messages is not None and sink.samples >= opts.max_messages:
                        stop.set()
                if time.monotonic() >= next_flush:
                    sink.flush()
                    next_flush = time.monotonic() + opts.flush_s
        except BaseException as exc:  # a disk error: stop recording, report it from the main thread
            write_error.append(exc)
            stop.set()

    def on_sample(idx: int) -> Any:
        def cb(s: zenoh.Sample) -> None:
            t_ns = time.time_ns()
            payload = s.payload.to_bytes()
            att = s.attachment.to_bytes() if s.attachment is not None else None
            backlog.reserve(len(payload) + (len(att) if att else 0))
            q.put((idx, t_ns, str(s.key_expr), str(s.encoding), payload, att, s.kind == zenoh.SampleKind.DELETE))
        return cb

    wt = threading.Thread(target=writer, name="recorder-writer", daemon=True)
    wt.start()
    subs = []
    t0 = time.monotonic()
    try:
        for i, p in enumerate(patterns):
            subs.append(bus.session.declare_subscriber(p, on_sample(i)))
        bus.declare_alive()
        print(f"recording {' '.join(patterns)}"
              f"{' excluding ' + ' '.join(opts.exclude) if opts.exclude else ''} -> {opts.out} "
              f"(endpoint {cfg.endpoint}; Ctrl-C to stop)", file=err, flush=True)
        last_n, last_t = 0, t0
        while not stop.is_set():
            now = time.monotonic()
            wait = opts.progress_s if opts.progress_s > 0 else 1.0
            if opts.duration_s is not None:
                left = t0 + opts.duration_s - now
                if left <= 0:
                    break
                wait = min(wait, left)
            if stop.wait(wait):
                break
            if opts.progress_s > 0:
                now = time.monotonic()
                n = sink.samples
                rate = (n - last_n) / max(now - last_t, 1e-9)
                print(f"[record] {now - t0:7.1f} s  {n:>9,d} msgs  {rate:9.1f} msg/s  {sink.channel_count} channels"
                      f"  {_fmt_size(sink.size_bytes())}  backlog {_fmt_size(backlog.bytes)}", file=err, flush=True)
                last_n, last_t = n, now
    finally:
        for s in subs:
            s.undeclare()  # no callback runs after this, so the queue is complete
        q.put(_STOP)
        wt.join()
        try:
            sink.close()
        finally:
            bus.close()
    stats.samples = sink.samples
    stats.channels = sink.channel_count
    stats.wall_s = time.monotonic() - t0
    stats.size_bytes = os.path.getsize(opts.out)
    stats.per_key = dict(sink.per_key)
    if write_error:
        raise RecorderError(f"writing {opts.out} failed: {write_error[0]}")
    print(f"recorded {stats.samples:,d} messages on {stats.channels} channels in {stats.wall_s:.1f} s"
          f" -> {opts.out} ({_fmt_size(stats.size_bytes)}; peak backlog {_fmt_size(backlog.peak)})",
          file=err, flush=True)
    return stats
