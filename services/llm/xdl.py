"""The XDL dialect: parse XDL text into typed steps (the syntax layer) and render steps to canonical XDL.

The document is ``<XDL><Synthesis><Hardware/><Reagents/><Procedure/></Synthesis></XDL>``; the
Procedure holds the six operators of ``schemas.llm.OPERATORS``. ``Move`` is this platform's
extension to standard XDL (as ORGANA added tags of its own): it carries an object to a grid cell
G1..G12 or to a named station. Tags and attribute names are case-sensitive.

    steps, issues = parse(text)      # issues: the syntax layer's ValidationIssues, [] when well-formed
    text = render(steps, inventory)  # deterministic: equal steps give byte-equal text
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from models import CELLS
from schemas.llm import (
    DEFAULT_STIR_SPEED_RPM,
    OPERATORS,
    STATIONS,
    Add,
    CleanVessel,
    HeatChill,
    InventoryItem,
    IssueCode,
    Move,
    Step,
    Stir,
    Transfer,
    ValidationIssue,
)
from services.llm.units import QuantityKind, format_quantity, parse_quantity

AttrKind = Literal["id", "text", "place", "volume", "time", "speed", "temp"]


@dataclass(frozen=True)
class AttrSpec:
    """One XDL attribute: its XDL name, the Step field it fills, what it holds, whether it is required."""

    xdl: str
    field: str
    kind: AttrKind
    required: bool = True


# The dialect, one row per operator, attributes in canonical order.
SPEC: dict[str, tuple[AttrSpec, ...]] = {
    "Add": (AttrSpec("vessel", "vessel", "id"), AttrSpec("reagent", "reagent", "text"),
            AttrSpec("volume", "volume_ml", "volume")),
    "Transfer": (AttrSpec("from_vessel", "from_vessel", "id"), AttrSpec("to_vessel", "to_vessel", "id"),
                 AttrSpec("volume", "volume_ml", "volume")),
    "Stir": (AttrSpec("vessel", "vessel", "id"), AttrSpec("time", "time_s", "time"),
             AttrSpec("stir_speed", "stir_speed_rpm", "speed", required=False)),
    "HeatChill": (AttrSpec("vessel", "vessel", "id"), AttrSpec("temp", "temp_c", "temp"),
                  AttrSpec("time", "time_s", "time")),
    "CleanVessel": (AttrSpec("vessel", "vessel", "id"), AttrSpec("solvent", "solvent", "text", required=False)),
    "Move": (AttrSpec("object", "object", "id"), AttrSpec("place", "place", "place")),
}
STEP_TYPES: dict[str, Callable[..., Step]] = {
    "Add": Add, "Transfer": Transfer, "Stir": Stir, "HeatChill": HeatChill, "CleanVessel": CleanVessel, "Move": Move,
}
_QKIND: dict[AttrKind, QuantityKind] = {"volume": "volume", "time": "time", "speed": "speed", "temp": "temp"}
PLACES: tuple[str, ...] = CELLS + STATIONS
_DOC_TAGS = ("XDL", "Synthesis", "Hardware", "Reagents", "Procedure", "Component", "Reagent")


def op_name(step: Step) -> str:
    """The XDL operator of a step: Stir(...) -> "Stir"."""
    return type(step).__name__


def object_refs(step: Step) -> list[tuple[str, str]]:
    """The (attribute, object id) pairs a step refers to, in canonical attribute order."""
    return [(a.xdl, getattr(step, a.field)) for a in SPEC[op_name(step)] if a.kind == "id"]


def _issue(code: IssueCode, step: int, message: str, operator: str | None = None, attribute: str | None = None,
           object_id: str | None = None) -> ValidationIssue:
    where = "document" if step == 0 else f"step {step} ({operator})"
    return ValidationIssue(layer="syntax", code=code, step=step, operator=operator, attribute=attribute,
                           object_id=object_id, message=f"{where}: {message}")


def _parse_step(el: ET.Element, index: int, issues: list[ValidationIssue]) -> Step | None:
    tag = el.tag
    if tag not in SPEC:
        hint = next((o for o in OPERATORS if o.lower() == tag.lower()), None)
        extra = f" (tags are case-sensitive: did you mean <{hint}>?)" if hint else ""
        issues.append(_issue("unknown_tag", index, f"unknown operator <{tag}>; permitted operators are "
                             f"{', '.join(OPERATORS)}{extra}", operator=tag))
        return None
    spec = SPEC[tag]
    names = [a.xdl for a in spec]
    n_before = len(issues)
    for name in el.attrib:
        if name not in names:
            issues.append(_issue("unknown_attribute", index, f"unknown attribute {name}; {tag} takes "
                                 f"{', '.join(names)}", operator=tag, attribute=name))
    values: dict[str, object] = {}
    for a in spec:
        raw = el.attrib.get(a.xdl)
        if raw is None:
            if a.required:
                issues.append(_issue("missing_attribute", index, f"missing required attribute {a.xdl}",
                                     operator=tag, attribute=a.xdl))
            continue
        if a.kind in _QKIND:
            try:
                values[a.field] = parse_quantity(raw, _QKIND[a.kind])
            except ValueError as e:
                issues.append(_issue("bad_value", index, f"attribute {a.xdl}: {e}", operator=tag, attribute=a.xdl))
        elif a.kind == "place":
            if raw not in PLACES:
                issues.append(_issue("bad_value", index, f"attribute place: {raw!r} is neither a grid cell "
                                     f"G1..G12 nor a station ({', '.join(STATIONS)})", operator=tag,
                                     attribute="place", object_id=raw))
            values[a.field] = raw
        else:
            if raw.strip() == "":
                issues.append(_issue("bad_value", index, f"attribute {a.xdl} is empty", operator=tag,
                                     attribute=a.xdl))
            values[a.field] = raw.strip()
    if len(issues) > n_before:
        return None
    return STEP_TYPES[tag](**values)


def parse(text: str) -> tuple[list[Step], list[ValidationIssue]]:
    """Parse XDL text. Returns the steps and the syntax layer's issues (steps are complete only when
    there are no issues). Never raises on bad input: every problem becomes a ValidationIssue."""
    issues: list[ValidationIssue] = []
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        return [], [_issue("malformed_xml", 0, f"malformed XML: {e}")]
    if root.tag != "XDL":
        return [], [_issue("unknown_tag", 0, f"root element must be <XDL>, got <{root.tag}>")]
    synth = root.findall("Synthesis")
    for child in root:
        if child.tag != "Synthesis":
            issues.append(_issue("unknown_tag", 0, f"unknown element <{child.tag}> in <XDL>; expected <Synthesis>"))
    if len(synth) != 1:
        issues.append(_issue("malformed_xml", 0,
                             f"<XDL> must hold exactly one <Synthesis>, found {len(synth)}"))
        return [], issues
    procs = synth[0].findall("Procedure")
    for child in synth[0]:
        if child.tag not in ("Hardware", "Reagents", "Procedure"):
            issues.append(_issue("unknown_tag", 0, f"unknown element <{child.tag}> in <Synthesis>; expected "
                                 "<Hardware>, <Reagents>, <Procedure>"))
    for section, item, attrs in (("Hardware", "Component", ("id", "type")), ("Reagents", "Reagent", ("name",))):
        for sec in synth[0].findall(section):
            for child in sec:
                if child.tag != item:
                    issues.append(_issue("unknown_tag", 0, f"unknown element <{child.tag}> in <{section}>; "
                                         f"expected <{item}>"))
                    continue
                for name in child.attrib:
                    if name not in attrs:
                        issues.append(_issue("unknown_attribute", 0, f"unknown attribute {name} of <{item}>; "
                                             f"it takes {', '.join(attrs)}", attribute=name))
                if attrs[0] not in child.attrib:
                    issues.append(_issue("missing_attribute", 0, f"<{item}> is missing attribute {attrs[0]}",
                                         attribute=attrs[0]))
    if len(procs) != 1:
        issues.append(_issue("malformed_xml", 0,
                             f"<Synthesis> must hold exactly one <Procedure>, found {len(procs)}"))
        return [], issues
    steps: list[Step] = []
    for i, el in enumerate(procs[0], start=1):
        step = _parse_step(el, i, issues)
        if step is not None:
            steps.append(step)
    if not list(procs[0]):
        issues.append(_issue("malformed_xml", 0, "<Procedure> holds no steps"))
    return steps, issues


def hardware_ids(text: str) -> list[str]:
    """The ids listed in <Hardware> (for the existence layer); [] when the text does not parse."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return []
    return [c.attrib["id"] for c in root.iterfind("./Synthesis/Hardware/Component") if "id" in c.attrib]


