"""Coordination for the structured parser: what clauses joined by "and" or a comma share.

- gapping ("clean beaker_A and flask_B"): the second clause is only an object, so it repeats the first
  step on it (``retarget``);
- "the same speed/temperature/time/volume": the previous step's value (``inherit_same``);
- a shared destination ("add 3 mL of brine and 2 mL of water to flask_B"): a volume with no object, before a
  verbless clause that has a volume and a destination, goes to that destination too (``share_destination``).
"""

from __future__ import annotations

import re

import msgspec

from schemas.llm import Move, Step, Transfer
from services.llm.slots import MENTION, QUANT, Clause
from services.llm.units import unit_kind

_TAIL_DST = re.compile(rf"\b(?:to|into|in)\s+(?:{MENTION.pattern})\s*$")


def share_destination(c: Clause, nxt: Clause) -> None:
    """Append ``nxt``'s final destination ("to flask_B") to ``c`` when ``c`` has a volume and names no object,
    and ``nxt`` has no verb of its own, a volume and ends in a destination."""
    if MENTION.search(c.text) or nxt.verbs:
        return
    if not _volume(c.text) or not _volume(nxt.text):
        return
    tail = _TAIL_DST.search(nxt.text)
    if tail is not None:
        c.text = f"{c.text} {tail.group(0).strip()}"


def _volume(text: str) -> bool:
    return any(unit_kind(m.group("u")) == "volume" for m in QUANT.finditer(text))


_SAME = re.compile(r"\b(?:the same|that same|an identical|the identical)\s+(?P<w>speed|rate|rpm|temperature|temp"
                   r"|time|duration|period|volume|amount)\b")
_SAME_ATTR = {"speed": ("speed", "stir_speed_rpm"), "rate": ("speed", "stir_speed_rpm"), "rpm": ("speed", "stir_speed_rpm"),
              "temperature": ("temp", "temp_c"), "temp": ("temp", "temp_c"), "time": ("time", "time_s"),
              "duration": ("time", "time_s"), "period": ("time", "time_s"), "volume": ("volume", "volume_ml"),
              "amount": ("volume", "volume_ml")}


def inherit_same(c: Clause, prev: Step | None) -> None:
    """Quantities the clause gives as "the same <speed|temperature|time|volume>", from ``prev``'s values."""
    for m in _SAME.finditer(c.text):
        kind, attr = _SAME_ATTR[m.group("w")]
        if prev is not None and kind not in c.quantities and isinstance(getattr(prev, attr, None), float):
            c.quantities[kind] = getattr(prev, attr)


def retarget(prev: Step, obj: str) -> Step:
    """Ellipsis ("clean beaker_A and flask_B"): the previous step again, on another object."""
    match prev:
        case Transfer():
            return msgspec.structs.replace(prev, to_vessel=obj)
        case Move():
            return msgspec.structs.replace(prev, object=obj)
        case _:
            return msgspec.structs.replace(prev, vessel=obj)
