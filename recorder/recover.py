"""``recover IN OUT``: rebuild a valid, indexed MCAP file from one whose writer was killed.

The input is read linearly up to the cut (see ``mcapio.Scan``); every complete record is copied:
schemas, channels (ids remapped, metadata kept), messages, metadata and attachments. A message
whose channel record was lost with the tail cannot be typed and is counted as an orphan.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TextIO

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from recorder.channels import COMPANION_PARTS
from recorder.errors import EXIT_USAGE, RecorderError
from recorder.mcapio import LIBRARY, Scan, check_file, open_new


@dataclass
class RecoverStats:
    messages: int = 0  # MCAP messages, attachments included
    samples: int = 0  # Zenoh samples (puts and deletes): what `info` counts as messages
    channels: int = 0
    schemas: int = 0
    orphans: int = 0
    was_complete: bool = False
    cut_reason: str = ""
    first_log_ns: int = 0
    last_log_ns: int = 0


def recover(src: str, dst: str, *, force: bool = False, err: TextIO | None = None) -> RecoverStats:
    """Copy every readable record of ``src`` into a new complete file ``dst``.

    Raises RecorderError when ``src`` is missing or not MCAP, when ``dst`` is ``src``, or when
    ``dst`` exists and ``force`` is False.
    """
    check_file(src)
    if os.path.exists(dst) and os.path.samefile(src, dst):
        raise RecorderError(f"recover would overwrite its input {src}; give another OUT path", EXIT_USAGE)
    scan = Scan(src)
    stats = RecoverStats(was_complete=scan.complete)
    f = open_new(dst, force)
    w: Writer | None = None
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    attachment_channels: set[int] = set()
    try:
        for rec in scan.records():
            if w is None:
                header = rec if isinstance(rec, Header) else Header(profile="", library=LIBRARY)
                w = Writer(f, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
                w.start(profile=header.profile, library=header.library or LIBRARY)
            if isinstance(rec, Schema) and rec.id not in schema_ids:
                schema_ids[rec.id] = w.register_schema(name=rec.name, encoding=rec.encoding, data=rec.data)
            elif isinstance(rec, Channel) and rec.id not in channel_ids:
                channel_ids[rec.id] = w.register_channel(
                    topic=rec.topic, message_encoding=rec.message_encoding,
                    schema_id=schema_ids.get(rec.schema_id, 0), metadata=dict(rec.metadata))
                if rec.metadata.get("zenoh_part") in COMPANION_PARTS:
                    attachment_channels.add(rec.id)
            elif isinstance(rec, Message):
                cid = channel_ids.get(rec.channel_id)
                if cid is None:
                    stats.orphans += 1
                    continue
                w.add_message(channel_id=cid, log_time=rec.log_time, publish_time=rec.publish_time,
                              sequence=rec.sequence, data=rec.data)
                if stats.messages == 0:
                    stats.first_log_ns = rec.log_time
                stats.last_log_ns = max(stats.last_log_ns, rec.log_time)
                stats.messages += 1
                stats.samples += rec.channel_id not in attachment_channels
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
            elif isinstance(rec, Attachment):
                w.add_attachment(create_time=rec.create_time, log_time=rec.log_time, name=rec.name,
                                 media_type=rec.media_type, data=rec.data)
        if w is None:  # not even a header survived: still write a valid, empty file
            w = Writer(f)
            w.start(profile="", library=LIBRARY)
        w.finish()
    except BaseException:
        f.close()
        os.unlink(dst)
        raise
    f.close()
    stats.channels, stats.schemas = len(channel_ids), len(schema_ids)
    stats.cut_reason = scan.error
    if err is not None:
        how = "was complete; rewrote" if scan.complete and not scan.truncated else "was cut; saved"
        print(f"{src} {how} {stats.samples:,d} messages ({stats.messages:,d} MCAP records with attachments) "
              f"on {stats.channels} channels "
              f"({stats.schemas} schemas) -> {dst}"
              + (f"; {stats.orphans} messages lost their channel record" if stats.orphans else "")
              + (f"; the cut: {scan.error}" if scan.error else ""), file=err, flush=True)
    return stats
