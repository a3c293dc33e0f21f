"""The JSON intermediate form every LLM backend is constrained to, its per-request JSON schema, the prompt,
and the decoding of a model's answer back into ``schemas.llm.Step``.

The form is ``{"steps": [Step, ...]}`` with the tagged ``Step`` union of schemas/llm.py (tag ``op``). The
schema is built per request: object fields are enums of the inventory's ids (and, for Move's place, the
grid cells and stations), so a model held to it names only objects that exist. Numbers are plain JSON
numbers in the units of the field names (mL, s, °C, RPM): the model never writes coordinates.

    schema = steps_schema(inventory)
    steps = decode_steps('{"steps": [{"op": "Stir", "vessel": "beaker_A", "time_s": 20}]}')
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import msgspec

from models import CELLS
from schemas.llm import STATIONS, InventoryItem, Step, ValidationIssue
from services.llm.backend import GenerationError
from services.llm.xdl import parse, render

MAX_STEPS = 8


class _Form(msgspec.Struct, forbid_unknown_fields=True):
    steps: list[Step]


_DECODER = msgspec.json.Decoder(_Form)


def steps_schema(inventory: Sequence[InventoryItem]) -> dict[str, Any]:
    """The JSON schema of the form for this inventory (draft 2020-12 subset that vLLM, llama.cpp's
    json-schema-to-grammar and Ollama accept: objects, enums, const, anyOf, numbers, strings)."""
    ids = sorted({it.id for it in inventory})
    vessel: dict[str, Any] = {"type": "string", "enum": ids} if ids else {"type": "string"}
    num = {"type": "number"}
    text = {"type": "string", "minLength": 1, "maxLength": 40}

    def op(name: str, props: dict[str, Any], required: list[str]) -> dict[str, Any]:
        return {"type": "object", "properties": {"op": {"const": name}, **props},
                "required": ["op", *required], "additionalProperties": False}

    items = [
        op("Add", {"vessel": vessel, "reagent": text, "volume_ml": num}, ["vessel", "reagent", "volume_ml"]),
        op("Transfer", {"from_vessel": vessel, "to_vessel": vessel, "volume_ml": num},
           ["from_vessel", "to_vessel", "volume_ml"]),
        op("Stir", {"vessel": vessel, "time_s": num, "stir_speed_rpm": num}, ["vessel", "time_s"]),
        op("HeatChill", {"vessel": vessel, "temp_c": num, "time_s": num}, ["vessel", "temp_c", "time_s"]),
        op("CleanVessel", {"vessel": vessel, "solvent": text}, ["vessel"]),
        op("Move", {"object": vessel, "place": {"type": "string", "enum": [*CELLS, *STATIONS]}}, ["object", "place"]),
    ]
    return {"type": "object", "properties": {"steps": {"type": "array", "minItems": 1, "maxItems": MAX_STEPS,
                                                       "items": {"anyOf": items}}},
            "required": ["steps"], "additionalProperties": False}


SYSTEM = (
    "You turn one chemistry lab instruction into a protocol. Answer with JSON only: "
    '{"steps": [...]}, one object per step, in the order the steps must run. Each step has "op", one of '
    "Add(vessel, reagent, volume_ml), Transfer(from_vessel, to_vessel, volume_ml), "
    "Stir(vessel, time_s, stir_speed_rpm optional, default 250), HeatChill(vessel, temp_c, time_s), "
    "CleanVessel(vessel, solvent optional), Move(object, place: G1..G12, stirrer or scale). "
    "Volumes in mL, times in seconds, temperatures in degrees Celsius. Use only the object ids listed."
)


def prompt(text: str, inventory: Sequence[InventoryItem], feedback: Sequence[ValidationIssue] = ()) -> str:
    """The user message: the inventory, the instruction, and the validator's refusal of the last answer."""
    inv = ", ".join(f"{it.id} ({it.kind}, {it.volume_ml:g} mL)" for it in inventory) or "nothing"
    out = f"Objects: {inv}\nInstruction: {text}"
    if feedback:
        out += "\nYour previous answer was refused: " + "; ".join(i.message for i in feedback) + ". Correct it."
    return out


def decode_steps(answer: str | bytes) -> list[Step]:
    """The steps of a model's JSON answer, canonicalised (rendered to XDL and parsed back, so numbers and
    defaults are those the XDL would carry). Raises GenerationError (code ``validation``) naming what is
    wrong with the answer."""
    try:
        form = _DECODER.decode(answer)
    except msgspec.ValidationError as exc:
        raise GenerationError("validation", f"the model's answer is not the JSON form: {exc}") from None
    except msgspec.DecodeError as exc:
        raise GenerationError("validation", f"the model's answer is not JSON: {exc}") from None
    if not form.steps:
        raise GenerationError("validation", "the model's answer has no steps")
    steps, issues = parse(render(form.steps))
    if issues:
        raise GenerationError("validation", "the model's answer does not render to valid XDL: "
                              + "; ".join(i.message for i in issues), step=issues[0].step)
    return steps


def encode_steps(steps: Sequence[Step]) -> str:
    """The form's JSON text for ``steps`` (what a fine-tuned model is taught to write): compact, ``op``
    first, keys in field order, None left out (Stir always carries its stir_speed_rpm)."""
    rows = [{k: v for k, v in msgspec.to_builtins(s).items() if v is not None} for s in steps]
    return json.dumps({"steps": rows}, separators=(",", ":"))
