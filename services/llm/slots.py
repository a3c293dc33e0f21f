"""Clause splitting and slot extraction for the structured parser, on ``nlnorm.normalise``d text.

A clause is what one step is made of. Text is cut at punctuation and at connectives ("and", "then",
"followed by", "after which"...); a piece that carries nothing (no object, quantity, place or operator
verb: "once that is done", "go ahead") is dropped, and a piece with only quantities or a place ("for
20 s") joins the clause before it. Slots are found by their shape, not by the verb: a number with a
unit is a volume, time, stir speed or temperature; a cell noun with a number 1..12, a station or a
named corner is a place; the words after a volume are the reagent; "with/using X" is a solvent (both
canonical: "deionised water" -> water, "EtOH" -> ethanol).

Discourse that is not one clause per step: numbered-list markers ("1)", "2.", "step 3:"), enumerations in
running text ("(i) ... (ii) ...", "a. ... b. ...", "#1 ... #2", ``listing``) and line breaks (``nlnorm``) are
separators; a tool phrase with no slot ("using a pipette") is dropped; "..., beforehand, X", "..., having first
Xed" and "(X beforehand)" put X before the clause it follows; a parenthesis that names no slot ("(it is the one
with the blue tag)") is an aside and dropped, one that names a solvent ("rinse it (acetone)") means "with" it,
one with a verb and a slot is a step of its own; a piece with nothing in it ("ok -", "as per the sop") is
dropped; a device setting ("set the stirrer to 300 rpm") lends its quantities to its step;
"..., but before that, X" / "..., but first X" puts X before the clause it follows; a purpose or result phrase
with no slot ("to dissolve the solid", "so that it can be reused") is dropped; a piece of slots only after a
sequence marker ("then for 20 s, stir it") opens the next clause; a topic or grasp ("as for flask_B, shake it",
"pick beaker_A up and set it down in G4") lends its object to the next clause's pronoun; a verb with no object
or slot that repeats its neighbour's operator ("empty and rinse beaker_A") joins it, unless a sequence marker
stands between them ("..., then rinse, then water-rinse it": two steps). From the structures split: "Having moved X, ..."
opening a sentence is in order (only a later "having first Xed" goes before); a slot piece that ends in "first" ("(stir
it for 13 s, speed 500 rpm first)") sends the clause it completes first; slots after a sequence marker that repeat
the clause before ("rinse X with acetone and then with water, then rinse Y ..."; "..., then to 44 °c for 5 s,
then cool Y ...") are a step of their own when the clause after them has such slots itself or a verb that does
not use them.

    split_clauses("before stirring it for 20 s, add 5 ml of water to beaker_A")
    # -> [Clause("stirring it for 20 s", order="before"), Clause("add 5 ml of water to beaker_A")]
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field

from schemas.llm import Operator
from services.llm.lexicon import (
    AMBIGUOUS,
    CELL_NOUNS,
    CONNECTIVES,
    GENERIC,
    KIND_WORDS,
    KINDS,
    REAGENT_NAMES,
    SOLVENTS,
    STATIONS,
    VERBS,
    PlaceError,
    canonical_reagent,
    place_name,
)

__all__ = ["MENTION", "PLACE", "QUANT", "USES", "Clause", "Mention", "PlaceError", "fill_slots", "split_clauses", "verbs_in"]
from services.llm.listing import split_enumeration
from services.llm.units import UNIT_SPELLINGS, QuantityKind, parse_quantity, unit_kind


def _alt(words: object) -> str:
    return "|".join(re.escape(w) for w in sorted(words, key=len, reverse=True))  # type: ignore[call-overload]


_KW = _alt(KIND_WORDS)
_NOT_MODIFIER = _alt(list(KIND_WORDS) + list(GENERIC) + ["on", "to", "onto", "at", "in", "into", "of", "and"])
_NOT_ADJ = _alt(list(KIND_WORDS) + list(GENERIC) + [
    "on", "to", "onto", "at", "in", "into", "of", "and", "from", "with", "for", "same", "other", "another", "first",
    "second", "third", "last", "next", "previous", "former", "latter", "remaining", "two", "both", "each"])
"""Words that cannot stand between a determiner and a kind as its adjective ("the empty flask" is a flask;
"the other flask" is not the last one named)."""
MENTION = re.compile(
    rf"\b(?:(?P<fl>the (?:former|latter))\b|(?P<kind>{'|'.join(KINDS)})_(?P<up>[A-Za-z0-9]+)\b"
    rf"|(?P<det>the same|that|this|the|same|said)\s+(?:(?!(?:{_NOT_ADJ})\b)[a-z][a-z-]*\s+)?"
    rf"(?P<dkind>{_KW}|{'|'.join(GENERIC)})\b"
    rf"|(?P<pron>it|there)\b)"
)
PLACE = re.compile(
    rf"\b(?:(?:{_alt(CELL_NOUNS)})\s*(?:number\s*|no\.?\s*)?-?\s*#?\s*(?P<cell>\d{{1,2}})\b(?![.,]\d)"
    # "the stirring hotplate", "the weighing scale": modifiers after an article belong to the station
    rf"|(?:(?:the|a|an)\s+(?:(?!(?:{_NOT_MODIFIER})\b)[a-z-]+\s+){{0,2}}?)?(?P<station>{_alt(STATIONS)})\b"
    r"|(?:the\s+)?(?P<a>front|near|back|far|rear|left|right)(?:[- ](?P<b>left|right|front|back|far|rear))?"
    r"[- ]corner\b)"
)
_UNIT_WORDS = [u for u in UNIT_SPELLINGS if u != "m"] + ["degrees", "degree"]  # "5 m" is not a time
QUANT = re.compile(rf"(?P<n>[+-]?(?:\d+(?:\.\d+)?|\.\d+))\s*(?P<u>{_alt(_UNIT_WORDS)})(?![a-z])")
_ALL_VERBS = frozenset(w for ws in VERBS.values() for w in ws) | frozenset(AMBIGUOUS)
_STOP_REAGENT = {"some", "fresh", "the", "of", "more", "extra", "a", "an", "pure", "clean"}
_REAGENT = re.compile(QUANT.pattern + r"\s+(?:of\s+)?(?P<r>[a-z][a-z0-9\-]*(?:\s+[a-z][a-z0-9\-]*){0,3})")
_REAGENT_END = frozenset({
    "to", "into", "in", "inside", "onto", "on", "for", "and", "then", "from", "at", "over", "before", "after",
    "until", "with", "using", "should", "must", "will", "would", "can", "could", "is", "are", "be", "was", "gets",
    "get", "goes", "needs", "need", "it", "there", "that", "this", "which", "so", "while", "as", "out", "of",
    "please", "now", "too", "also", "up", "down", "but", "though", "thanks",
    "via", "through", "by", "per", "has", "have", "had", "been",
    "being", "taken", "drawn", "withdrawn", "removed", "obtained", "added"})
"""Words that end a reagent name ("5 mL of water should be added to..." -> "water")."""
_SOLVENT = re.compile(r"\b(?:with|using)\s+(?:some\s+|fresh\s+|a\s+little\s+)?(?P<s>[a-z][a-z0-9\-]*(?:\s+[a-z]"
                      r"[a-z0-9\-]*)?)(?![a-z0-9_\-])")
_SUBORDINATE = r"(?:(?:you|we)\s|[a-z]+ing\b|\d|the\s|it\s|[a-z]+_[A-Z])"
"""What follows "before"/"after" when it opens a clause of its own ("after adding", "after 5 mL of water
has been added", "before you stir", "after the flask"), not a connective ("after that")."""
_SPLIT = re.compile(
    r"\s*(?:[;!?]|\.(?:\s+|$)|,|\s+\(?\d{1,2}\)(?=\s)"  # punctuation, list markers "1)", "(2)"
    r"|\s+(?:and then|and|then|followed by|after which|after that|afterwards|subsequently|thereafter|finally"
    r"|lastly|but)\s+|\s+(?=(?:before|after|prior to|once|when|while)\s+" + _SUBORDINATE + r"))\s*"
)
_LEADING = re.compile(rf"^(?:(?:{_alt(CONNECTIVES)}|(?:could|can|would) you(?: mind)?"
                      r"|i(?: need| want| would like|'d like) you to|go ahead and|go ahead)\b,?\s*)+")
_ORDER = re.compile(r"^(before|prior to|after|once|when|while)\s+(?:(?:you|we)\s+(?:have\s+|'ve\s+)?|(?="
                    + _SUBORDINATE + "))")
_FIRST = re.compile(r"^(?:but\s+)?first(?:ly)?\b,?\s*")
_BEFORE_THAT = re.compile(r"^(?:(?:but|though|however|and)\s+)*(?:before (?:that|this|doing (?:that|so)|then)|prior to "
                          r"(?:that|this)|beforehand|having(?: first| previously| already)?(?=\s+[a-z]+(?:ed|en|t)\b)"
                          r"|first(?:ly)?(?: of all)?(?: though)?)\b,?\s*(?:though\b,?\s*)?")
"""A marker that the clause after it comes first: "..., but before that, add ...", "..., though first, ..."."""
_FIRST_LATE = re.compile(r",?\s+(?:beforehand|before that|before this|first)$")
_SPLIT_KEEP = re.compile(f"({_SPLIT.pattern})")
_STRONG = re.compile(r"[;.]|\b(?:then|next|after that|after which|after this|afterwards|subsequently|thereafter"
                     r"|finally|lastly|followed by|secondly|thirdly|continue by|finish by|to finish|at the end)\b")
"""Separators that end a step: a piece of slots only after one of them belongs to the next clause."""
_LIST_MARKER = re.compile(r"(?:^|(?<=[;:,.]\s)|(?<=[;:,.]))\s*(?:step\s+)?\(?\d{1,2}\s*[.):](?=\s)|\s\(\d{1,2}\)(?=\s)"
                          r"|\bstep\s+\d{1,2}\s*:")
"""Numbered-list markers ("1) ", "2. ", "(3) ", "step 1:"), only where a list item can start (so "cell 3." stays)."""
_PURPOSE = re.compile(r"(?:^|,?\s+)(?:(?:in order )?to\s+(?!be\b|the\b|a\b|an\b|it\b|go\b)[a-z]+\b(?!_)"
                      r"|so(?: that)?\s+(?!that\b)|for (?:the|a|an) (?:workup|next step|reaction|analysis|later)\b)")
"""Where a purpose or result phrase starts; ``_drop_purpose`` removes it when no slot follows."""
_HELD = re.compile(r"^(?:as for|as regards|regarding|concerning|as to|pick up|pick|grab|lift|take|fetch|get hold of)"
                   rf"\s+(?P<m>{MENTION.pattern})(?:\s+up)?$")
"""A topic ("as for flask_B") or a grasp ("pick up beaker_A", "take beaker_A") before the clause that acts on it."""
_SETTING = re.compile(rf"^(?:set|turn|adjust|switch|dial|program|preset)\b.*?(?:{_alt(STATIONS)})\b")
"""A device setting ("set the stirrer to 300 rpm", "turn the hotplate up to 60 °c"): its quantities belong to the
step that uses the device, the next one (or the one before, at the end)."""
_PREP_START = re.compile(r"^(?:from|out of|into|to|onto|with|using|at|for|in|on|inside)\b")
_FILLER = frozenset(w for c in CONNECTIVES for w in c.split()) | {
    "that", "this", "is", "done", "once", "when", "go", "ahead", "by", "following", "followed", "which", "after",
    "before", "finished", "complete", "completed", "ready", "over", "we", "should", "you", "can", "could", "i",
    "has", "been", "with", "of", "course", "ok", "okay", "right", "good", "great"}
"""Words of a piece that is only a connective ("once that is done", "following that", "go ahead")."""
_DONE = re.compile(r"^(?:once|when|after|as soon as)\b.*\b(?:is|are|has been|have been|'s)\s+"
                   r"(?:done|finished|complete|completed|ready|over)$")


@dataclass
class Mention:
    """An object reference in a clause: character span, text, resolved id, role ("src", "dst" or "")."""

    start: int
    end: int
    text: str
    obj: str
    role: str


@dataclass
class Clause:
    """One step's worth of text and its slots (quantities in canonical units: mL, s, RPM, °C)."""

    text: str
    order: str = ""  # "before", "after" or ""
    verbs: list[Operator | None] = field(default_factory=list)  # lexicon verbs in order; None: ambiguous
    mentions: list[Mention] = field(default_factory=list)
    quantities: dict[str, float] = field(default_factory=dict)
    place: str | None = None
    place_text: str = ""
    reagent: str | None = None
    solvent: str | None = None
    gapped: bool = False  # only an object: the previous step again ("clean beaker_A and flask_B")
    sequenced: bool = False  # after a sequence marker ("..., then rinse"): never one step with its neighbour
    initial: bool = False  # opens a sentence or list item ("After adding X, stir Y": already in order)


_VERB_PATTERNS: list[tuple[re.Pattern[str], Operator | None]] = [
    (re.compile(rf"\b{re.escape(w)}\b"), op)
    for w, op in sorted([(w, op) for op, ws in VERBS.items() for w in ws] + [(w, None) for w in AMBIGUOUS],
                        key=lambda x: -len(x[0]))]
"""One compiled pattern per verb form, longest first (compiled once: there are more than re's cache holds)."""


def verbs_in(text: str) -> list[Operator | None]:
    """The operators of the lexicon verbs in ``text``, in order of position (None for an ambiguous verb)."""
    found: list[tuple[int, Operator | None]] = []
    taken: list[tuple[int, int]] = []
    for pat, op in _VERB_PATTERNS:
        for m in pat.finditer(text):
            if not any(a < m.end() and m.start() < b for a, b in taken):
                taken.append((m.start(), m.end()))
                found.append((m.start(), op))
    return [op for _, op in sorted(found, key=lambda x: x[0])]


def without_place(text: str) -> str:
    """``text`` with every place phrase blanked (same length), so that "position 4" is not a verb."""
    return PLACE.sub(lambda m: " " * (m.end() - m.start()), text)


def _ops(text: str) -> set[Operator]:
    return {v for v in verbs_in(without_place(text)) if v is not None}


def _explicit(text: str) -> bool:
    """Whether ``text`` names an object by id or kind, a quantity or a place (pronouns do not count)."""
    return (QUANT.search(text) is not None or PLACE.search(text) is not None
            or any(m.group("kind") or (m.group("dkind") and m.group("dkind") not in GENERIC)
                   for m in MENTION.finditer(text)))


def _drop_purpose(part: str) -> str:
    """``part`` without a purpose or result phrase that carries no slot ("to dissolve the solid", "so that it can
    be reused", "for the workup"): it says why, not what, and its verb must not choose the operator."""
    cut = next((m.start() for m in _PURPOSE.finditer(part) if not _explicit(part[m.start():])), len(part))
    return part[:cut].rstrip(" ,")


def _instrument(part: str) -> bool:
    """A tool phrase with no slot ("using a pipette", "with a glass rod"): how, not what; no step of its own."""
    m = re.match(r"(?:using|with|by means of|via)\s+(?:a|an|the)\s+([a-z][a-z -]*)$", part)
    return m is not None and not _explicit(part) and canonical_reagent(m.group(1).split()) not in SOLVENTS


_PAREN = re.compile(r"\s*\(([^()]*)\)")


def _aside(m: re.Match[str]) -> str:
    """A parenthesis: a solvent ("rinse beaker_A (acetone)") is "with" it; one that names no quantity, place
    or object ("(it is the one with the blue tag)", "(batch 7)") is an aside and dropped; else kept."""
    inner = m.group(1).strip()
    if canonical_reagent(inner.split()) in SOLVENTS:
        return f" with {inner}"
    if _ops(inner) and _explicit(inner):
        return f" ; {inner} ; "  # "move it to G4 (stir it for 10 s beforehand)": a step of its own
    return m.group(0) if _explicit(inner) else ""


def split_clauses(t: str) -> list[Clause]:
    """Clauses of normalised text ``t``, in reading order. See the module docstring."""
    clauses: list[Clause] = []
    pending, pending_order, strong, initial, pending_strong = "", "", True, True, False
    tokens = _SPLIT_KEEP.split(_LIST_MARKER.sub(" ; ", _PAREN.sub(_aside, split_enumeration(t))))
    for k in range(0, len(tokens), 2):
        # a piece of slots only after a sequence marker (also one in a dropped piece: "; after that, for 8 s,")
        # opens the next step
        strong = strong or (k > 0 and _STRONG.search(tokens[k - 1]) is not None)
        initial = initial or (k > 0 and re.search(r"[.;!?]", tokens[k - 1]) is not None)
        part = tokens[k].strip()
        lead = _LEADING.match(part)
        strong = strong or (lead is not None and _STRONG.search(" " + lead.group(0) + " ") is not None)
        # "add water to beaker_A, but first clean it" / "..., but before that, clean it": a later clause that
        # says so goes before the one it follows (order "after" swaps a clause with the one before it)
        bm = _BEFORE_THAT.match(part)
        if bm and clauses and not (initial and part.startswith("having")):  # "Having moved X, ...": in order
            pending_order, part, strong = "after", part[bm.end():], True
        order = "after" if clauses and _FIRST.match(part) else pending_order
        late = _FIRST_LATE.search(part)
        if late and clauses:  # "...; stir it for 10 s beforehand" / "... first": before the clause it follows
            order, part = "after", part[: late.start()]
        part = _drop_purpose(_LEADING.sub("", part).strip())
        if not part:
            continue
        m = _ORDER.match(part)
        if m:
            order = "before" if m.group(1) in ("before", "prior to") else "after"
            part = part[m.end():]
        bare = without_place(part)
        verbs = verbs_in(bare)
        mentions = list(MENTION.finditer(bare))
        has_slot = QUANT.search(part) is not None or PLACE.search(part) is not None
        if _DONE.match(part) or (not verbs and not mentions and not has_slot and (
                set(part.split()) <= _FILLER or not _PREP_START.match(part))) or _instrument(part):
            # a connective ("once that is done", "following that") or a remark with nothing in it ("ok -",
            # "morning", "as per the sop"): no step of its own
            strong = strong or _STRONG.search(part) is not None or _DONE.match(part) is not None
            continue
        if not verbs and (not mentions or _PREP_START.match(part)):
            # slots only ("for 20 s"), or a phrase such as "from beaker_A": part of a neighbouring clause, the
            # one before it, unless a sequence marker ("then for 20 s, stir it") sends it to the next one
            if clauses and not strong:
                clauses[-1].text += " " + part
                if late:  # "(stir it for 13 s, speed 500 rpm first)": the clause it completes goes first
                    clauses[-1].order = "after"
            else:
                pending, pending_strong = pending + part + " ", bool(clauses)
            strong = initial = False
            continue
        if pending and pending_strong and clauses and _repeats(pending, part, clauses[-1].text):
            clauses.append(Clause(text=pending.strip()))  # "with acetone and then with water, then rinse Y ..."
            pending = ""
        clauses.append(Clause(text=(pending + part).strip(), order=order, verbs=verbs, initial=initial,
                              sequenced=strong))
        pending, pending_order, strong, initial, pending_strong = "", "", False, False, False
    if pending and clauses and pending_strong and _own_step(pending, clauses[-1].text):
        clauses.append(Clause(text=pending.strip()))
    elif pending and clauses:
        clauses[-1].text += " " + pending.strip()
    elif pending:  # only slot phrases ("to beaker_A: 5 ml etoh"): one clause
        clauses.append(Clause(text=pending.strip(), initial=True))
    return _join_fragments(clauses)


def _kinds(text: str) -> set[str]:
    return {k for m in QUANT.finditer(text) if (k := unit_kind(m.group("u")) or "temp")}


def _own_step(piece: str, last: str) -> bool:
    """Whether slots after a sequence marker at the end ("stir it for 10 s, then to G2", "wash it with acetone,
    then with water") are a step of their own on the focus: they repeat a slot of the clause before, or are a
    place after a clause with quantities; else ("...; do this at 500 rpm") they complete that clause."""
    return (bool(_kinds(piece) & _kinds(last)) or (_SOLVENT.search(piece) is not None and _SOLVENT.search(last)
            is not None) or (PLACE.search(piece) is not None and (PLACE.search(last) is not None
                                                                  or QUANT.search(last) is not None)))


def _repeats(piece: str, part: str, last: str) -> bool:
    """Whether slots after a sequence marker ("..., then with water", "..., then to 44 °c for 5 s") are a step of
    their own on the focus rather than the opening of the clause ``part`` that follows: a solvent again, or
    quantities of kinds ``part`` already has."""
    if QUANT.search(piece) is None and PLACE.search(piece) is None:
        return _SOLVENT.search(piece) is not None and _SOLVENT.search(last) is not None
    kinds = _kinds(piece)
    foreign = bool(_ops(part)) and not any(kinds & USES[op] for op in _ops(part))  # "..., then move X to G4"
    return (bool(kinds & _kinds(part)) or foreign) and _own_step(piece, last)


USES: dict[Operator, set[str]] = {"Add": {"volume"}, "Transfer": {"volume"}, "Stir": {"time", "speed"},
                                  "HeatChill": {"temp", "time"}, "CleanVessel": set(), "Move": set()}
"""The quantities each operator takes (``Clause.quantities`` keys)."""


def _join_fragments(clauses: list[Clause]) -> list[Clause]:
    """Pieces that are not steps of their own, joined to their neighbour:
    - a topic or a grasp ("as for flask_B, shake it ...", "pick beaker_A up and set it down in G4"): the
      object replaces the pronoun of the next clause (or goes before it);
    - a verb without object or slot that repeats its neighbour's operator ("empty and rinse beaker_A",
      "have beaker_A emptied and rinsed with water"): one step."""
    out: list[Clause] = []
    held: Clause | None = None
    setting: Clause | None = None
    for c in clauses:
        if _SETTING.match(c.text) and MENTION.search(c.text) is None and QUANT.search(c.text):
            setting = c  # "set the stirrer to 300 rpm and stir flask_B for 10 s": the speed is the stir's
            continue
        if setting is not None:
            c.text, setting = f"{c.text} {without_place(setting.text).strip()}", None
        if held is not None:
            obj = _HELD.match(held.text).group("m")  # type: ignore[union-attr]
            it = re.search(r"\bit\b", c.text)
            text = c.text[: it.start()] + obj + c.text[it.end():] if it else f"{obj} {c.text}"
            c, held = Clause(text=text, order=held.order or c.order, verbs=c.verbs, initial=held.initial), None
        if _HELD.match(c.text):
            held = c
            continue
        if out and _bare_verb(c) and not c.order and not c.sequenced and _ops(c.text) <= _ops(out[-1].text):
            out[-1].text += " and " + c.text
            out[-1].verbs += c.verbs
            continue
        if (out and _bare_verb(out[-1]) and not out[-1].order and not c.sequenced
                and _ops(out[-1].text) & _ops(c.text)):
            prev = out.pop()
            c = Clause(text=f"{prev.text} and {c.text}", order=c.order, verbs=prev.verbs + c.verbs, initial=prev.initial)
        out.append(c)
    if setting is not None and out:
        out[-1].text += " " + without_place(setting.text).strip()
    return out + ([held] if held is not None else [])


def _bare_verb(c: Clause) -> bool:
    """A clause that is only an operator verb (no object, quantity or place: "rinse", "emptied")."""
    return bool(_ops(c.text)) and not _explicit(c.text) and MENTION.search(c.text) is None


def quantities_in(text: str) -> Iterator[tuple[QuantityKind, float]]:
    """Every quantity written with a unit in ``text``, in order: (kind, value in the canonical unit)."""
    for qm in QUANT.finditer(text):
        unit = "°c" if qm.group("u") in ("degrees", "degree") else qm.group("u")
        kind = unit_kind(unit)
        if kind is not None:
            # rounded so that 122 °F is 50 °C exactly, not 50.00000000000001
            yield kind, round(parse_quantity(f"{qm.group('n')} {unit}", kind), 6)


def fill_slots(c: Clause) -> str:
    """Fill ``c``'s quantities, place, reagent and solvent; returns the text with the place blanked (for
    mention search). Raises ValueError naming a grid cell outside G1..G12 or an ambiguous corner (the
    parser turns it into GenerationError)."""
    t = c.text
    places = list(PLACE.finditer(t))
    # "move beaker_A from G1 to G3": the place it goes to, not the one it leaves
    pm = next((p for p in places if not re.search(r"\bfrom\s+$", t[: p.start()])), places[0] if places else None)
    for p in places:
        t = t[: p.start()] + " " * (p.end() - p.start()) + t[p.end():]
    if pm:
        c.place_text = pm.group(0)
        c.place = place_name(pm.group(0), pm.group("cell"), pm.group("station"), [pm.group("a"), pm.group("b")])
    for kind, value in quantities_in(t):
        c.quantities.setdefault(kind, value)
    vm = _REAGENT.search(t)
    if vm and unit_kind(vm.group("u")) == "volume":
        words: list[str] = []
        for w in vm.group("r").split():
            if w in _REAGENT_END or w in KIND_WORDS:
                break
            if w not in _STOP_REAGENT:
                words.append(w)
        if words and words[-1] in ("solution", "soln") and len(words) > 1:
            words = words[:-1]  # "buffer solution": the reagent, not a reference to the focus
        if words and not any(w in GENERIC for w in words):
            c.reagent = canonical_reagent(words)
    if c.reagent is None and "volume" in c.quantities:
        # "add ethanol (5 ml) to flask_B", "flask_B: etoh, 5 ml": a known reagent named away from its volume
        named = _KNOWN_REAGENT.search(t)
        c.reagent = canonical_reagent([named.group(0)]) if named else None
    sm = _SOLVENT.search(t)
    if sm:
        words = []
        for w in sm.group("s").split():
            if w in _REAGENT_END or w in KIND_WORDS or w in _ALL_VERBS or w in ("again", "twice", "thoroughly"):
                break
            words.append(w)
        if words and words[0] in ("a", "an", "the") and canonical_reagent(words[1:]) not in SOLVENTS:
            words = []  # "clean it with a brush": a tool, not a solvent
        if len(words) > 1 and canonical_reagent(words) not in SOLVENTS and canonical_reagent(words[:1]) in SOLVENTS:
            words = words[:1]  # "with acetone ahead of re-use": a known solvent and a word that is not part of it
        if words:
            c.solvent = canonical_reagent(words)
    return t


_KNOWN_REAGENT = re.compile(rf"\b(?:{_alt(SOLVENTS | set(REAGENT_NAMES))})(?![\w-])")
