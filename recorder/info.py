"""``info FILE``: what a recording holds: duration, start and end, counts and rates per channel, schemas.

A complete file is summarised from its MCAP summary section (no chunk is decompressed); a cut
file is read linearly up to the cut, reported as such, with the ``recover`` command to run.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from dataclasses import asdict, dataclass, field
from typing import TextIO

from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema

from recorder.channels import COMPANION_PARTS
from recorder.mcapio import READ_ERRORS, Scan, channel_part, check_file, describe_truncation


@dataclass
class ChannelInfo:
    """One MCAP channel. rate_hz: count / recording duration (what ``mcap info`` calls freq)."""

    id: int
    topic: str
    key: str
    part: str
    zenoh_encoding: str
    message_encoding: str
    schema: str
    count: int
    rate_hz: float


@dataclass
class FileInfo:
    """messages: Zenoh samples (puts and deletes; attachments are counted separately)."""

    path: str
    size_bytes: int
    complete: bool
    library: str = ""
    start_ns: int = 0
    end_ns: int = 0
    duration_s: float = 0.0
    messages: int = 0
    attachments: int = 0
    records_read_error: str = ""
    channels: list[ChannelInfo] = field(default_factory=list)
    schemas: list[str] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    hint: str = ""


def _fill(info: FileInfo, schemas: dict[int, Schema], channels: dict[int, Channel], counts: dict[int, int]) -> None:
    info.duration_s = max(info.end_ns - info.start_ns, 0) / 1e9
    info.schemas = sorted({s.name for s in schemas.values()})
    for cid, ch in sorted(channels.items()):
        key, enc, part, _ = channel_part(ch)
        n = counts.get(cid, 0)
        if part in COMPANION_PARTS:
            info.attachments += n
        else:
            info.messages += n
        info.channels.append(ChannelInfo(
            id=cid, topic=ch.topic, key=key, part=part, zenoh_encoding=enc, message_encoding=ch.message_encoding,
            schema=schemas[ch.schema_id].name if ch.schema_id in schemas else "", count=n,
            rate_hz=round(n / info.duration_s, 3) if info.duration_s > 0 else 0.0))


def _from_summary(info: FileInfo) -> bool:
    with open(info.path, "rb") as f:
        try:
            reader = make_reader(f)
            header = reader.get_header()
            summary = reader.get_summary()
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except READ_ERRORS:
            return False
    if summary is None or summary.statistics is None:
        return False
    st = summary.statistics
    info.library = header.library
    info.start_ns, info.end_ns = st.message_start_time, st.message_end_time
    info.metadata = meta
    _fill(info, summary.schemas, summary.channels, dict(st.channel_message_counts))
    return True


def _from_scan(info: FileInfo) -> None:
    scan = Scan(info.path)
    counts: dict[int, int] = {}
    start, end = None, None
    for rec in scan.records():
        if isinstance(rec, Message):
            counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
            start = rec.log_time if start is None else min(start, rec.log_time)
            end = rec.log_time if end is None else max(end, rec.log_time)
        elif isinstance(rec, Header):
            info.library = rec.library
        elif isinstance(rec, Metadata):
            info.metadata[rec.name] = dict(rec.metadata)
    info.start_ns, info.end_ns = start or 0, end or 0
    info.records_read_error = scan.error
    _fill(info, scan.schemas, scan.channels, counts)
    if not info.complete or scan.truncated:
        info.complete = False
        info.hint = describe_truncation(info.path, scan)


def file_info(path: str) -> FileInfo:
    """Summarise ``path``. Raises RecorderError for a missing or non-MCAP file; a cut file gets ``hint``."""
    complete = check_file(path)
    info = FileInfo(path=path, size_bytes=os.path.getsize(path), complete=complete)
    if not (complete and _from_summary(info)):
        info = FileInfo(path=path, size_bytes=info.size_bytes, complete=complete)
        _from_scan(info)
    return info


def _when(ns: int) -> str:
    t = dt.datetime.fromtimestamp(ns / 1e9, tz=dt.UTC)
    return t.strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"


def print_info(info: FileInfo, out: TextIO, as_json: bool = False) -> None:
    if as_json:
        out.write(json.dumps(asdict(info), indent=2) + "\n")
        return
    lines = [
        f"file:      {info.path}  ({info.size_bytes / 1e6:.3f} MB{'' if info.complete else ', TRUNCATED'})",
        f"library:   {info.library}",
        f"start:     {_when(info.start_ns)}  ({info.start_ns} ns)" if info.messages else "start:     -",
        f"end:       {_when(info.end_ns)}  ({info.end_ns} ns)" if info.messages else "end:       -",
        f"duration:  {info.duration_s:.3f} s",
        f"messages:  {info.messages:,d}" + (f"  (+ {info.attachments:,d} attachments)" if info.attachments else ""),
        f"channels:  {len(info.channels)}",
        f"schemas:   {', '.join(info.schemas) if info.schemas else '-'}",
    ]
    w = max([len(c.topic) for c in info.channels] + [5])
    lines.append(f"  {'topic':<{w}}  {'count':>9}  {'rate_hz':>9}  {'zenoh encoding':<34}  schema")
    for c in info.channels:
        lines.append(f"  {c.topic:<{w}}  {c.count:>9,d}  {c.rate_hz:>9.2f}  {c.zenoh_encoding or '-':<34}  "
                     f"{c.schema or '(schemaless ' + c.message_encoding + ')'}")
    if info.hint:
        lines.append(f"warning: {info.hint}")
    out.write("\n".join(lines) + "\n")
