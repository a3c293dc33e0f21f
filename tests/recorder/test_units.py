"""The recorder's pure parts: channel layout, content sniffing, header stamps, key filters, remaps,
and the MCAP writer/reader round trip, including a cut file and its recovery (no bus needed)."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest
from mcap.reader import make_reader

from recorder.channels import Catalog, content_of, header_stamp_ns, is_json
from recorder.errors import RecorderError
from recorder.info import file_info
from recorder.keys import KeyFilter, Remapper, under
from recorder.mcapio import McapSink, Scan
from recorder.record import subscription_patterns
from recorder.recover import recover
from schemas.base import Header, Heartbeat
from schemas.jsonschema import schema_bytes
from schemas.keys import Route


def test_catalog_types_channels_from_the_table_the_encoding_or_not_at_all() -> None:
    cat = Catalog("lab")
    spec = cat.spec("lab/heartbeat/state/beat", "application/json;Heartbeat@1", "json", "payload")
    assert (spec.topic, spec.message_encoding, spec.schema_name) == ("lab/heartbeat/state/beat", "json", "Heartbeat@1")
    assert spec.schema_data == schema_bytes(Heartbeat)
    assert spec.metadata == {"zenoh_key": "lab/heartbeat/state/beat", "zenoh_encoding": "application/json;Heartbeat@1",
                             "zenoh_part": "payload", "content": "json", "route": "heartbeat/state/beat"}
    # a zenoh-cli put on a table key (no encoding) is still typed by the key's route
    assert cat.spec("lab/heartbeat/state/beat", "zenoh/bytes", "json", "payload").schema_name == "Heartbeat@1"
    # a --prefixed replay is typed by the schema its encoding names
    spec = cat.spec("replay/lab/heartbeat/state/beat", "application/json;Heartbeat@1", "json", "payload")
    assert spec.schema_name == "Heartbeat@1" and spec.metadata["route"] == ""
    # an ad-hoc key: schemaless json; a binary payload: schemaless, encoding kept as the message encoding
    assert cat.spec("lab/x/y", "zenoh/bytes", "json", "payload").schema_name == ""
    spec = cat.spec("lab/x/y", "image/raw;rgb8", "raw", "payload")
    assert (spec.message_encoding, spec.schema_name) == ("image/raw;rgb8", "")
    assert cat.spec("lab/x/y", "", "raw", "attachment").topic == "lab/x/y#attachment"
    # the root is stripped chunk-wise: "labx/heartbeat/..." is not under "lab"
    assert cat.route("labx/heartbeat/state/beat") is None and cat.route("lab") is None


def test_catalog_types_the_attachment_of_a_binary_route() -> None:
    cam = Route("sim", "state", "camera_test", Heartbeat, binary=True)
    cat = Catalog("lab", table={cam.rel: cam})
    assert cat.spec("lab/sim/state/camera_test", "", "json", "attachment").schema_name == "Heartbeat@1"
    assert cat.spec("lab/sim/state/camera_test", "image/raw", "raw", "payload").schema_name == ""


def test_content_sniffing_and_header_stamps() -> None:
    assert content_of("application/json;X@1", b"{", "payload") == "json"  # trusted, not parsed
    assert content_of("image/jpeg", b"{}", "payload") == "raw"
    assert content_of("zenoh/bytes", b'{"a": 1}\n', "payload") == "json"  # zenoh-cli --line keeps the newline
    assert content_of("zenoh/bytes", b"hello", "payload") == "raw"
    assert content_of("", b"rid42", "attachment") == "raw" and content_of("", b"[1]", "attachment") == "json"
    assert is_json(b"12") and not is_json(b"") and not is_json(b'{"a":1} x')
    hb = msgspec.json.encode(Heartbeat(header=Header(stamp_ns=123_456), seq=1, wall_time_ns=9))
    assert header_stamp_ns(hb) == 123_456
    assert header_stamp_ns(msgspec.json.encode(Heartbeat(seq=1, wall_time_ns=9))) == 0  # 0 = no sim time yet
    assert header_stamp_ns(b'{"header": "nope"}') == 0 and header_stamp_ns(b"\x00\x01") == 0


def test_key_filter_remap_and_subscription_dedupe() -> None:
    keep = KeyFilter(["lab/**"], ["lab/sim/state/camera$*", "lab/*/state/health"])
    assert keep("lab/sim/state/clock") and not keep("lab/planner/state/health")
    assert not keep("lab/sim/state/camera0") and not keep("replay/lab/sim/state/clock")
    assert KeyFilter()("anything/at/all")
    with pytest.raises(RecorderError, match="--include 'lab//x'"):
        KeyFilter(["lab//x"])
    r = Remapper.parse(None, ["lab/sim=sim_old", "lab=replay"])
    assert r("lab/sim/state/clock") == "sim_old/state/clock"
    assert r("lab/planner/rpc/plan") == "replay/planner/rpc/plan" and r("labx/a") == "labx/a"
    assert Remapper.parse("replay/", [])("lab/a") == "replay/lab/a"
    for bad in ["nope", "=x", "a=", "lab/*=x", "a=b//c"]:
        with pytest.raises(RecorderError) as e:
            Remapper.parse(None, [bad])
        assert e.value.exit_code == 2
    assert under("lab/a", "lab") and under("lab", "lab") and not under("labx", "lab")
    assert subscription_patterns(["lab/**", "lab/sim/**", "other/*", "lab/**"]) == ["lab/**", "other/*"]


def _write(path: Path, n: int, flush_every: int | None = None) -> list[int]:
    """n samples on two keys (one with an attachment), a delete at the end; returns the file sizes
    after each flush."""
    sink = McapSink(str(path), root="lab", chunk_size=1 << 20)
    sizes = []
    for i in range(n):
        if i % 2:
            sink.write("lab/test/raw", "image/raw", bytes([i % 256]) * 100, json.dumps({"i": i}).encode(), 1000 + i)
        else:
            sink.write("lab/heartbeat/state/beat", "application/json;Heartbeat@1",
                       msgspec.json.encode(Heartbeat(header=Header(stamp_ns=5 + i), seq=i, wall_time_ns=i)), None,
                       1000 + i)
        if flush_every and (i + 1) % flush_every == 0:
            sink.flush()
            sizes.append(sink.size_bytes())
    sink.write("lab/test/raw", "zenoh/bytes", b"", None, 1000 + n, delete=True)
    sink.close()
    return sizes


def test_sink_and_scan_round_trip_pairs_attachments_and_keeps_bytes(tmp_path: Path) -> None:
    p = tmp_path / "rt.mcap"
    _write(p, 50)
    samples = list(Scan(str(p)).samples())
    assert len(samples) == 51 and samples[-1].kind == "delete" and samples[-1].key == "lab/test/raw"
    raw = [s for s in samples[:-1] if s.key == "lab/test/raw"]
    assert [json.loads(s.attachment or b"") for s in raw] == [{"i": i} for i in range(1, 50, 2)]
    assert [s.payload for s in raw] == [bytes([i]) * 100 for i in range(1, 50, 2)]
    beats = [s for s in samples if s.key.endswith("beat")]
    assert [s.publish_time_ns for s in beats] == [5 + i for i in range(0, 50, 2)]  # from header.stamp_ns
    assert [s.log_time_ns for s in beats] == [1000 + i for i in range(0, 50, 2)]
    assert all(s.attachment is None and s.schema == "Heartbeat@1" for s in beats)
    info = file_info(str(p))
    assert (info.complete, info.messages, info.attachments) == (True, 51, 25)
    assert info.duration_s == pytest.approx(50e-9)
    with open(p, "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == 76


def test_a_cut_file_keeps_every_flushed_sample_and_recovers(tmp_path: Path) -> None:
    p = tmp_path / "cut.mcap"
    sizes = _write(p, 100, flush_every=10)
    data = p.read_bytes()
    for k, size in enumerate(sizes[:-1]):
        cut = tmp_path / f"cut{k}.mcap"
        cut.write_bytes(data[: size + 7])  # cut 7 bytes into the next chunk record
        info = file_info(str(cut))
        assert not info.complete and "recover" in info.hint
        assert info.messages == 10 * (k + 1)  # exactly the samples flushed before the cut
        fixed = tmp_path / f"fixed{k}.mcap"
        stats = recover(str(cut), str(fixed))
        assert stats.messages == 10 * (k + 1) + 5 * (k + 1)  # payloads + attachments of the odd samples
        assert stats.samples == 10 * (k + 1)
        assert file_info(str(fixed)).complete and file_info(str(fixed)).messages == 10 * (k + 1)
        with open(fixed, "rb") as f:
            seqs = [m.sequence for _, c, m in make_reader(f).iter_messages() if "#" not in c.topic]
        assert seqs == list(range(10 * (k + 1)))
    with pytest.raises(RecorderError, match="exists; pass --force"):
        recover(str(tmp_path / "cut0.mcap"), str(tmp_path / "fixed0.mcap"))
    with pytest.raises(RecorderError, match="overwrite its input"):
        recover(str(p), str(p), force=True)
