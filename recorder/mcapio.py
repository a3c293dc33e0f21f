"""MCAP on disk: the live writer (``McapSink``) and a linear reader (``Scan``) that survives a cut file.

``Scan`` reads records in file order with mcap's ``StreamReader`` instead of ``make_reader``: a file
whose writer was killed has no footer, and ``make_reader`` then seeks to garbage
(``RecordLengthLimitExceeded``), while a linear read yields every complete record up to the cut.
File order is receipt order (one writer thread), which is also what ``play`` needs.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from recorder.channels import Catalog, ChannelSpec, Content, Part, content_of, header_stamp_ns
from recorder.errors import EXIT_FILE, EXIT_USAGE, RecorderError

MAGIC = b"\x89MCAP0\r\n"
LIBRARY = "autochem-recorder/1"
RECORD_SIZE_LIMIT = 1 << 30  # 1 GiB: larger than any chunk we write, small enough to reject garbage lengths
# Errors a cut or damaged file raises while it is read linearly (a short read, a half chunk that
# does not decompress, a string field cut in the middle).
READ_ERRORS: tuple[type[BaseException], ...] = (McapError, zstandard.ZstdError, struct.error, UnicodeDecodeError,
                                                ValueError, RuntimeError)
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def check_file(path: str) -> bool:
    """Check that ``path`` is an MCAP file. Returns True when it is complete (ends with the magic).

    Raises RecorderError for a missing file, a directory, or a file that is not MCAP.
    """
    if not os.path.exists(path):
        raise RecorderError(f"{path}: no such file")
    if os.path.isdir(path):
        raise RecorderError(f"{path}: is a directory, not an MCAP file")
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise RecorderError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
        if size < 2 * len(MAGIC):
            return False
        f.seek(size - len(MAGIC))
        return f.read(len(MAGIC)) == MAGIC


def open_new(path: str, force: bool) -> IO[bytes]:
    """Open ``path`` for writing; refuses to overwrite unless ``force``. Raises RecorderError."""
    if os.path.isdir(path):
        raise RecorderError(f"{path}: is a directory")
    try:
        return open(path, "wb" if force else "xb")
    except FileExistsError:
        raise RecorderError(f"{path} exists; pass --force to overwrite it", EXIT_USAGE) from None
    except OSError as exc:
        raise RecorderError(f"cannot write {path}: {exc.strerror}") from None


@dataclass(frozen=True)
class Recorded:
    """One Zenoh sample as read back from a recording.

    key: the Zenoh key; encoding: its Zenoh encoding; kind: ``put`` or ``delete``; log_time_ns:
    receipt time (Unix epoch ns); publish_time_ns: the header's sim stamp, else the receipt time;
    content: ``json`` or ``raw``; payload and attachment: the verbatim bytes (attachment None when
    the sample had none); schema: the schema name ("" when schemaless). kind ``invalid``: a payload
    that did not decode into its type (``error`` says why, ``schema`` names the type it failed).
    """

    key: str
    encoding: str
    kind: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    content: str
    payload: bytes
    attachment: bytes | None
    schema: str
    error: str = ""


def channel_part(ch: Channel) -> tuple[str, str, str, str]:
    """(key, zenoh encoding, part, content) of a channel; a foreign MCAP channel reads as a payload."""
    m = ch.metadata
    if "zenoh_part" in m:
        return m.get("zenoh_key", ch.topic), m.get("zenoh_encoding", ""), m["zenoh_part"], m.get("content", "raw")
    content = "json" if ch.message_encoding == "json" else "raw"
    enc = "application/json" if content == "json" else ch.message_encoding
    return ch.topic, enc, "payload", content


class Scan:
    """A linear read of one MCAP file. After iterating, ``truncated`` and ``error`` say how it ended.

    ``records()`` yields raw mcap records (Header, Schema, Channel, Message, Metadata, ...);
    ``samples()`` yields ``Recorded`` samples with their attachments paired back on.
    """

    def __init__(self, path: str) -> None:
        self.path = path
        self.complete = check_file(path)
        self.truncated = False
        self.error = ""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.orphans = 0  # messages whose channel record was lost

    def records(self) -> Iterator[Any]:
        with open(self.path, "rb") as f:
            it = StreamReader(f, record_size_limit=RECORD_SIZE_LIMIT).records
            while True:
                try:
                    rec = next(it)
                except StopIteration:
                    return
                except READ_ERRORS as exc:
                    self.truncated = True
                    self.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                    return
                if isinstance(rec, Schema):
                    self.schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    self.channels[rec.id] = rec
                yield rec

    def samples(self) -> Iterator[Recorded]:
        pending: tuple[int, bytes] | None = None  # the attachment just before its payload
        pending_error: tuple[int, bytes] | None = None  # the decode error just before an invalid payload
        for rec in self.records():
            if not isinstance(rec, Message):
                continue
            ch = self.channels.get(rec.channel_id)
            if ch is None:
                self.orphans += 1
                continue
            key, enc, part, content = channel_part(ch)
            if part == "attachment":
                pending = (rec.sequence, rec.data)
                continue
            if part == "error":
                pending_error = (rec.sequence, rec.data)
                continue
            att = pending[1] if pending is not None and pending[0] == rec.sequence else None
            pending = None
            if part == "invalid":
                err = _error_of(pending_error[1]) if pending_error and pending_error[0] == rec.sequence else {}
                pending_error = None
                yield Recorded(key=key, encoding=enc, kind="invalid", log_time_ns=rec.log_time,
                               publish_time_ns=rec.publish_time, sequence=rec.sequence, content="raw",
                               payload=rec.data, attachment=err.get("attachment", "").encode() or None,
                               schema=ch.metadata.get("expected_schema", ""), error=err.get("error", ""))
                continue
            schema = self.schemas[ch.schema_id].name if ch.schema_id in self.schemas else ""
            yield Recorded(key=key, encoding=enc, kind="delete" if part == "delete" else "put",
                           log_time_ns=rec.log_time, publish_time_ns=rec.publish_time, sequence=rec.sequence,
                           content=content, payload=rec.data, attachment=att, schema=schema)


def _error_of(data: bytes) -> dict[str, str]:
    try:
        d = json.loads(data)
    except ValueError:
        return {}
    return {k: str(v) for k, v in d.items()} if isinstance(d, dict) else {}


class McapSink:
    """Writes Zenoh samples to an MCAP file, registering one channel per (key, encoding, content, part).

    chunk_size: bytes of uncompressed data per chunk (small, so little is held in memory);
    ``flush()`` (called on a timer by ``record``) closes the open chunk and writes it out, so a
    killed recorder loses at most what arrived since the last flush.
    """

    def __init__(self, path: str, *, root: str, force: bool = False, chunk_size: int = 256 * 1024,
                 compression: str = "zstd", metadata: dict[str, str] | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise RecorderError(f"--compression {compression!r}: choose one of {', '.join(COMPRESSIONS)}",
                                EXIT_USAGE)
        self.path = path
        self.catalog = Catalog(root)
        self._f = open_new(path, force)
        self._w = Writer(self._f, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
        self._w.start(profile="", library=LIBRARY)
        if metadata:
            self._w.add_metadata("autochem.recorder", metadata)
        self._channels: dict[tuple[str, str, Content, Part], int] = {}
        self._schemas: dict[str, int] = {}
        self.samples = 0
        self.invalid = 0
        self.per_key: dict[str, int] = {}
        self._closed = False

    def _channel(self, key: str, encoding: str, content: Content, part: Part) -> int:
        ident = (key, encoding, content, part)
        cid = self._channels.get(ident)
        if cid is None:
            spec: ChannelSpec = self.catalog.spec(key, encoding, content, part)
            sid = 0
            if spec.schema_name:
                sid = self._schemas.get(spec.schema_name, 0)
                if not sid:
                    sid = self._schemas[spec.schema_name] = self._w.register_schema(
                        name=spec.schema_name, encoding="jsonschema", data=spec.schema_data)
            cid = self._channels[ident] = self._w.register_channel(
                topic=spec.topic, message_encoding=spec.message_encoding, schema_id=sid, metadata=spec.metadata)
        return cid

    def write(self, key: str, encoding: str, payload: bytes, attachment: bytes | None, log_time_ns: int,
              delete: bool = False) -> None:
        """Write one sample verbatim. log_time_ns: receipt time, Unix epoch ns."""
        seq = self.samples & 0xFFFFFFFF
        if delete:
            self._w.add_message(channel_id=self._channel(key, encoding, "raw", "delete"), log_time=log_time_ns,
                                publish_time=log_time_ns, sequence=seq, data=b"")
        else:
            content = content_of(encoding, payload, "payload")
            expected, error = self.catalog.check(key, encoding, payload) if content == "json" else ("", "")
            if error:
                self._write_invalid(key, encoding, payload, attachment, log_time_ns, seq, expected, error)
                self.samples += 1
                self.invalid += 1
                self.per_key[key] = self.per_key.get(key, 0) + 1
                return
            stamp = header_stamp_ns(payload) if content == "json" else 0
            if attachment is not None:
                att_content = content_of("", attachment, "attachment")
                if not stamp and att_content == "json":
                    stamp = header_stamp_ns(attachment)
                self._w.add_message(channel_id=self._channel(key, "", att_content, "attachment"),
                                    log_time=log_time_ns, publish_time=stamp or log_time_ns, sequence=seq,
                                    data=attachment)
            self._w.add_message(channel_id=self._channel(key, encoding, content, "payload"), log_time=log_time_ns,
                                publish_time=stamp or log_time_ns, sequence=seq, data=payload)
        self.samples += 1
        self.per_key[key] = self.per_key.get(key, 0) + 1

    def _write_invalid(self, key: str, encoding: str, payload: bytes, attachment: bytes | None, log_time_ns: int,
                       seq: int, expected: str, error: str) -> None:
        """The flagged pair of an invalid payload: its error, then its bytes (channels.py docstring)."""
        note = json.dumps({"error": error, "expected_schema": expected,
                           "attachment": (attachment or b"").decode("utf-8", "replace")}).encode()
        parts: tuple[tuple[Part, bytes], ...] = (("error", note), ("invalid", payload))
        for part, data in parts:
            ident: tuple[str, str, Content, Part] = (key, encoding, "raw", part)
            cid = self._channels.get(ident)
            if cid is None:
                spec = self.catalog.invalid_spec(key, encoding, part, expected)
                cid = self._channels[ident] = self._w.register_channel(
                    topic=spec.topic, message_encoding=spec.message_encoding, schema_id=0, metadata=spec.metadata)
            self._w.add_message(channel_id=cid, log_time=log_time_ns, publish_time=log_time_ns, sequence=seq, data=data)

    @property
    def channel_count(self) -> int:
        return len(self._channels)

    def size_bytes(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (survives a SIGKILL, not a power cut)."""
        self._w.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._w.finish()
        finally:
            self._f.close()


def describe_truncation(path: str, scan: Scan) -> str:
    """The one-line hint printed for a cut file."""
    return (f"{path} is truncated (no MCAP footer; its writer was probably killed"
            f"{': ' + scan.error if scan.error else ''}). Rebuild it with: "
            f"python -m recorder recover {path} FIXED.mcap")


__all__ = ["EXIT_FILE", "McapSink", "Recorded", "Scan", "check_file", "describe_truncation", "open_new"]
