"""The structured parser backend: slot extraction, operator choice and coreference, no model.

An instruction is normalised (``nlnorm``), split into clauses at connectives (``;``, ``then``,
``and``, commas, ``after that``...), and each clause becomes at most one step:

- operator: a verb lexicon per operator; verbs that name several operators (move, put, transfer,
  bring...) and clauses with no known verb are decided by the slots present (a temperature means
  HeatChill, a volume with a source and a destination means Transfer, a place means Move...);
- slots: volume, time, temperature, stir speed, place (G1..G12, a station, a named corner),
  reagent ("10 mL of water"), solvent ("with ethanol");
- objects: explicit ids ("beaker_A", "flask B"), definite descriptions ("the bottle": the most
  recently mentioned bottle, else the inventory's only bottle, else an error naming the
  candidates), "the same flask"/"that flask", and pronouns ("it", "the mixture": the focus of the
  previous step, i.e. where the liquid went or what was handled);
- order: "before stirring X, add Y" puts the Add first; "stir X after adding Y" likewise.

Every id it outputs is in the inventory; anything it cannot resolve raises GenerationError naming
the words and the candidates. It never produces coordinates.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

from schemas.base import ErrorCode
from schemas.llm import (
    Add,
    CleanVessel,
    HeatChill,
    InventoryItem,
    Move,
    Operator,
    Step,
    Stir,
    Transfer,
    ValidationIssue,
)
from services.llm.nlnorm import normalise
from services.llm.units import parse_quantity, unit_kind


class GenerationError(Exception):
    """The instruction cannot be turned into a protocol as written. ``message`` says why, in words."""

    def __init__(self, code: ErrorCode, message: str, object_id: str | None = None, step: int | None = None):
        super().__init__(message)
        self.code: ErrorCode = code
        self.message = message
        self.object_id = object_id
        self.step = step


def _forms(*bases: str) -> list[str]:
    out: set[str] = set()
    for b in bases:
        if " " in b:
            out.add(b)
            continue
        out |= {b, b + "s", b + "es", b + "ed", b + "d", b + "ing", b + b[-1] + "ed", b + b[-1] + "ing"}
        if b.endswith("e"):
            out.add(b[:-1] + "ing")
    return sorted(out, key=len, reverse=True)


# Verb lexicon (base forms; VERBS adds the inflections). AMBIGUOUS verbs name more than one operator;
# the slots decide.
BASE_VERBS: dict[Operator, tuple[str, ...]] = {
    "Add": ("add", "dispense", "introduce", "charge", "dose", "fill", "top up", "supplement", "inject", "deliver"),
    "Transfer": ("pour", "decant"),
    "Stir": ("stir", "mix", "agitate", "shake", "swirl", "blend", "homogenize", "homogenise"),
    "HeatChill": ("heat", "warm", "cool", "chill", "incubate", "keep", "hold", "maintain"),
    "CleanVessel": ("clean", "wash", "rinse", "scrub", "flush", "cleanse", "empty"),
    "Move": ("relocate", "carry", "shift", "transport", "position", "park"),
}
VERBS: dict[Operator, list[str]] = {op: _forms(*bases) for op, bases in BASE_VERBS.items()}
AMBIGUOUS: list[str] = _forms("move", "place", "bring", "transfer", "pipette") + [
    "take", "took", "taken", "brought", "put", "set",
]

KINDS = ("beaker", "flask", "tube", "vial", "bottle", "box")
_KIND_WORDS = {"beaker": "beaker", "flask": "flask", "erlenmeyer": "flask", "test tube": "tube", "tube": "tube",
               "vial": "vial", "bottle": "bottle", "box": "box"}
_GENERIC = ("vessel", "container", "mixture", "solution", "contents", "sample", "liquid")
_STATIONS = {"stirrer": "stirrer", "stir plate": "stirrer", "stirring plate": "stirrer", "hotplate": "stirrer",
             "hot plate": "stirrer", "stirring station": "stirrer", "scale": "scale", "balance": "scale",
             "weighing station": "scale"}
# Row 1 (G1..G4) is nearest the arm ("front"), column 1 is at the arm's left (models/lab_layout.json).
_CORNERS = {("front", "left"): "G1", ("front", "right"): "G4", ("back", "left"): "G9", ("back", "right"): "G12"}
_ROW_WORDS = {"front": "front", "near": "front", "back": "back", "far": "back", "rear": "back"}

_KW = "|".join(sorted(_KIND_WORDS, key=len, reverse=True))
_MENTION = re.compile(
    rf"\b(?:(?P<kind>{'|'.join(KINDS)})_(?P<up>[A-Za-z0-9]+)\b"
    rf"|(?P<det>the same|that|this|the|same)\s+(?P<dkind>{_KW}|{'|'.join(_GENERIC)})\b"
    rf"|(?P<pron>it|there)\b)"
)
_PLACE = re.compile(
    r"\b(?:(?:grid cell|grid|cell|position|slot|spot|g)\s*-?\s*(?P<cell>\d{1,2})\b"
    rf"|(?:the\s+)?(?P<station>{'|'.join(sorted(_STATIONS, key=len, reverse=True))})\b"
    r"|(?:the\s+)?(?P<a>front|near|back|far|rear|left|right)(?:[- ](?P<b>left|right|front|back|far|rear))?"
    r"[- ]corner\b)"
)
_NUM = r"(?P<n>[+-]?\d+(?:\.\d+)?)"
_QUANT = re.compile(
    _NUM + r"\s*(?P<u>°\s*c|°\s*f|° c|degrees? (?:celsius|c|fahrenheit|f)|degrees?|deg ?c|celsius"
    r"|revolutions per minute|rev/min|rpm|milliliters?|millilitres?|mls?|cc|liters?|litres?|ul|µl"
    r"|seconds?|secs?|minutes?|mins?|hours?|hrs?|h|s|c|k|l)(?![a-z])"
)
_STOP_REAGENT = {"some", "fresh", "the", "of", "more", "extra", "a", "an"}
_SPLIT = re.compile(
    r"\s*(?:;|\.(?:\s+|$)|!|,?\s+and then\s+|,?\s+then\s+|,?\s*after that,?\s*|,?\s+afterwards,?\s+|"
    r",?\s+finally,?\s+|,?\s+next,?\s+|,?\s+and\s+|,\s*|\s+(?=(?:before|after|once)\s+[a-z]+ing\b))"
)
_LEADING = re.compile(r"^(?:(?:first|firstly|then|next|finally|lastly|please|now|also|and|afterwards|so"
                      r"|(?:could|can|would) you|i (?:need|want) you to)\b,?\s*)+")


@dataclass
class _Mention:
    start: int
    end: int
    text: str
    obj: str  # resolved id
    role: str  # "src", "dst" or ""


@dataclass
class _Clause:
    text: str
    order: str = ""  # "before", "after" or ""
    op: Operator | None = None
    ambiguous: bool = False
    mentions: list[_Mention] = field(default_factory=list)
    quantities: dict[str, float] = field(default_factory=dict)
    place: str | None = None
    reagent: str | None = None
    solvent: str | None = None


def _verb_at(text: str) -> tuple[Operator | None, bool]:
    """The operator of the first verb in ``text`` (ambiguous verbs give (None, True))."""
    best: tuple[int, Operator | None, bool] = (len(text) + 1, None, False)
    for op, words in VERBS.items():
        for w in words:
            m = re.search(rf"\b{re.escape(w)}\b", text)
            if m and m.start() < best[0]:
                best = (m.start(), op, False)
    for w in AMBIGUOUS:
        m = re.search(rf"\b{re.escape(w)}\b", text)
        if m and m.start() < best[0]:
            best = (m.start(), None, True)
    return best[1], best[2]


class OperatorChooser(Protocol):
    """Picks the operator of a clause whose verb the lexicon does not know (services/llm/embed.py)."""

    def choose(self, clause: str, allowed: Sequence[Operator]) -> Operator | None:
        """The best of ``allowed`` for ``clause`` (normalised text), or None when none is close enough."""
        ...


class StructuredParser:
    """Backend ``parser``: deterministic slot extraction. See the module docstring.

    ``chooser``: consulted where the lexicon does not know a clause's verb, among the operators whose
    required slots the clause has; without one (or when it declines) the slots alone decide.
    """

    name = "parser"

    def __init__(self, chooser: OperatorChooser | None = None, name: str = "parser") -> None:
        self.chooser = chooser
        self.name = name

    def generate(self, text: str, inventory: Sequence[InventoryItem],
                 feedback: Sequence[ValidationIssue] = ()) -> list[Step]:
        """Steps for ``text``, naming only ids in ``inventory``. ``feedback`` (validator issues of a
        previous round) is not used: the parser is deterministic. Raises GenerationError."""
        ids = [it.id for it in inventory]
        clauses = self._clauses(normalise(text))
        if not clauses:
            raise GenerationError("invalid_request", f"no instruction found in {text!r}")
        steps: list[Step] = []
        history: list[str] = []  # objects in order of mention
        focus: str | None = None
        ordered: list[tuple[_Clause, Step]] = []
        for c in clauses:
            self._slots(c, ids, history, focus)
            step = self._step(c, focus, ordered[-1][1] if ordered else None)
            focus = _focus_of(step)
            ordered.append((c, step))
        # reorder "before ..." / "... after ..." clauses (resolution above ran in reading order)
        i = 0
        while i < len(ordered):
            c = ordered[i][0]
            if c.order == "before" and i == 0 and len(ordered) > 1:
                ordered[0], ordered[1] = ordered[1], ordered[0]
                i += 2
                continue
            if c.order == "after" and i > 0:
                ordered[i - 1], ordered[i] = ordered[i], ordered[i - 1]
            i += 1
        steps = [s for _, s in ordered]
        return steps

    def _clauses(self, t: str) -> list[_Clause]:
        raw = [p.strip() for p in _SPLIT.split(t) if p and p.strip()]
        clauses: list[_Clause] = []
        pending = ""
        for part in raw:
            part = _LEADING.sub("", part).strip()
            if not part:
                continue
            order = ""
            m = re.match(r"^(before|prior to|after|once|when)\b\s*", part)
            if m:
                order = "before" if m.group(1) in ("before", "prior to") else "after"
                part = part[m.end():]
            op, amb = _verb_at(_PLACE.sub(" ", part))
            has_obj = _MENTION.search(part) is not None
            if op is None and not amb and not has_obj:
                if clauses:
                    clauses[-1].text += " " + part
                else:
                    pending += part + " "
                continue
            clauses.append(_Clause(text=(pending + part).strip(), order=order, op=op, ambiguous=amb))
            pending = ""
        if pending and clauses:
            clauses[-1].text += " " + pending.strip()
        return clauses

    def _slots(self, c: _Clause, ids: list[str], history: list[str], focus: str | None) -> None:
        t = c.text
        pm = _PLACE.search(t)
        if pm:
            c.place = _place(pm)
            t = t[: pm.start()] + " " * (pm.end() - pm.start()) + t[pm.end():]
        for qm in _QUANT.finditer(t):
            unit = re.sub(r"\s+", " ", qm.group("u").replace("° ", "°"))
            kind = "temp" if unit.startswith(("deg", "°")) or unit in ("c", "celsius", "k") else unit_kind(unit)
            if kind is None:
                continue
            if unit == "degrees" or unit == "degree":
                unit = "°c"
            elif unit.startswith("degrees ") or unit.startswith("degree "):
                unit = "°" + unit.split()[-1][0]
            c.quantities.setdefault(kind, parse_quantity(f"{qm.group('n')} {unit}", kind))
        vm = re.search(
            _QUANT.pattern + r"\s+(?:of\s+)?(?P<r>[a-z][a-z0-9\-]*(?:\s+[a-z][a-z0-9\-]*){0,2}?)"
            r"(?=\s+(?:to|into|in|inside|onto|for|and|then|from)\b|\s*[,;.]|\s*$)", t)
        if vm and unit_kind(vm.group("u")) == "volume":
            words = [w for w in vm.group("r").split() if w not in _STOP_REAGENT]
            if words and not any(w in _KIND_WORDS or w in _GENERIC for w in words):
                c.reagent = " ".join(words)
        sm = re.search(r"\b(?:with|using)\s+(?:some\s+)?(?P<s>[a-z][a-z0-9\-]*(?:\s+[a-z][a-z0-9\-]*)?)"
                       r"(?=\s*$|\s*[,;.]|\s+(?:and|then|before|after)\b)", t)
        if sm and not any(w in _KIND_WORDS for w in sm.group("s").split()):
            c.solvent = sm.group("s")
        for mm in _MENTION.finditer(t):
            oid = self._resolve(mm, ids, history, focus)
            before = t[max(0, mm.start() - 12): mm.start()]
            role = "src" if re.search(r"\b(?:from|out of|of)\s+$", before) else (
                "dst" if re.search(r"\b(?:into|to|in|inside|onto|on)\s+$", before) else "")
            c.mentions.append(_Mention(mm.start(), mm.end(), mm.group(0), oid, role))
            history.append(oid)

    def _resolve(self, m: re.Match[str], ids: list[str], history: list[str], focus: str | None) -> str:
        if m.group("kind"):
            kind = _KIND_WORDS[m.group("kind")]
            oid = f"{kind}_{m.group('up')}"
            if oid not in ids:
                raise GenerationError("unknown_object", f"{oid} is not in the inventory (present: "
                                      f"{', '.join(ids) or 'nothing'})", object_id=oid)
            return oid
        if m.group("pron") or m.group("dkind") in _GENERIC:
            if focus is None and history:
                return history[-1]  # "stir beaker_B after adding water to it": named earlier in the sentence
            if focus is None:
                raise GenerationError("invalid_request", f"cannot tell what {m.group(0)!r} refers to: no object "
                                      "was named before it")
            return focus
        kind = _KIND_WORDS[m.group("dkind")]
        for oid in reversed(history):
            if oid.rsplit("_", 1)[0] == kind:
                return oid
        if m.group("det") in ("the same", "same", "that", "this") and focus and focus.startswith(kind + "_"):
            return focus
        cands = [i for i in ids if i.rsplit("_", 1)[0] == kind]
        if len(cands) == 1:
            return cands[0]
        if not cands:
            raise GenerationError("unknown_object", f"there is no {kind} in the inventory (present: "
                                  f"{', '.join(ids) or 'nothing'})")
        raise GenerationError("invalid_request", f"{m.group(0)!r} is ambiguous: the inventory holds "
                              f"{', '.join(cands)}; name one")

    def _step(self, c: _Clause, focus: str | None, prev: Step | None) -> Step:
        q = c.quantities
        objs = [m.obj for m in c.mentions]
        src = [m.obj for m in c.mentions if m.role == "src"]
        dst = [m.obj for m in c.mentions if m.role == "dst"]
        op = c.op
        if op is None and not c.ambiguous and self.chooser is not None:
            op = self.chooser.choose(_generic(c), _allowed(c, focus))
        if op == "Add" and "volume" in q and (src or len(set(objs)) >= 2):
            op = "Transfer"  # "add 5 mL from beaker_A to flask_B" names a source: it is a pour
        if op is None:
            # slots decide for ambiguous verbs and for clauses whose verb is not in the lexicon
            if "temp" in q:
                op = "HeatChill"
            elif "speed" in q:
                op = "Stir"
            elif "volume" in q and (src or len(set(objs)) >= 2 or (focus and dst and op is None and not c.reagent)):
                op = "Transfer"
            elif "volume" in q:
                op = "Add"
            elif c.place is not None:
                op = "Move"
            elif "time" in q:
                op = "Stir"
            elif op is None and prev is not None and objs and c.text.startswith(c.mentions[0].text):
                # gapping ("clean beaker_A and flask_B"): the clause is only an object, so it repeats the
                # previous operation; a clause with an unknown word before the object is not guessed at
                return _retarget(prev, objs[0])
            elif op is None:
                raise GenerationError("invalid_request", f"cannot tell which operation {c.text!r} asks for")
        where = f"{c.text!r}"

        def need(kind: str, what: str) -> float:
            if kind not in q:
                raise GenerationError("invalid_request", f"{where}: {op} needs a {what}, none is given")
            return q[kind]

        def one(default: str | None = focus) -> str:
            pool: list[str | None] = list(dst or objs) if op == "Add" else list(objs)
            o = (pool or [default])[0]
            if o is None:
                raise GenerationError("invalid_request", f"{where}: {op} names no object")
            return o

        if op == "Add":
            if c.reagent is None:
                raise GenerationError("invalid_request", f"{where}: Add names no reagent")
            return Add(vessel=one(), reagent=c.reagent, volume_ml=need("volume", "volume"))
        if op == "Transfer":
            a = src[0] if src else next((o for o in objs if o not in dst), focus)
            b = dst[0] if dst else next((o for o in objs if o != a), None)
            if a is None or b is None:
                raise GenerationError("invalid_request", f"{where}: Transfer needs a source and a destination")
            return Transfer(from_vessel=a, to_vessel=b, volume_ml=need("volume", "volume"))
        if op == "Stir":
            if "speed" in q:
                return Stir(vessel=one(), time_s=need("time", "time"), stir_speed_rpm=q["speed"])
            return Stir(vessel=one(), time_s=need("time", "time"))
        if op == "HeatChill":
            return HeatChill(vessel=one(), temp_c=need("temp", "temperature"), time_s=need("time", "time"))
        if op == "CleanVessel":
            return CleanVessel(vessel=one(), solvent=c.solvent)
        if c.place is None:
            raise GenerationError("invalid_request", f"{where}: Move needs a place (G1..G12, stirrer or scale)")
        return Move(object=one(), place=c.place)


def _generic(c: _Clause) -> str:
    """The clause with each object mention (an id, "it", "the same flask") replaced by "the <kind>"."""
    t = c.text
    for m in sorted(c.mentions, key=lambda x: -x.start):
        t = t[: m.start] + f"the {m.obj.rsplit('_', 1)[0]}" + t[m.end:]
    return t


def _allowed(c: _Clause, focus: str | None) -> list[Operator]:
    """The operators whose required slots ``c`` has (the same tests the slot rules of ``_step`` use)."""
    q = c.quantities
    objs = {m.obj for m in c.mentions}
    has_src = any(m.role == "src" for m in c.mentions)
    has_dst = any(m.role == "dst" for m in c.mentions)
    out: list[Operator] = []
    if "volume" in q and c.reagent is not None and "temp" not in q:
        out.append("Add")
    if "volume" in q and (has_src or len(objs) >= 2 or (focus and has_dst and not c.reagent)) and "temp" not in q:
        out.append("Transfer")
    if "time" in q and "temp" not in q and "volume" not in q:
        out.append("Stir")
    if "temp" in q:
        out.append("HeatChill")
    if not q and c.place is None:
        out.append("CleanVessel")
    if c.place is not None and not q:
        out.append("Move")
    return out


def _place(m: re.Match[str]) -> str:
    if m.group("cell"):
        n = int(m.group("cell"))
        if not 1 <= n <= 12:
            raise GenerationError("invalid_request", f"there is no grid cell G{n}: cells are G1..G12")
        return f"G{n}"
    if m.group("station"):
        return _STATIONS[m.group("station")]
    words: list[str] = [w for w in (m.group("a"), m.group("b")) if w]
    row = next((_ROW_WORDS[w] for w in words if w in _ROW_WORDS), None)
    side = next((w for w in words if w in ("left", "right")), None)
    if row is None or side is None:
        cands = [c for (r, s), c in _CORNERS.items() if (row is None or r == row) and (side is None or s == side)]
        raise GenerationError("invalid_request", f"{m.group(0)!r} is ambiguous: it could be "
                              f"{' or '.join(cands)}; say front/back and left/right, or name the cell")
    return _CORNERS[(row, side)]


def _focus_of(step: Step) -> str:
    """What "it" means after ``step``: where the liquid went, or what was handled."""
    match step:
        case Transfer(to_vessel=b):
            return b
        case Move(object=o):
            return o
        case Add(vessel=v) | Stir(vessel=v) | HeatChill(vessel=v) | CleanVessel(vessel=v):
            return v
    raise AssertionError(step)


def _retarget(prev: Step, obj: str) -> Step:
    """Ellipsis ("clean beaker_A and flask_B"): the previous step again, on another object."""
    import msgspec

    match prev:
        case Transfer():
            return msgspec.structs.replace(prev, to_vessel=obj)
        case Move():
            return msgspec.structs.replace(prev, object=obj)
        case _:
            return msgspec.structs.replace(prev, vessel=obj)
