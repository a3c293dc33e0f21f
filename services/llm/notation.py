"""Written notation the structured parser reads before normalising (issue 6, structures split): key-value records,
title lines, stopwatch and prime times, decimal commas, abbreviation dots, grid cells by row and column.

This pass runs on the raw text, first thing in ``nlnorm.normalise``:

- a record line "Stir | vessel: flask_B | t (s): 20 | rpm: 300" (an operator label, then key-value fields; a unit in
  the key goes to its value) becomes the sentence "stir flask_B for 20 s at 300 rpm";
- the first line of several is a title when it names no object, quantity or verb and every other line does ("Run
  12 - dilution") and goes;
- "1′30″", "1'30\"", "01:30 (mm:ss)" are 90 s; "7,5 mL" is 7.5 mL (a comma between digits before a unit);
- a dot that abbreviates a unit ("20 sec. at 300 rpm", "5 ml. of water") is not a sentence end; nor is the one of
  "abs." or "aq."; "@" is "at"; subscript digits are digits ("H₂O");
- "300 1/min" is a speed, "60 C°" is 60 °C;
- "row 2, column 3" is the cell G7 (models/lab_layout.json: row 1 nearest the arm, four columns from its left),
  and a cell restated that way in brackets ("G7 (row 2, column 3)") is one place;
- a stoichiometry gloss beside a volume ("(5.0 mL, 85.5 mmol)") goes: the volume is the amount.

    rewrite_notation("Stir | vessel: flask_B | t (s): 20")   # -> "stir flask_B for 20 s"
"""

from __future__ import annotations

import re

from services.llm.lexicon import REAGENT_GRADES, REAGENT_NAMES, SOLVENTS, VERBS

_REAGENT_WORD = "|".join(sorted(map(re.escape, {w.split()[0] for w in SOLVENTS | set(REAGENT_NAMES) | REAGENT_GRADES}),
                               key=len, reverse=True))
_VERBS = "|".join(sorted({w for ws in VERBS.values() for w in ws if " " not in w}, key=len, reverse=True))
_ID = r"(?:beaker|flask|tube|vial|bottle|box)[ _-]?[A-Da-d]\b"
_UNIT_DOT = re.compile(r"(?<=[\d½¼¾])(\s*(?:secs?|s|mins?|min|hrs?|h|mls?|mL|ml|cc))\.(?=[ \t]+[a-z@(\d]|\s*[,;)]|[ \t]*\n"
                       rf"|[ \t]+(?i:{_REAGENT_WORD})\b)")
_ABBREV = ((re.compile(r"\babs\.(?=\s)", re.I), "absolute"), (re.compile(r"\baq\.(?=\s)", re.I), "aqueous"))
_PRIME = re.compile(r"(?<![\d:])(\d{1,3})\s*['′]\s*([0-5]\d)\s*(?:\"|″|'')")
_MMSS = re.compile(r"(?<![\d:])(\d{1,3}):([0-5]\d)\s*\(\s*mm:ss\s*\)")
_DECIMAL_COMMA = re.compile(r"(?<![\d,.])(\d+),(\d)(?![\d,])(?=\s*(?:m[lL]|min|s\b|sec|°|h\b|[µμu][lL]|cc|L\b))")
_ROW_COL = re.compile(r"\b(?:the\s+)?(?:(?:cell|position|spot|place|slot)\s+(?:in|at|on)\s+)?row\s+([1-3])\s*[,/]?\s*"
                      r"(?:and\s+)?col(?:umn|\.)?\s+([1-4])\b", re.I)
_GLOSS = re.compile(r"\s*,\s*\d+(?:\.\d+)?\s*(?:mmol|mol|equiv|eq|mg|g)\b\.?(?=\s*\))")
_SUBSCRIPT = str.maketrans("₀₁₂₃₄₅₆₇₈₉", "0123456789")

# record labels -> the verb that opens the sentence (the parser then decides the operator by the slots)
_LABELS = {"add": "add", "addition": "add", "transfer": "transfer", "liquid transfer": "transfer", "stir": "stir",
           "stirring": "stir", "heat": "heat", "cool": "cool", "hold": "keep", "temperature": "keep",
           "thermostat": "keep", "heat/cool": "keep", "clean": "clean", "rinse": "rinse", "cleaning": "clean",
           "move": "move", "relocate": "move", "position": "move"}
