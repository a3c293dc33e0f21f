"""The ``openai`` backend against a local fake OpenAI-compatible server (127.0.0.1, a free port, bounded):
the request it sends (schema with the inventory's ids as enums), canned answers, repair rounds, and the
typed errors for a malformed reply, an HTTP error, a slow server and a refused connection."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest

from schemas.llm import InventoryItem, Move, Stir
from services.llm.backend import BackendUnavailable, GenerationError
from services.llm.generator import BackendSettings, Generator, GeneratorConfig, make_backend
from services.llm.jsonform import decode_steps, steps_schema
from services.llm.openai_backend import OpenAIBackend
from services.runtime.local import free_port

INV = (InventoryItem(id="beaker_A", kind="beaker", volume_ml=20.0), InventoryItem(id="flask_B", kind="flask"))


class Fake:
    """Canned replies, served in order (status, body bytes, delay s); every request body is kept."""

    def __init__(self) -> None:
        self.replies: list[tuple[int, bytes, float]] = []
        self.requests: list[dict[str, Any]] = []
        self.paths: list[str] = []


def chat(content: str) -> bytes:
    return json.dumps({"id": "x", "object": "chat.completion",
                       "choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]}).encode()


@pytest.fixture
def fake() -> Iterator[tuple[Fake, str]]:
    state = Fake()

    class H(BaseHTTPRequestHandler):
        def do_POST(self) -> None:  # noqa: N802 (http.server's name)
            n = int(self.headers.get("Content-Length", "0"))
            state.requests.append(json.loads(self.rfile.read(n)))
            state.paths.append(self.path)
            status, body, delay = state.replies.pop(0) if state.replies else (500, b"no canned reply", 0.0)
            time.sleep(delay)
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    srv = ThreadingHTTPServer(("127.0.0.1", free_port()), H)
    srv.timeout = 5
    t = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    t.start()
    try:
        yield state, f"http://127.0.0.1:{srv.server_address[1]}/v1"
    finally:
        srv.shutdown()
        srv.server_close()
        t.join(5)


def test_request_carries_a_schema_with_the_inventory_ids(fake: tuple[Fake, str]) -> None:
    state, url = fake
    state.replies.append((200, chat('{"steps": [{"op": "Stir", "vessel": "beaker_A", "time_s": 20}]}'), 0.0))
    b = OpenAIBackend(url, "smollm2", api_key="k")
    assert b.generate("stir beaker_A for 20 s", INV) == [Stir(vessel="beaker_A", time_s=20.0)]
    req = state.requests[0]
    assert state.paths == ["/v1/chat/completions"] and req["model"] == "smollm2" and req["temperature"] == 0
    schema = req["response_format"]["json_schema"]["schema"]
    assert req["response_format"]["type"] == "json_schema" and schema == steps_schema(INV)
    items = schema["properties"]["steps"]["items"]["anyOf"]
    stir = next(i for i in items if i["properties"]["op"] == {"const": "Stir"})
    assert stir["properties"]["vessel"]["enum"] == ["beaker_A", "flask_B"]
    move = next(i for i in items if i["properties"]["op"] == {"const": "Move"})
    assert move["properties"]["place"]["enum"][:2] == ["G1", "G2"] and "scale" in move["properties"]["place"]["enum"]
    assert "Instruction: stir beaker_A for 20 s" in req["messages"][1]["content"]


def test_validator_refusal_goes_back_to_the_model(fake: tuple[Fake, str]) -> None:
    state, url = fake
    state.replies += [(200, chat('{"steps": [{"op": "Stir", "vessel": "flask_B", "time_s": 5}]}'), 0.0),
                      (200, chat('{"steps": [{"op": "Move", "object": "flask_B", "place": "G4"}]}'), 0.0)]
    gen = Generator(GeneratorConfig(backend="openai", settings=BackendSettings(openai_url=url, openai_model="m")))
    rep = gen.generate("put flask_B somewhere", INV)
    assert rep.rounds == 2 and rep.protocol is not None and rep.protocol.steps == (Move(object="flask_B", place="G4"),)
    assert "Your previous answer was refused: step 1 (Stir): cannot stir empty vessel flask_B" in \
        state.requests[1]["messages"][1]["content"]


@pytest.mark.parametrize(("status", "body", "code", "needle"), [
    (200, b"<html>oops</html>", "validation", "did not answer JSON"),
    (200, json.dumps({"choices": []}).encode(), "validation", "answered no choices[0].message.content"),
    (200, chat("the beaker should be stirred"), "validation", "the model's answer is not JSON"),
    (200, chat('{"steps": [{"op": "Shake", "vessel": "beaker_A"}]}'), "validation", "not the JSON form"),
    (200, chat('{"steps": [{"op": "Stir", "vessel": "beaker_A"}]}'), "validation",
     "missing required field `time_s`"),
    (503, b'{"error": "model loading"}', "unavailable", "answered HTTP 503: {\"error\": \"model loading\"}"),
])
def test_malformed_or_failed_replies_are_typed_errors(fake: tuple[Fake, str], status: int, body: bytes, code: str,
                                                      needle: str) -> None:
    state, url = fake
    state.replies.append((status, body, 0.0))
    gen = Generator(GeneratorConfig(backend="openai", settings=BackendSettings(openai_url=url, openai_model="m")))
    rep = gen.generate("stir beaker_A for 20 s", INV)
    assert rep.protocol is None and rep.error is not None
    assert rep.error.code == code and needle in rep.error.message, rep.error


def test_slow_server_times_out(fake: tuple[Fake, str]) -> None:
    state, url = fake
    state.replies.append((200, chat('{"steps": []}'), 1.5))
    t0 = time.monotonic()
    with pytest.raises(GenerationError) as e:
        OpenAIBackend(url, "m", timeout_s=0.3).generate("stir beaker_A for 2 s", INV)
    assert e.value.code == "timeout" and time.monotonic() - t0 < 1.4


def test_refused_connection_is_unavailable() -> None:
    url = f"http://127.0.0.1:{free_port()}/v1"  # nothing listens there
    gen = Generator(GeneratorConfig(backend="openai", settings=BackendSettings(openai_url=url, openai_model="m",
                                                                                openai_timeout_s=2)))
    rep = gen.generate("stir beaker_A for 2 s", INV)
    assert rep.error is not None and rep.error.code == "unavailable"
    assert rep.error.message.startswith(f"cannot reach {url}/chat/completions:") and "refused" in rep.error.message


def test_missing_settings_name_the_variable() -> None:
    with pytest.raises(BackendUnavailable, match="set AUTOCHEM_LLM_OPENAI_URL"):
        make_backend("openai")
    with pytest.raises(BackendUnavailable, match="set AUTOCHEM_LLM_OPENAI_MODEL"):
        make_backend("openai", BackendSettings(openai_url="http://127.0.0.1:1/v1"))


def test_decode_canonicalises_numbers_and_defaults() -> None:
    steps = decode_steps('{"steps": [{"op": "Stir", "vessel": "beaker_A", "time_s": 20, "stir_speed_rpm": 250}]}')
    assert steps == [Stir(vessel="beaker_A", time_s=20.0)]
    with pytest.raises(GenerationError, match="no steps"):
        decode_steps('{"steps": []}')
