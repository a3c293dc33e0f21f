"""The tagger's sentence form: words, their roles, and the deterministic assembly of roles into ``Step``s.

A sentence is cut into words (``words``); a token classifier (services/llm/tagger.py) gives each word one
label of ``LABELS``, a BIO tag over a span type of ``SPAN_TYPES``. ``assemble`` turns the labelled words into
steps with no model and no guess:

- an operator span (``ADD`` ... ``MOVE``) opens a step; ``REPEAT`` ("repeat for", "do the same with") and a
  clause with an object and other slots but no operator (gapping: "... and 3 mL to flask_B") repeat the
  previous step with the clause's own slots in place of the previous ones; a clause whose slots are those
  of exactly one operator is that operator's step (``by_slots``: "box_A belongs in G2" is a Move, "whisk it
  at 300 RPM for 9 s" a Stir whatever the operator word was read as), never a bare object;
- ``SEP`` spans (connectives, clause punctuation) cut the sentence into clauses; a slot belongs to the
  operator of its clause (the nearest one where a clause has several);
- ``EARLIER`` ("after", "once", "but first") and ``LATER`` ("before") open a clause that happens before /
  after the clause beside it: "stir X after adding Y" is the Add, then the Stir;
- slots: ``VOL``/``TIME``/``TEMP``/``SPEED`` (a number with its unit), ``SRC``/``TGT`` (objects: the source
  of a Transfer, the vessel or object of every operator), ``PLACE`` and ``REAGENT`` (Add's reagent, a
  cleaning's solvent); every value is read from its span (services/llm/grounding.py), and a pronoun or
  "the same flask" is the previous step's focus. A step that lacks a slot its operator needs, has one twice,
  or has one its operator does not take is refused; nothing is filled in except the documented defaults
  (Stir speed ``DEFAULT_STIR_SPEED_RPM``, no solvent for a cleaning).

    ws = words("add 5 mL of water to beaker_A then stir it for 10 s")
    assemble(ws, ["B-ADD", "B-VOL", "I-VOL", "O", "B-REAGENT", "O", "B-TGT", "B-SEP", "B-STIR", "B-TGT",
                  "O", "B-TIME", "I-TIME"], inventory)
    # -> [Add(vessel="beaker_A", reagent="water", volume_ml=5.0), Stir(vessel="beaker_A", time_s=10.0)]
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from schemas.llm import (
    DEFAULT_STIR_SPEED_RPM,
    Add,
    CleanVessel,
    HeatChill,
    InventoryItem,
    Move,
    Operator,
    Step,
    Stir,
    Transfer,
)
from services.llm.backend import GenerationError, MissingValue, NotUnderstood
from services.llm.grounding import object_id, place, quantity, reagent

OPERATOR_SPANS: dict[str, Operator] = {"ADD": "Add", "TRANSFER": "Transfer", "STIR": "Stir", "HEAT": "HeatChill",
                                       "CLEAN": "CleanVessel", "MOVE": "Move"}
SLOT_SPANS = ("VOL", "TIME", "TEMP", "SPEED", "SRC", "TGT", "PLACE", "REAGENT")
MARK_SPANS = ("REPEAT", "SEP", "EARLIER", "LATER")
SPAN_TYPES: tuple[str, ...] = (*OPERATOR_SPANS, *SLOT_SPANS, *MARK_SPANS)
LABELS: tuple[str, ...] = ("O", *(f"{p}-{t}" for t in SPAN_TYPES for p in ("B", "I")))
"""Every label the tagger predicts; the index in this tuple is the classifier's class id."""

_WORD = re.compile(r"\w+(?:[.,]\d+)?(?:[-'/]\w+)*|[^\w\s]")

FIELDS: dict[Operator, dict[str, str]] = {
    "Add": {"TGT": "vessel", "REAGENT": "reagent", "VOL": "volume_ml"},
    "Transfer": {"SRC": "from_vessel", "TGT": "to_vessel", "VOL": "volume_ml"},
    "Stir": {"TGT": "vessel", "TIME": "time_s", "SPEED": "stir_speed_rpm"},
    "HeatChill": {"TGT": "vessel", "TEMP": "temp_c", "TIME": "time_s"},
    "CleanVessel": {"TGT": "vessel", "REAGENT": "solvent"},
    "Move": {"TGT": "object", "PLACE": "place"},
}
"""Which slot fills which Step field, per operator; a slot outside its operator's row is refused."""
OPTIONAL = {("Stir", "SPEED"), ("CleanVessel", "REAGENT")}
_QUANTITY_KIND = {"VOL": "volume", "TIME": "time", "TEMP": "temp", "SPEED": "speed"}


@dataclass(frozen=True)
class Word:
    """One word of the sentence: its text and character offsets ``[start, end)``."""

    text: str
    start: int
    end: int


def words(text: str) -> list[Word]:
    """The sentence cut into words: runs of letters/digits (with a decimal point, hyphens, "_" and "/" kept
    inside: "12.5", "beaker_A", "rev/min"), and each other non-space character alone."""
    return [Word(m.group(), m.start(), m.end()) for m in _WORD.finditer(text)]