_KEYS = {"vessel": "obj", "into": "dst", "target": "dst", "to": "dst", "destination": "dst", "from": "src",
         "source": "src", "object": "obj", "item": "obj", "what": "what", "reagent": "what", "liquid": "what",
         "volume": "vol", "vol": "vol", "vol.": "vol", "v": "vol", "amount": "vol", "time": "time", "duration": "time",
         "t": "time", "speed": "speed", "stirring speed": "speed", "rpm": "speed", "temp": "temp",
         "temperature": "temp", "solvent": "solv", "with": "solv", "place": "dst"}
_FIELD = re.compile(r"^\s*(?P<k>[A-Za-z][A-Za-z. ]*?)\s*(?:\((?P<u>[^()]+)\)\s*)?(?::|=)\s*(?P<v>.+?)\s*$")
_LABEL = re.compile(rf"^\s*(?P<l>{'|'.join(sorted(map(re.escape, _LABELS), key=len, reverse=True))})\s*"
                    r"(?::|\||-|—|–)\s*(?P<f>.+)$", re.I)
_MARK = re.compile(r"^\s*(?:\(?[a-cA-C1-9]\)|\[\d\]|\d/|step\s+\w+:)?\s*", re.I)


def _record(line: str) -> str | None:
    """One key-value record as a sentence, or None when ``line`` is not one (an unknown label, under two fields)."""
    mark = _MARK.match(line)
    m = _LABEL.match(line[mark.end():] if mark else line)  # the step mark goes: one record is one line
    if m is None:
        return None
    raw = m.group("f")
    sep = "|" if "|" in raw else ";" if ";" in raw else ","
    fields: dict[str, str] = {}
    for part in raw.split(sep):
        f = _FIELD.match(part)
        if f is None or f.group("k").strip().lower() not in _KEYS:
            return None
        kind, value = _KEYS[f.group("k").strip().lower()], f.group("v").strip()
        if f.group("k").strip() == "T":
            kind = "temp"  # T is a temperature, t a time (the usual symbols)
        unit = f.group("u") or ("rpm" if f.group("k").strip().lower() == "rpm" else None)
        fields[kind] = f"{value} {unit}" if unit and re.fullmatch(r"[\d.,]+", value) else value
    if len(fields) < 2 and "obj" not in fields:
        return None
    verb = _LABELS[m.group("l").lower()]
    obj = fields.get("obj") or fields.get("dst", "")
    if verb == "add":
        text = f"add {fields.get('vol', '')} of {fields.get('what', '')} to {obj}"
    elif verb == "transfer":
        text = f"transfer {fields.get('vol', '')} from {fields.get('src', '')} to {fields.get('dst', '')}"
    elif verb == "move":
        text = f"move {fields.get('obj') or fields.get('what', '')} to {fields.get('dst', '')}"
    elif verb in ("clean", "rinse"):
        text = f"{verb} {obj}" + (f" with {fields['solv']}" if "solv" in fields else "")
    else:
        text = f"{verb} {obj}" + (f" at {fields['temp']}" if "temp" in fields else "") + (
            f" for {fields['time']}" if "time" in fields else "") + (f" at {fields['speed']}" if "speed" in fields else "")
    return re.sub(r"\s+", " ", text).strip()


def _names(line: str) -> bool:
    """Whether ``line`` names an object id, a quantity with a unit or an operator verb."""
    return re.search(rf"(?i){_ID}|\d\s*(?:m[lL]|s\b|sec|min|°|rpm)|\b(?:{_VERBS})\b", line) is not None


def _cell(m: re.Match[str]) -> str:
    return f"G{(int(m.group(1)) - 1) * 4 + int(m.group(2))}"


