"""Values from the words of one tagged span: a quantity, an object id, a place, a reagent.

Every value the tagger backend writes into a step is read here from the characters of a span the tagger
marked; nothing is taken from elsewhere in the sentence. A span that names no value of its kind raises
``NotUnderstood`` (or ``GenerationError`` for an object that is not in the inventory, ``AmbiguousObject`` for
"the vial" among two vials). Misspelt unit, kind, station and reagent words are matched with rapidfuzz
(``FUZZY_MIN``), never by hand-written edit distance.

    quantity("twelve point five millilitres", "volume")   # -> 12.5
    object_id("the beakr A", inventory, focus=None)         # -> "beaker_A"
    place("grid cell four")                                  # -> "G4"
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from rapidfuzz import process
from rapidfuzz.distance import DamerauLevenshtein

from schemas.llm import InventoryItem
from services.llm.backend import AmbiguousObject, GenerationError, NotUnderstood
from services.llm.lexicon import CORNERS, KIND_WORDS, REAGENT_NAMES, ROW_WORDS, SOLVENTS, STATIONS, canonical_reagent
from services.llm.units import UNIT_SPELLINGS, QuantityKind, format_number, parse_quantity, unit_kind

FUZZY_MIN = 0.75
"""Normalised Damerau-Levenshtein similarity (rapidfuzz) a misspelt word of four letters or more needs to its
known spelling: one edit (a swap counts as one) in four letters is 0.75 ("tbue", "sesc"), two in six are 0.67
("bkeaer" is refused); a word of under four letters is never guessed."""
_SIM = DamerauLevenshtein.normalized_similarity

_SMALL = {"zero": 0, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8,
          "nine": 9, "ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13, "fourteen": 14, "fifteen": 15,
          "sixteen": 16, "seventeen": 17, "eighteen": 18, "nineteen": 19, "twenty": 20, "thirty": 30, "forty": 40,
          "fifty": 50, "sixty": 60, "seventy": 70, "eighty": 80, "ninety": 90}
_FRACTIONS = {"half": 0.5, "quarter": 0.25}
_UNIT_ALIASES: dict[str, str] = {
    "revs per minute": "rpm", "rev per minute": "rpm", "revolutions per minute": "rpm", "rotations per minute": "rpm",
    "turns per minute": "rpm", "revs/min": "rpm", "rotations/min": "rpm", "revolutions/min": "rpm", "r.p.m": "rpm",
    "r.p.m.": "rpm", "rev min-1": "rpm", "rpms": "rpm", "degrees": "c", "degree": "c", "deg": "c", "oc": "c",
    "degrees centigrade": "c", "centigrade": "c", "deg. c": "c", "° celsius": "c", "millilitre of": "ml",
    "milliliter of": "ml", "ml of": "ml", "mls of": "ml",
}
"""Unit spellings beside services/llm/units.py's table, mapped to one it knows."""
_NUMBER = re.compile(r"(?<![\w.])([+\-−]?)\s*(\d+(?:[.,]\d+)?|\.\d+)")
PRONOUNS = frozenset({"it", "them", "this", "that", "itself", "same", "former", "latter", "vessel", "container",
                      "mixture", "solution", "contents", "sample", "liquid", "there", "one"})
"""Words of an object span that refer to the previous step's focus ("it", "the same flask", "the mixture")."""
_ABBREV = {"sat": "saturated", "aq": "aqueous", "abs": "absolute", "soln": "solution", "dist": "distilled"}
_KNOWN_REAGENTS = sorted(SOLVENTS | set(REAGENT_NAMES.values()))