@dataclass(frozen=True)
class Span:
    """Words ``[start, end)`` (word indices) of one span type; ``text``: the sentence's characters they cover."""

    kind: str
    start: int
    end: int
    text: str


def spans(ws: Sequence[Word], labels: Sequence[str], text: str | None = None) -> list[Span]:
    """The BIO labels read as spans (an ``I-`` after a different type opens a span of its own type; a ``B-``
    right after a span of its own type continues it: "cool/B-HEAT down/B-HEAT" is one operator)."""
    if len(ws) != len(labels):
        raise ValueError(f"{len(ws)} words but {len(labels)} labels")
    src = text if text is not None else " ".join(w.text for w in ws)
    if text is None:  # offsets of the joined words
        pos, rebuilt = 0, []
        for w in ws:
            rebuilt.append(Word(w.text, pos, pos + len(w.text)))
            pos += len(w.text) + 1
        ws = rebuilt
    out: list[Span] = []
    cur: tuple[str, int] | None = None
    for i, lab in enumerate([*labels, "O"]):
        if lab not in LABELS:
            raise ValueError(f"unknown label {lab!r}; labels: {', '.join(LABELS)}")
        kind = lab[2:] if lab != "O" else ""
        if cur is not None and (lab == "O" or kind != cur[0]):
            out.append(Span(cur[0], cur[1], i, src[ws[cur[1]].start:ws[i - 1].end]))
            cur = None
        if lab != "O" and cur is None:
            cur = (kind, i)
    return out


@dataclass
class _Clause:
    order: str = ""  # "", "EARLIER" or "LATER"
    ops: list[Span] = field(default_factory=list)
    slots: list[Span] = field(default_factory=list)


def _clauses(sp: Sequence[Span]) -> list[_Clause]:
    out = [_Clause()]
    for s in sp:
        if s.kind in ("SEP", "EARLIER", "LATER"):
            if out[-1].ops or out[-1].slots:
                out.append(_Clause())
            if s.kind != "SEP":
                out[-1].order = s.kind
        elif s.kind in OPERATOR_SPANS or s.kind == "REPEAT":
            out[-1].ops.append(s)
        else:
            out[-1].slots.append(s)
    return [c for c in out if c.ops or c.slots]


def _order(cl: Sequence[_Clause]) -> list[int]:
    """The clauses' indices in the order their steps happen: an EARLIER clause goes before the one it follows
    ("B after A"), a LATER clause that opens the sentence after the one that follows it ("before B, A")."""
    out = list(range(len(cl)))
    moved: set[int] = set()
    for i, c in enumerate(cl):
        if c.order == "EARLIER" and i > 0 and i - 1 not in moved and cl[i - 1].order != "EARLIER":
            j = out.index(i)
            out[j - 1], out[j] = out[j], out[j - 1]
            moved |= {i, i - 1}
        elif c.order == "LATER" and i == 0 and len(cl) > 1:
            out[0], out[1] = out[1], out[0]
            moved |= {0, 1}
    return out


def _focus(step: Step) -> str:
    return step.to_vessel if isinstance(step, Transfer) else step.object if isinstance(step, Move) else step.vessel


def _make(op: Operator, vals: dict[str, object]) -> Step:
    if op == "Add":
        return Add(vessel=str(vals["vessel"]), reagent=str(vals["reagent"]), volume_ml=float(vals["volume_ml"]))  # type: ignore[arg-type]
    if op == "Transfer":
        return Transfer(from_vessel=str(vals["from_vessel"]), to_vessel=str(vals["to_vessel"]),
                        volume_ml=float(vals["volume_ml"]))  # type: ignore[arg-type]
    if op == "Stir":
        return Stir(vessel=str(vals["vessel"]), time_s=float(vals["time_s"]),  # type: ignore[arg-type]
                    stir_speed_rpm=float(vals.get("stir_speed_rpm", DEFAULT_STIR_SPEED_RPM)))  # type: ignore[arg-type]
    if op == "HeatChill":
        return HeatChill(vessel=str(vals["vessel"]), temp_c=float(vals["temp_c"]),  # type: ignore[arg-type]
                         time_s=float(vals["time_s"]))  # type: ignore[arg-type]
    if op == "CleanVessel":
        sol = vals.get("solvent")
        return CleanVessel(vessel=str(vals["vessel"]), solvent=None if sol is None else str(sol))
    return Move(object=str(vals["object"]), place=str(vals["place"]))


def _op_of(step: Step) -> Operator:
    return type(step).__name__  # type: ignore[return-value]


def _fields_of(step: Step) -> dict[str, object]:
    return {f: getattr(step, f) for f in step.__struct_fields__}


def _slot_value(s: Span, op: Operator, focus: str | None, inventory: Sequence[InventoryItem]) -> object:
    if s.kind in _QUANTITY_KIND:
        return quantity(s.text, _QUANTITY_KIND[s.kind])  # type: ignore[arg-type]
    if s.kind in ("SRC", "TGT"):
        return object_id(s.text, inventory, focus)
    if s.kind == "PLACE":
        return place(s.text)
    return reagent(s.text)