def _attr_text(step: Step, a: AttrSpec) -> str | None:
    value = getattr(step, a.field)
    if value is None:
        return None
    if a.kind in _QKIND:
        return format_quantity(float(value), _QKIND[a.kind])
    return str(value)


def _esc(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace('"', "&quot;")


def render(steps: Sequence[Step], inventory: Iterable[InventoryItem] = (), indent: str = "  ") -> str:
    """Canonical XDL for ``steps``: Hardware lists the objects the steps name (in first-use order, kind
    from the inventory, else from the id ``<kind>_<X>``), Reagents the reagents and solvents named.
    Stir's stir_speed is always written (the default made explicit)."""
    kinds = {it.id: it.kind for it in inventory}
    objects: list[str] = []
    reagents: list[str] = []
    for s in steps:
        for _, oid in object_refs(s):
            if oid not in objects and oid not in STATIONS:
                objects.append(oid)
        for name in (getattr(s, "reagent", None), getattr(s, "solvent", None)):
            if name is not None and name not in reagents:
                reagents.append(name)
    lines = ["<XDL>", f"{indent}<Synthesis>", f"{indent * 2}<Hardware>"]
    for oid in objects:
        kind = kinds.get(oid, oid.rsplit("_", 1)[0])
        lines.append(f'{indent * 3}<Component id="{_esc(oid)}" type="{_esc(kind)}"/>')
    lines += [f"{indent * 2}</Hardware>", f"{indent * 2}<Reagents>"]
    lines += [f'{indent * 3}<Reagent name="{_esc(r)}"/>' for r in reagents]
    lines += [f"{indent * 2}</Reagents>", f"{indent * 2}<Procedure>"]
    for s in steps:
        op = op_name(s)
        attrs = []
        for a in SPEC[op]:
            t = _attr_text(s, a)
            if t is None and a.field == "stir_speed_rpm":
                t = format_quantity(DEFAULT_STIR_SPEED_RPM, "speed")
            if t is not None:
                attrs.append(f'{a.xdl}="{_esc(t)}"')
        lines.append(f"{indent * 3}<{op} {' '.join(attrs)}/>")
    lines += [f"{indent * 2}</Procedure>", f"{indent}</Synthesis>", "</XDL>"]
    return "\n".join(lines) + "\n"
