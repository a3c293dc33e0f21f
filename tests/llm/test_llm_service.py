"""The llm service in its own process over a real loopback router: generate, validate, reason, bad
payloads, an instruction over the size limit, a backend outside the allow-list, a backend that cannot run
here, and that it keeps serving after each."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator

import pytest

from schemas.llm import (
    GENERATE,
    REASON,
    VALIDATE,
    Add,
    GenerateReply,
    GenerateRequest,
    InventoryItem,
    PlacedObject,
    ReasonRequest,
    Stir,
    Transfer,
    ValidateRequest,
)
from services.llm.service import LlmConfig, LlmCore
from services.runtime import ConfigError, ServiceError
from services.runtime.bus import Bus, RpcError
from services.runtime.config import BusConfig
from tests.conftest import Router, spawn, stop
from tests.conftest import raw_get as query_raw

INV = (InventoryItem(id="beaker_A", kind="beaker", volume_ml=50.0), InventoryItem(id="flask_B", kind="flask"))


@pytest.fixture(scope="module")
def client() -> Iterator[Bus]:
    from services.runtime.local import start_router, wait_alive

    router: Router = start_router()
    # the parser backend keeps the start-up fast; the minilm default is covered in test_llm_backends.py
    svc = spawn("services.llm", router, AUTOCHEM_LLM_BACKEND="parser", AUTOCHEM_LLM_ALLOWED_BACKENDS="parser,hf-lora,openai")
    try:
        with Bus.open(BusConfig(service="executive", endpoint=router.endpoint)) as bus:
            wait_alive(bus, "llm", svc, timeout_s=30)
            yield bus
    finally:
        code = stop(svc)
        stop(router.proc)  # before the check: a service that failed to stop must not leave the router running
    assert code == 0, "llm did not exit cleanly on SIGTERM"


def test_generate_a_good_instruction(client: Bus) -> None:
    rep = client.call(GENERATE, GenerateRequest(
        text="pour 12 mL from beaker_A into flask_B, then stir it at 300 rpm for 20 s", inventory=INV), timeout_s=20)
    assert rep.error is None and rep.backend == "parser" and rep.rounds == 1
    assert rep.protocol.steps == (Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=12.0),
                                  Stir(vessel="flask_B", time_s=20.0, stir_speed_rpm=300.0))
    assert '<Stir vessel="flask_B" time="20 s" stir_speed="300 RPM"/>' in rep.protocol.xdl


def test_generate_an_impossible_instruction_names_step_and_object(client: Bus) -> None:
    rep = client.call(GENERATE, GenerateRequest(text="stir flask_B for 20 s", inventory=INV), timeout_s=20)
    assert rep.protocol is None
    assert (rep.error.code, rep.error.step, rep.error.object_id, rep.error.message) == (
        "infeasible", 1, "flask_B", "step 1 (Stir): cannot stir empty vessel flask_B")
    assert [(i.layer, i.code, i.step) for i in rep.issues] == [("feasibility", "empty_vessel", 1)]
    absent = client.call(GENERATE, GenerateRequest(text="stir tube_C for 20 s", inventory=INV), timeout_s=20)
    assert (absent.error.code, absent.error.object_id) == ("unknown_object", "tube_C")


def test_an_unclear_instruction_gets_a_typed_question_over_the_bus(client: Bus) -> None:
    inv = INV + (InventoryItem(id="flask_C", kind="flask"),)
    rep = client.call(GENERATE, GenerateRequest(text="pour 12 mL from beaker_A into the flask", inventory=inv),
                      timeout_s=20)
    assert rep.protocol is None and rep.clarification is not None and rep.clarification.kind == "ambiguous_object"
    assert [r.steps for r in rep.clarification.candidates] == [
        (Transfer(from_vessel="beaker_A", to_vessel=f, volume_ml=12.0),) for f in ("flask_B", "flask_C")]
    assert rep.clarification.question.endswith(
        "did you mean: Transfer 12 mL from beaker_A to flask_B or Transfer 12 mL from beaker_A to flask_C?")
    missing = client.call(GENERATE, GenerateRequest(text="pour from beaker_A into flask_B", inventory=INV), timeout_s=20)
    assert missing.clarification is not None and (missing.clarification.kind, missing.clarification.field) == (
        "missing_value", "volume_ml")


def raw_get(bus: Bus, key: str, payload: bytes) -> tuple[str, dict]:
    return query_raw(bus, key, payload, timeout_s=10)


@pytest.mark.parametrize(("payload", "code", "field"), [
    (b'{"text": "stir beaker_A for 2 s"}', "validation", "inventory"),
    (b'{"text": 5, "inventory": []}', "validation", "text"),
    (b'{"text": "x", "inventory": [{"id": "beaker_A"}]}', "validation", "inventory[0]"),
    (b'{"text": "x", "inventory": [], "colour": 1}', "validation", "colour"),
    (b'{"text": "x", "inventory": [], "max_rounds": 0}', "invalid_request", "max_rounds"),
    (b'{"text": "x", "inventory": [], "backend": "gpt"}', "not_allowed", "backend"),
    (b'{"text": "x", "inventory": [], "backend": "minilm"}', "not_allowed", "backend"),
    (b"{not json", "decode", None),
])
def test_malformed_payload_gets_a_typed_error_naming_the_field(client: Bus, payload: bytes, code: str,
                                                              field: str | None) -> None:
    kind, body = raw_get(client, client.key(GENERATE), payload)
    assert kind == "err" and body["code"] == code and body["field"] == field and body["service"] == "llm"


def test_a_backend_outside_the_allow_list_is_refused_with_the_allowed_ones(client: Bus) -> None:
    with pytest.raises(RpcError) as e:  # a backend that exists but would load a model
        client.call(GENERATE, GenerateRequest(text="stir beaker_A for 2 s", inventory=INV, backend="smollm2-lora"),
                    timeout_s=10)
    assert (e.value.error.code, e.value.error.field) == ("not_allowed", "backend")
    assert e.value.error.message == ("backend 'smollm2-lora' is not allowed here; allowed: hf-lora, openai, parser "
                                     "(AUTOCHEM_LLM_ALLOWED_BACKENDS)")


def test_an_instruction_over_the_limit_is_refused_at_once(client: Bus) -> None:
    # 230 KB, under the bus's request limit: the parser would spend a quarter of a minute on it; the
    # service refuses it unread, naming the field
    with pytest.raises(RpcError) as e:
        client.call(GENERATE, GenerateRequest(text="stir beaker_A for 2 s, " * 10_000, inventory=INV), timeout_s=10)
    assert (e.value.error.code, e.value.error.field) == ("too_large", "text")
    assert "230000 bytes" in e.value.error.message and "4096" in e.value.error.message
    # 1 MB: the bus runtime refuses the request before it is decoded at all
    with pytest.raises(RpcError) as e:
        client.call(GENERATE, GenerateRequest(text="stir beaker_A for 2 s, " * 46_000, inventory=INV), timeout_s=10)
    assert e.value.error.code == "too_large"
    # bytes, not characters: 2,048 two-byte characters fit, one more does not
    kind, body = raw_get(client, client.key(GENERATE), json.dumps({"text": "é" * 2049, "inventory": []}).encode())
    assert kind == "err" and body["code"] == "too_large"
    rep = client.call(GENERATE, GenerateRequest(text="stir beaker_A for 2 s" + " " * 4075, inventory=INV), timeout_s=20)
    assert rep.protocol is not None and rep.protocol.steps == (Stir(vessel="beaker_A", time_s=2.0),)


def test_untyped_json_from_a_foreign_client_is_served(client: Bus) -> None:
    kind, body = raw_get(client, client.key(GENERATE), json.dumps(
        {"text": "add 5 mL of water to flask_B", "inventory": [{"id": "flask_B", "kind": "flask"}]}).encode())
    assert kind == "ok" and body["protocol"]["steps"] == [
        {"op": "Add", "vessel": "flask_B", "reagent": "water", "volume_ml": 5.0}]


def test_unavailable_backend_is_a_typed_error_and_the_service_keeps_serving(client: Bus) -> None:
    with pytest.raises(RpcError) as e:  # hf-lora with no model configured
        client.call(GENERATE, GenerateRequest(text="stir beaker_A for 2 s", inventory=INV, backend="hf-lora"),
                    timeout_s=30)
    assert e.value.error.code == "unavailable" and "AUTOCHEM_LLM_HF_MODEL" in e.value.error.message
    with pytest.raises(RpcError) as e2:  # openai with no URL configured
        client.call(GENERATE, GenerateRequest(text="stir beaker_A for 2 s", inventory=INV, backend="openai"),
                    timeout_s=30)
    assert e2.value.error.code == "unavailable" and "AUTOCHEM_LLM_OPENAI_URL" in e2.value.error.message
    rep = client.call(GENERATE, GenerateRequest(text="stir beaker_A for 2 s", inventory=INV), timeout_s=20)
    assert rep.protocol.steps == (Stir(vessel="beaker_A", time_s=2.0),)


def test_validate(client: Bus) -> None:
    good = ('<XDL><Synthesis><Hardware><Component id="beaker_A" type="beaker"/></Hardware><Reagents/><Procedure>'
            '<Add vessel="beaker_A" reagent="water" volume="5 mL"/></Procedure></Synthesis></XDL>')
    rep = client.call(VALIDATE, ValidateRequest(xdl=good, inventory=INV))
    assert rep.ok and rep.protocol.steps == (Add(vessel="beaker_A", reagent="water", volume_ml=5.0),)
    bad = client.call(VALIDATE, ValidateRequest(xdl=good.replace("<Add", "<Shake").replace("5 mL", "x"), inventory=INV))
    assert not bad.ok and bad.protocol is None and bad.issues[0].code == "unknown_tag" and bad.issues[0].step == 1
    empty = client.call(VALIDATE, ValidateRequest(
        xdl=good.replace('<Add vessel="beaker_A" reagent="water" volume="5 mL"/>',
                         '<Stir vessel="flask_B" time="5 s"/>'), inventory=INV))
    assert not empty.ok and empty.protocol is not None
    assert empty.issues[0].message == "step 1 (Stir): cannot stir empty vessel flask_B"


def test_reason(client: Bus) -> None:
    objs = (PlacedObject(id="beaker_A", kind="beaker", cell="G2"), PlacedObject(id="flask_B", kind="flask", cell="G6"))
    rep = client.call(REASON, ReasonRequest(current=Transfer(from_vessel="beaker_A", to_vessel="flask_B",
                                                             volume_ml=5.0), objects=objs))
    assert rep.main_tool == "two_finger"
    with pytest.raises(RpcError) as e:
        client.call(REASON, ReasonRequest(current=Stir(vessel="tube_C", time_s=5.0), objects=objs))
    assert (e.value.error.code, e.value.error.object_id) == ("unknown_object", "tube_C")
    assert e.value.error.message == "tube_C is not in the obstacle layout"


def test_config_from_env() -> None:
    assert LlmConfig.from_env({}).backend == "minilm"
    cfg = LlmConfig.from_env({"AUTOCHEM_LLM_BACKEND": "openai", "AUTOCHEM_LLM_OPENAI_URL": "http://127.0.0.1:1/v1",
                              "AUTOCHEM_LLM_MAX_ROUNDS": "5"})
    assert (cfg.backend, cfg.max_rounds, cfg.settings.openai_url) == ("openai", 5, "http://127.0.0.1:1/v1")
    assert LlmConfig.from_env({"AUTOCHEM_LLM_TAGGER_MODEL": "/m"}).settings.tagger_model == "/m"
    with pytest.raises(ConfigError, match="AUTOCHEM_LLM_BACKEND='gpt' is not a backend; choices: hf-lora, minilm, "
                                          r"minilm\+smollm2, minilm\+tagger, openai, parser, smollm2-lora, tagger, "
                                          r"tagger\+parser"):
        LlmConfig.from_env({"AUTOCHEM_LLM_BACKEND": "gpt"})
    with pytest.raises(ConfigError, match="AUTOCHEM_LLM_MAX_ROUNDS='x' is not an integer"):
        LlmConfig.from_env({"AUTOCHEM_LLM_MAX_ROUNDS": "x"})
    assert (LlmConfig.from_env({}).max_instruction_bytes, LlmConfig.from_env({}).allowed) == (4096, ("minilm", "parser"))
    cfg = LlmConfig.from_env({"AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES": "100", "AUTOCHEM_LLM_BACKEND": "parser",
                              "AUTOCHEM_LLM_ALLOWED_BACKENDS": " parser , openai,parser"})
    assert (cfg.max_instruction_bytes, cfg.allowed) == (100, ("openai", "parser"))
    with pytest.raises(ConfigError, match="AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES must be >= 1, got 0"):
        LlmConfig.from_env({"AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES": "0"})
    with pytest.raises(ConfigError, match="AUTOCHEM_LLM_ALLOWED_BACKENDS names gpt, not backends"):
        LlmConfig.from_env({"AUTOCHEM_LLM_ALLOWED_BACKENDS": "minilm,gpt"})
    with pytest.raises(ConfigError, match="must include the default backend minilm"):
        LlmConfig.from_env({"AUTOCHEM_LLM_ALLOWED_BACKENDS": "parser"})


def test_the_core_refuses_a_long_instruction_before_any_backend_reads_it() -> None:
    core = LlmCore(LlmConfig(backend="parser", max_instruction_bytes=64))
    gen, _ = core.generator("parser")

    def read(*_: object, **__: object) -> GenerateReply:
        raise AssertionError("the generator was given a text over the limit")

    gen.generate = read  # type: ignore[method-assign]
    with pytest.raises(ServiceError) as e:
        core.generate(GenerateRequest(text="x" * 65, inventory=INV))
    assert (e.value.error.code, e.value.error.field, e.value.error.service) == ("too_large", "text", "llm")
    with pytest.raises(AssertionError, match="over the limit"):  # 64 bytes reach the generator
        core.generate(GenerateRequest(text="x" * 64, inventory=INV))


def test_the_core_refuses_a_backend_it_does_not_allow() -> None:
    core = LlmCore(LlmConfig(backend="parser"))
    with pytest.raises(ServiceError) as e:
        core.generate(GenerateRequest(text="stir beaker_A for 2 s", inventory=INV, backend="minilm+smollm2"))
    assert e.value.error.code == "not_allowed" and "allowed: parser" in e.value.error.message
    assert "minilm+smollm2" not in core._gens  # nothing was built for it


def test_bad_config_exits_2(router: Router) -> None:
    p = spawn("services.llm", router, AUTOCHEM_LLM_BACKEND="gpt")
    try:
        rc = p.wait(30)
    except subprocess.TimeoutExpired:
        stop(p)
        raise
    out = p.stdout.read().decode() if p.stdout else ""
    assert rc == 2 and "AUTOCHEM_LLM_BACKEND='gpt' is not a backend" in out


def test_a_request_gets_at_most_the_configured_rounds(monkeypatch: pytest.MonkeyPatch) -> None:
    core = LlmCore(LlmConfig(backend="parser", max_rounds=2))
    gen, _ = core.generator("parser")
    asked: list[int] = []

    def generate(text: str, inventory: object, max_rounds: int, request_id: str = "") -> GenerateReply:
        asked.append(max_rounds)
        return GenerateReply(protocol=None, backend="parser", rounds=1)

    monkeypatch.setattr(gen, "generate", generate)
    core.generate(GenerateRequest(text="stir beaker_B for 20 s", inventory=(), max_rounds=9))
    core.generate(GenerateRequest(text="stir beaker_B for 20 s", inventory=(), max_rounds=1))
    assert asked == [2, 1]