def by_slots(kinds: set[str]) -> Operator | None:
    """The one operator that needs every slot kind it lacks none of and takes all of ``kinds``: a clause's
    slots decide its operator where the operator word does not fit them ("whisk it at 300 RPM for 9 s" is a
    Stir whatever "whisk" was read as). None for a bare object: "paint beaker_A" is no cleaning."""
    if kinds == {"TGT"}:
        return None
    fits = [op for op, table in FIELDS.items()
            if kinds <= set(table) and {k for k in table if (op, k) not in OPTIONAL} <= kinds]
    return fits[0] if len(fits) == 1 else None


def _fits(op: Operator, kinds: list[str]) -> bool:
    table = FIELDS[op]
    return set(kinds) <= set(table) and {k for k in table if (op, k) not in OPTIONAL} <= set(kinds)


def _step(op: Operator, slots: Sequence[Span], base: dict[str, object] | None, focus: str | None,
          inventory: Sequence[InventoryItem], clause_text: str, repeat: bool) -> Step:
    table = FIELDS[op]
    vals: dict[str, object] = {}
    seen: set[str] = set()
    for s in slots:
        if s.kind not in table:
            raise NotUnderstood(f"{s.text!r} ({s.kind.lower()}) has no place in a {op} step")
        if s.kind in seen:
            raise NotUnderstood(f"a {op} step with two {s.kind.lower()} slots ({clause_text!r})")
        seen.add(s.kind)
        vals[table[s.kind]] = _slot_value(s, op, focus, inventory)
    if base is not None:  # a repetition: the previous step with this clause's slots in place of its own
        if repeat and "TGT" not in seen and "SRC" not in seen and len(seen) == 0:
            raise NotUnderstood(f"a repetition that names nothing to change ({clause_text!r})")
        vals = {**base, **vals}
    for kind, f in table.items():
        if f not in vals and (op, kind) not in OPTIONAL:
            raise MissingValue(f"the {op} step says no {f} ({clause_text!r})", op, f,
                               {k: v for k, v in vals.items() if isinstance(v, str | float) or v is None},
                               clause_text)
    return _make(op, vals)


def assemble(ws: Sequence[Word], labels: Sequence[str], inventory: Sequence[InventoryItem],
             text: str | None = None) -> list[Step]:
    """The steps the labelled words say, in order. Raises NotUnderstood (no operator, a slot missing, twice,
    or in the wrong operator), MissingValue, or GenerationError (an object that is not in the inventory)."""
    src = text if text is not None else " ".join(w.text for w in ws)
    clauses = _clauses(spans(ws, labels, text))
    steps: list[Step] = []  # in the order of the text, so that "it" is what the text named last
    per_clause: list[list[Step]] = []
    for c in clauses:
        ctext = " ".join(s.text for s in sorted([*c.ops, *c.slots], key=lambda s: s.start))
        first = len(steps)
        kinds = {s.kind for s in c.slots}
        if not c.ops:  # gapping (the previous operation again, with this clause's slots), else the slots' operator
            if steps and kinds <= set(FIELDS[_op_of(steps[-1])]) and kinds & {"TGT", "SRC"}:
                steps.append(_step(_op_of(steps[-1]), c.slots, _fields_of(steps[-1]), _focus(steps[-1]), inventory,
                                   ctext, True))
            elif (op := by_slots(kinds)) is not None:
                steps.append(_step(op, c.slots, None, _focus(steps[-1]) if steps else None, inventory, ctext, False))
            else:
                raise NotUnderstood(f"no operation for {ctext!r}")
            per_clause.append(steps[first:])
            continue
        groups: dict[int, list[Span]] = {i: [] for i in range(len(c.ops))}
        for s in c.slots:  # the nearest operator of the clause
            d = [min(abs(s.start - o.end), abs(o.start - s.end)) for o in c.ops]
            groups[d.index(min(d))].append(s)
        for i, o in enumerate(c.ops):
            focus = _focus(steps[-1]) if steps else None
            if o.kind == "REPEAT":
                if not steps:
                    raise NotUnderstood(f"{o.text!r} with nothing before it to repeat")
                steps.append(_step(_op_of(steps[-1]), groups[i], _fields_of(steps[-1]), focus, inventory, ctext,
                                   True))
            else:
                op = OPERATOR_SPANS[o.kind]
                got = [s.kind for s in groups[i]]
                if not _fits(op, got) and len(got) == len(set(got)) and (other := by_slots(set(got))) is not None:
                    op = other
                steps.append(_step(op, groups[i], None, focus, inventory, ctext, False))
        per_clause.append(steps[first:])
    if not steps:
        raise NotUnderstood(f"no operation found in {src!r}")
    return [st for i in _order(clauses) for st in per_clause[i]]


__all__ = ["FIELDS", "LABELS", "SPAN_TYPES", "GenerationError", "Span", "Word", "assemble", "spans", "words"]
