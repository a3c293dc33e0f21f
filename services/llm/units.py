"""Quantities with units, as XDL attributes write them: parse the usual variants, format the canonical one.

Canonical forms (what the generator writes): ``10 mL``, ``30 s``, ``300 RPM``, ``60 °C``: a number, a
space and the unit. Times are always written in seconds so that two equal protocols render the same.

    parse_quantity("0.5 min", "time")   # -> 30.0 (s)
    format_quantity(30.0, "time")       # -> "30 s"
"""

from __future__ import annotations

import re
from typing import Literal

QuantityKind = Literal["volume", "time", "speed", "temp"]

# Lower-cased unit spelling -> (scale, offset): canonical = value * scale + offset.
_UNITS: dict[QuantityKind, dict[str, tuple[float, float]]] = {
    "volume": {
        **dict.fromkeys(["ml", "mls", "milliliter", "milliliters", "millilitre", "millilitres", "cc", "cm3", "cm³"],
                        (1.0, 0.0)),
        **dict.fromkeys(["l", "liter", "liters", "litre", "litres"], (1000.0, 0.0)),
        **dict.fromkeys(["ul", "µl", "μl", "microliter", "microliters", "microlitre", "microlitres"], (1e-3, 0.0)),
    },
    "time": {
        **dict.fromkeys(["s", "sec", "secs", "second", "seconds"], (1.0, 0.0)),
        **dict.fromkeys(["min", "mins", "minute", "minutes", "m"], (60.0, 0.0)),
        **dict.fromkeys(["h", "hr", "hrs", "hour", "hours"], (3600.0, 0.0)),
    },
    "speed": {**dict.fromkeys(["rpm", "rev/min", "r/min", "revolutions per minute"], (1.0, 0.0)),
              **dict.fromkeys(["hz", "rps", "rev/s"], (60.0, 0.0))},
    "temp": {
        **dict.fromkeys(
            ["°c", "ºc", "c", "degc", "deg c", "degrees c", "degree c", "celsius", "degrees celsius", "° c"],
            (1.0, 0.0),
        ),
        **dict.fromkeys(["k", "kelvin"], (1.0, -273.15)),
        **dict.fromkeys(["°f", "f", "degf", "fahrenheit", "degrees fahrenheit"], (5.0 / 9.0, -160.0 / 9.0)),
    },
}

UNIT_SPELLINGS: tuple[str, ...] = tuple(u for table in _UNITS.values() for u in table)
"""Every unit spelling ``parse_quantity`` accepts (lower case)."""

CANONICAL_UNIT: dict[QuantityKind, str] = {"volume": "mL", "time": "s", "speed": "RPM", "temp": "°C"}
EXAMPLE: dict[QuantityKind, str] = {"volume": "10 mL", "time": "30 s", "speed": "300 RPM", "temp": "60 °C"}

_QUANTITY = re.compile(r"^\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+))\s*([^\d\s].*?)?\s*$")


def parse_quantity(text: str, kind: QuantityKind) -> float:
    """The value of ``text`` in the canonical unit of ``kind`` (mL, s, RPM, °C).

    A bare number is taken in the canonical unit. Raises ValueError naming the text and the kind.
    """
    m = _QUANTITY.match(text)
    if m is None:
        raise ValueError(f"cannot parse {kind} {text!r}: expected a number and a unit such as {EXAMPLE[kind]!r}")
    value = float(m.group(1))
    unit = (m.group(2) or "").strip().lower()
    unit = re.sub(r"\s+", " ", unit).rstrip(".")
    if unit == "":
        return value
    conv = _UNITS[kind].get(unit)
    if conv is None:
        raise ValueError(
            f"cannot parse {kind} {text!r}: unknown unit {m.group(2)!r}, expected a {kind} such as {EXAMPLE[kind]!r}"
        )
    scale, offset = conv
    return value * scale + offset


def format_number(x: float) -> str:
    """A number with at most 6 decimals and no trailing zeros: 10.0 -> "10", 12.50 -> "12.5"."""
    s = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def format_quantity(value: float, kind: QuantityKind) -> str:
    """The canonical text of a value already in the canonical unit: (30.0, "time") -> "30 s"."""
    return f"{format_number(value)} {CANONICAL_UNIT[kind]}"


def unit_kind(unit: str) -> QuantityKind | None:
    """Which kind of quantity a unit spelling belongs to, or None: "mins" -> "time"."""
    u = unit.strip().lower()
    for kind, table in _UNITS.items():
        if u in table:
            return kind
    return None
