"""The contract: every message type follows the rules, every key is unique, every schema exports."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import msgspec
import pytest

from schemas.base import Message
from schemas.jsonschema import root_object_schema, schema_bytes
from schemas.keys import SERVICES, Route
from schemas.table import ROUTES, TABLE, message_types, route_for


@pytest.mark.parametrize("tp", message_types(), ids=lambda t: t.schema_name())
def test_every_message_is_frozen_keyword_only_and_strict(tp: type[Message]) -> None:
    cfg = tp.__struct_config__
    assert cfg.frozen and cfg.forbid_unknown_fields, tp.__name__
    if tp.__struct_fields__:
        with pytest.raises(TypeError, match="positional"):
            tp(*([None] * len(tp.__struct_fields__)))  # keyword-only: no positional construction
    assert isinstance(tp.VERSION, int) and tp.VERSION >= 1


@pytest.mark.parametrize("tp", message_types(), ids=lambda t: t.schema_name())
def test_every_schema_has_an_object_root_and_no_dangling_refs(tp: type[Message]) -> None:
    s = root_object_schema(tp)
    # Foxglove's published schemas name themselves by title (foxglove.SceneUpdate), not by $id
    assert s["type"] == "object" and s.get("$id", s.get("title")) == tp.schema_name()
    text = json.dumps(s)
    for ref in {p.split('"')[0] for p in text.split('"$ref": "#/$defs/')[1:]}:
        assert ref in s.get("$defs", {}), f"{tp.__name__}: $ref to missing {ref}"
    assert json.loads(schema_bytes(tp)) == json.loads(json.dumps(s))


def test_keys_are_unique_and_follow_the_layout() -> None:
    assert len(TABLE) == len(ROUTES)
    for r in ROUTES:
        svc, kind, name = r.rel.split("/")
        assert svc in SERVICES and kind in ("state", "event", "rpc", "cmd") and name
        assert route_for(r.rel) is r
    with pytest.raises(KeyError, match="no route for key 'sim/state/nope'"):
        route_for("sim/state/nope")


def test_route_rules_are_enforced() -> None:
    from schemas.base import Ping, Pong

    with pytest.raises(ValueError, match="unknown service 'lab'"):
        Route("lab", "state", "x", Ping)
    with pytest.raises(ValueError, match="rpc routes need a reply type"):
        Route("sim", "rpc", "x", Ping)
    with pytest.raises(ValueError, match="must not have one"):
        Route("sim", "state", "x", Ping, Pong)


def test_schema_cli_prints_the_table_and_exports(tmp_path: pathlib.Path) -> None:
    out = subprocess.run([sys.executable, "-m", "schemas"], capture_output=True, text=True, check=True)
    assert "heartbeat/rpc/echo" in out.stdout and "EchoRequest@1" in out.stdout
    subprocess.run([sys.executable, "-m", "schemas", "export", str(tmp_path)], check=True, capture_output=True)
    files = sorted(p.name for p in tmp_path.glob("*.json"))
    assert files == sorted(f"{t.schema_name()}.json" for t in message_types())


def test_decoding_is_strict_about_unknown_fields() -> None:
    from schemas.base import EchoRequest

    with pytest.raises(msgspec.ValidationError, match="unknown field `x`"):
        msgspec.json.decode(b'{"text":"a","x":1}', type=EchoRequest)