def _word_number(tokens: list[str]) -> tuple[float, int] | None:
    """A spelled-out number at the start of ``tokens`` and how many tokens it takes: "twelve point five",
    "two and a half", "half a", "a" (before a unit: "a minute")."""
    i, total, seen = 0, 0.0, False
    while i < len(tokens) and (tokens[i] in _SMALL or tokens[i] in ("hundred", "thousand", "and")):
        t = tokens[i]
        if t == "hundred":
            total = max(total, 1) * 100
        elif t == "thousand":
            total = max(total, 1) * 1000
        elif t == "and":
            if not seen or i + 1 >= len(tokens) or tokens[i + 1] not in _SMALL:
                break
        else:
            total += _SMALL[t]
            seen = True
        i += 1
    if seen and i + 1 < len(tokens) and tokens[i] == "point" and tokens[i + 1] in _SMALL:
        i += 1
        digits = ""
        while i < len(tokens) and tokens[i] in _SMALL and _SMALL[tokens[i]] < 10:
            digits += str(_SMALL[tokens[i]])
            i += 1
        total += float("0." + digits) if digits else 0.0
    if seen and tokens[i:i + 3] in (["and", "a", "half"], ["and", "a", "quarter"]):
        total += _FRACTIONS[tokens[i + 2]]
        i += 3
    if not seen and i < len(tokens) and tokens[i] in _FRACTIONS:  # "half a minute"
        total = _FRACTIONS[tokens[i]]
        i += 1 + (i + 1 < len(tokens) and tokens[i + 1] in ("a", "an"))
        seen = True
    if not seen and i < len(tokens) and tokens[i] in ("a", "an"):
        return 1.0, i + 1
    return (total, i) if seen else None


def _unit(rest: str, kind: QuantityKind) -> str:
    u = re.sub(r"\s+", " ", rest.strip().lower()).strip(" .,;:()")
    u = _UNIT_ALIASES.get(u, u)
    if u in UNIT_SPELLINGS and unit_kind(u) == kind or (kind == "temp" and u in ("°c", "° c")):
        return u
    if unit_kind(u) is not None and unit_kind(u) != kind:
        raise NotUnderstood(f"{rest.strip()!r} is not a unit of {kind}")
    own = [s for s in [*UNIT_SPELLINGS, *_UNIT_ALIASES] if unit_kind(_UNIT_ALIASES.get(s, s)) == kind and len(s) >= 4]
    hit = process.extractOne(u, own, scorer=_SIM, score_cutoff=FUZZY_MIN) if len(u) >= 4 else None
    if hit is None:
        raise NotUnderstood(f"no unit of {kind} in {rest.strip()!r}" if u else f"a {kind} without its unit")
    return _UNIT_ALIASES.get(hit[0], hit[0])


def quantity(text: str, kind: QuantityKind) -> float:
    """The value of a quantity span in the canonical unit of ``kind`` (mL, s, RPM, °C). Raises NotUnderstood
    when the span holds no number, no unit, or a unit of another kind."""
    t = text.lower().replace("−", "-").replace("½", ".5").replace("~", " ")
    t = re.sub(r"(?<=[a-z])(?=[°º])", " ", t)
    t = re.sub(r"^(?:about|approx\.?|approximately|roughly|around|some|for|at|to|of|a period of)\s+", "", t)
    m = _NUMBER.search(t)
    if m is not None:
        value = float(m.group(2).replace(",", "."))
        value = -value if m.group(1) in ("-", "−") else value
        rest = t[m.end():]
        if re.match(r"\s+and a half\b", rest):
            value, rest = value + 0.5, re.sub(r"^\s+and a half", "", rest)
    else:
        toks = re.sub(r"(?<=[a-z])-(?=[a-z])", " ", t).split()
        sign = -1.0 if toks[:1] == ["minus"] else 1.0
        toks = toks[1:] if sign < 0 else toks
        got = _word_number(toks)
        if got is None:
            raise NotUnderstood(f"no number in {text!r}")
        value, n = sign * got[0], got[1]
        rest = " ".join(toks[n:])
    return round(parse_quantity(f"{format_number(value)} {_unit(rest, kind)}", kind), 6)


def _kind(word: str) -> str | None:
    if word in KIND_WORDS:
        return KIND_WORDS[word]
    hit = process.extractOne(word, list(KIND_WORDS), scorer=_SIM, score_cutoff=FUZZY_MIN) if len(word) >= 4 else None
    return KIND_WORDS[hit[0]] if hit else None


_ID = re.compile(r"([a-z]+)(?:[\s_\-#]+|_)\(?([a-d])\)?(?![a-z])")