def rewrite_notation(text: str) -> str:
    """``text`` with the notations of the module docstring rewritten into plain sentences and units."""
    lines = text.strip().split("\n")
    if len(lines) > 1 and not _names(lines[0]) and all(_names(x) for x in lines[1:]):
        lines = lines[1:]  # a title ("Protocol: dilution", "Run 12 - work-up")
    t = "\n".join(r if (r := _record(x)) is not None else x for x in lines)
    t = t.translate(_SUBSCRIPT)
    t = _PRIME.sub(lambda m: f"{int(m.group(1)) * 60 + int(m.group(2))} s", t)
    t = _MMSS.sub(lambda m: f"{int(m.group(1)) * 60 + int(m.group(2))} s", t)
    t = _DECIMAL_COMMA.sub(r"\1.\2", t)
    t = _UNIT_DOT.sub(r"\1", t)
    for pat, rep in _ABBREV:
        t = pat.sub(rep, t)
    t = t.replace("@", " at ")
    t = re.sub(r"(\d)\s*1/min\b", r"\1 rpm", t)
    t = re.sub(r"(\d)\s*[Cc]°", r"\1 °C", t)
    t = _ROW_COL.sub(_cell, t)
    t = re.sub(r"\b(G\d{1,2})\s*\(\s*\1\s*\)", r"\1", t)
    return _GLOSS.sub("", t)


_ARROW = re.compile(r"\s*(?:->|→|=>|⟶|(?<=\s)>(?=\s))\s*")
_SEGMENT = re.compile(r"[;,.\n]|->|→|=>|⟶|\s>\s")
_OBJECT_ONLY = re.compile(rf"(?i)\s*(?:[-*•·–]\s*|\(?\d+[.)]\s*|\(?[a-z]\)\s*|\[\d\]\s*)?(?:[\w.]+\s+[\w.]+\s*:\s*)?"
                          rf"(?:{_ID}|it|(?:the|that)\s+(?:same\s+)?[a-z]+)\s*(?:\([^()]*\)\s*)?")


def arrows(t: str) -> str:
    """Arrows in ``t`` (before lower-casing): "to" after a bare object, where the arrow says where it or its liquid
    goes ("beaker_A -> flask_B, 5 mL", "box_A → G4", "it -> beaker_C"); else a step separator ("add 5 mL of water to
    beaker_A -> stir it for 20 s", "19 mL hexane into flask_C > a 20 mL portion of acetone into it")."""
    out, pos = "", 0
    for m in _ARROW.finditer(t):
        left = _SEGMENT.split(t[: m.start()])[-1]
        out += t[pos: m.start()] + (" to " if _OBJECT_ONLY.fullmatch(left) else " ; ")
        pos = m.end()
    return out + t[pos:]


_ADVERB = re.compile(r"\s*\b(?:dropwise|portionwise|slowly|carefully|cautiously|gently|gradually|magnetically"
                     r"|continuously|in total)\b")
"""Manner words that change no slot ("add 5 mL of water dropwise", "stir it magnetically")."""
_PORTION = re.compile(r"(\d\s*[a-zµμ]+)\s+(?:portion|aliquot)\s+of\b")
_SOLVENT_WORD = "|".join(sorted(map(re.escape, SOLVENTS), key=len, reverse=True))
_SOLVENT_VERB = re.compile(rf"\b(?:an?\s+)?({_SOLVENT_WORD})[- ](rinse|wash|clean)(?:\s+of)?\s+"
                           r"((?:the (?:same |resulting )?)?[a-z]+(?:_[A-D])?)")
_ONLY = re.compile(r"\b(?:and\s+)?only\s+(then|after|once|when)\b")


def rewrite_phrases(t: str) -> str:
    """Phrases of normalised text ``t`` in the plain form the clause splitter reads: "acetone-rinse X" and "an
    acetone rinse of X" are "rinse X with acetone"; "a 5 mL portion of water" is "5 mL of water"; "and only then",
    "but only after" are "then", "after"; "as soon as" is "once"; manner adverbs go."""
    t = _ADVERB.sub("", t)
    t = _PORTION.sub(r"\1 of", t)
    t = _SOLVENT_VERB.sub(r"\2 \3 with \1", t)
    t = _ONLY.sub(lambda m: ("and " if m.group(1) == "then" else "") + m.group(1), t)
    return re.sub(r"\bas soon as\b", "once", t)