def object_id(text: str, inventory: Sequence[InventoryItem], focus: str | None) -> str:
    """The inventory id an object span names: "beaker_A", "Beaker-A", "the beakr a"; a pronoun or "the same
    flask" is ``focus``; "the flask" is the one flask of the inventory. Raises GenerationError
    (``unknown_object``) for an id the inventory lacks, AmbiguousObject, NotUnderstood."""
    t = text.lower().replace("erlenmeyer flask", "flask").replace("test tube", "tube")
    ids = {i.id for i in inventory}
    m = _ID.search(t)
    if m is not None and m.group(1) not in PRONOUNS | {"the", "of", "a", "an", "with", "to", "and"}:
        k = _kind(m.group(1))
        if k is None:
            raise NotUnderstood(f"{text!r}: {m.group(1)!r} is no kind of labware")
        oid = f"{k}_{m.group(2).upper()}"
        if oid not in ids:
            raise GenerationError("unknown_object", f"{oid} is not in the inventory", object_id=oid)
        return oid
    toks = re.findall(r"[a-z]+", t)
    kinds = [k for k in map(_kind, toks) if k is not None]
    if any(w in PRONOUNS for w in toks) or not kinds and toks in (["it"], ["them"]):
        if focus is None:
            raise NotUnderstood(f"{text!r} refers to nothing named before it")
        if kinds and focus.rsplit("_", 1)[0] != kinds[-1]:
            raise NotUnderstood(f"{text!r} is not the {focus} named before it")
        return focus
    if not kinds:
        raise NotUnderstood(f"{text!r} names no object")
    kind = kinds[-1]
    cands = sorted(i.id for i in inventory if i.kind == kind)
    if len(cands) == 1:
        return cands[0]
    if focus is not None and focus in cands:
        return focus
    if not cands:
        raise GenerationError("unknown_object", f"there is no {kind} in the inventory")
    raise AmbiguousObject(f"{text!r} could be {' or '.join(cands)}", text, kind, cands)


_CELL_WORDS = {w: n for w, n in _SMALL.items() if 1 <= n <= 12}


def place(text: str) -> str:
    """The place a place span names: ``G1``..``G12`` ("G4", "cell 4", "position #4", "grid cell four"), a
    station ("the stir plate" -> ``stirrer``, "the balance" -> ``scale``) or a corner ("the back left corner"
    -> ``G9``). Raises NotUnderstood for a cell outside 1..12 or a phrase that names no place."""
    t = text.lower()
    m = re.search(r"(?<![\d.])(\d{1,3})(?![\d.])", t)
    toks = re.findall(r"[a-z]+", t)
    n = int(m.group(1)) if m else next((_CELL_WORDS[w] for w in toks if w in _CELL_WORDS), None)
    if n is not None:
        if not 1 <= n <= 12:
            raise NotUnderstood(f"there is no grid cell G{n}: cells are G1..G12")
        return f"G{n}"
    row = next((ROW_WORDS[w] for w in toks if w in ROW_WORDS), None)
    side = next((w for w in toks if w in ("left", "right")), None)
    if row and side:
        return CORNERS[(row, side)]
    if row or side:
        raise NotUnderstood(f"{text!r} is not one corner: say front/back and left/right")
    phrase = " ".join(w for w in toks if w not in ("the", "a", "an", "on", "onto", "to"))
    if phrase in STATIONS:
        return STATIONS[phrase]
    hit = process.extractOne(phrase, list(STATIONS), scorer=_SIM, score_cutoff=FUZZY_MIN) if len(phrase) >= 5 else None
    if hit is None:
        raise NotUnderstood(f"{text!r} names no place")
    return STATIONS[hit[0]]


def reagent(text: str) -> str:
    """The reagent a reagent span names, as a protocol writes it ("EtOH" -> "ethanol", "deionised water" ->
    "water", "ethnol" -> "ethanol"). Raises NotUnderstood for a name the module does not know (a protocol
    never gets a reagent made up from stray words)."""
    toks = [_ABBREV.get(w, w) for w in re.findall(r"[a-z0-9][a-z0-9\-]*", text.lower())
            if w not in ("the", "some", "of", "a", "an")]
    name = canonical_reagent(toks) if toks else None
    if name in _KNOWN_REAGENTS:
        return name
    hit = process.extractOne(name or "", _KNOWN_REAGENTS, scorer=_SIM, score_cutoff=FUZZY_MIN) \
        if name and len(name) >= 5 else None
    if hit is None:
        raise NotUnderstood(f"{text!r} is not a reagent the module knows")
    return str(hit[0])
