"""Text normalisation for the structured parser: number words to digits, quantity spellings to one form
(also stopwatch times "00:02:30", "2m30s", scientific notation "1.5e1 mL", "60 oC", "600 rev min-1"), role
nouns before an id dropped ("the donor vessel beaker_A" -> "beaker_A"). Written notation (key-value records,
titles, "1′30″", decimal commas, "row 2, column 3", arrows) goes through ``notation`` first.

    normalise("stir it for half a minute at three hundred rpm")
    # -> "stir it for 30 s at 300 rpm"
"""

from __future__ import annotations

import re

from services.llm.notation import arrows, rewrite_notation, rewrite_phrases

_SMALL = {
    "zero": 0, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8,
    "nine": 9, "ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13, "fourteen": 14, "fifteen": 15,
    "sixteen": 16, "seventeen": 17, "eighteen": 18, "nineteen": 19,
}
_TENS = {"twenty": 20, "thirty": 30, "forty": 40, "fifty": 50, "sixty": 60, "seventy": 70, "eighty": 80, "ninety": 90}
_NUMBER_RUN = re.compile(
    rf"\b(?:{'|'.join(_TENS)}|{'|'.join(_SMALL)})(?:[\s-]+(?:{'|'.join(_TENS)}|{'|'.join(_SMALL)}|hundred|thousand|and))*\b"
)

_TIME_UNIT = r"(?:seconds?|secs?|minutes?|mins?|hours?|hrs?)"
_VOL_UNIT = r"(?:milliliters?|millilitres?|mls?|ml|cc|cm3|cm³|liters?|litres?|microlit(?:er|re)s?|[uµμ]l)"


def _words_to_number(run: str) -> str:
    """"three hundred and twenty five" -> "325"; leaves a trailing "and" in place."""
    total, current = 0, 0
    tokens = re.split(r"[\s-]+", run.strip())
    trailing_and = tokens and tokens[-1] == "and"
    for tok in tokens:
        if tok in _SMALL:
            current += _SMALL[tok]
        elif tok in _TENS:
            current += _TENS[tok]
        elif tok == "hundred":
            current = max(current, 1) * 100
        elif tok == "thousand":
            total += max(current, 1) * 1000
            current = 0
    total += current
    return str(total) + (" and" if trailing_and else "")


ID_KINDS: dict[str, str] = {
    "erlenmeyer flask": "flask", "erlenmeyer": "flask", "test tube": "tube", "beaker": "beaker", "flask": "flask",
    "tube": "tube", "vial": "vial", "bottle": "bottle", "box": "box",
}
"""Words that name a labware kind, longest first when matched (ids are ``<kind>_<A-D>``)."""
_KINDS_RE = "|".join(sorted(ID_KINDS, key=len, reverse=True))
# "beaker A", "Beaker-a", "flask #B", "test tube C" -> "beaker_A" ...; a lower-case letter after a space
# counts only where an article "a" cannot stand (before punctuation, a connective or a preposition), so
# "give the beaker a stir" keeps its article (the upper-case branch is case-sensitive for that reason).
_ID = re.compile(
    rf"\b(?P<k>{_KINDS_RE})(?:[ _-]?#?(?P<up>(?-i:[A-D]))\b|\s*\((?P<par>[a-dA-D])\)|[_-](?P<lo>[a-dA-D])\b|\s(?P<lo2>[a-d])"
    r"(?=\s*(?:$|[,.;:!?)]|\b(?:and|then|to|into|in|onto|on|for|at|with|from|before|after|until)\b)))",
    re.IGNORECASE,
)


def _id_sub(m: re.Match[str]) -> str:
    letter = (m.group("up") or m.group("par") or m.group("lo") or m.group("lo2")).upper()
    return f"{ID_KINDS[m.group('k').lower()]}_{letter}"


# Unit spellings folded to one form before slot extraction: "revs per minute" -> "rpm", "degC" -> "°c".
_UNIT_FOLDS: tuple[tuple[str, str], ...] = (
    (r"\b(?:revs?|revolutions?|rotations?|turns?|cycles?)\s*(?:per|/|a|an|each|every)\s*(?:minute|min)\b", "rpm"),
    (r"\br\.\s?p\.\s?m\b\.?|\br\.?\s?p\.?\s?m\b|\br/min\b", "rpm"),  # "rpm." keeps its full stop
    (r"(\d)\s*(?:°|º|\bdeg(?:ree)?s?\.?)\s*(?:c\b|celsius\b|centigrade\b)", r"\1 °c"),
    (r"(\d)\s*(?:°|º|\bdeg(?:ree)?s?\.?)\s*(?:f\b|fahrenheit\b)", r"\1 °f"),
    (r"(\d)\s*(?:celsius|centigrade)\b", r"\1 °c"),
    (r"(\d)\s*(?:fahrenheit)\b", r"\1 °f"),
    (r"(\d)\s*(?:kelvin)\b", r"\1 k"),
    (r"(\d)\s*(?:°|º|\bdeg(?:ree)?s?\b\.?)(?!\s*[cf]\b)", r"\1 °c"),
)


_COMPOUND_TIME = re.compile(
    r"\b(?:(?P<h>\d+(?:\.\d+)?)\s*(?:hours?|hrs?|h)\b,?\s*(?:and\s+)?)?(?:(?P<m>\d+(?:\.\d+)?)\s*(?:minutes?|mins?)\b"
    r",?\s*(?:and\s+)?)?(?P<s>\d+(?:\.\d+)?)\s*(?:seconds?|secs?|s)\b"
)


def _compound_time(m: re.Match[str]) -> str:
    """"1 min 30 s", "2 minutes and 5 seconds" -> one time in seconds; a lone "30 s" is left alone."""
    if m.group("h") is None and m.group("m") is None:
        return m.group(0)
    total = float(m.group("h") or 0) * 3600 + float(m.group("m") or 0) * 60 + float(m.group("s"))
    return f"{total:g} s"


_POLITE = re.compile(r",?\s*\b(?:(?:many )?thanks(?: a lot| very much| so much| in advance)?|thank you(?: very much)?"
                     r"|cheers|please)\b[!]*|(?:^|(?<=[\s.!]))ta[.!]*\s*$", re.IGNORECASE)
"""Politeness and sign-offs ("Thanks a lot.", "Cheers.", a final "Ta."): they carry nothing."""
_LINE = re.compile(r"\s*(?:\n|^)\s*(?:[-*•·–]\s+)?")
"""A line break, with a bullet ("- ", "* ", "• ") after it: one list item per line, a separator like ";"."""
_HAS_CONTENT = re.compile(rf"\d\s*[a-zµμ°]|_[A-D]\b|\b(?:{_KINDS_RE}|it|them)\b")
_PREFIX = re.compile(r"(^|[.;!?]\s*)([^.;!?:]*):(?!\d)")
"""A heading before a colon ("Quick one:", "For today's run:"): dropped when it names nothing (no quantity,
object or pronoun); "flask_B: 5 mL water" and "6 mL: beaker_A -> flask_B" keep theirs."""


_CLOCK = re.compile(r"(?<![\d:.])(\d{1,2}):([0-5]\d):([0-5]\d)(?![\d:])")
"""A stopwatch reading "hh:mm:ss" ("for 00:02:30"): a duration."""
_CLOCK_UNIT = re.compile(r"(?<![\d:.])(\d{1,3}):([0-5]\d)\s*(min(?:ute)?s?|h(?:ours?|rs?)?)\b")
""""2:30 min" (minutes and seconds) or "1:15 h" (hours and minutes); a bare "2:30" (a time of day?) is left."""
_SCI = re.compile(r"(?<![\w.])(\d+(?:\.\d+)?)\s*(?:[eE]([+-]?\d{1,2})|[x×]\s*10\s*\^\s*([+-]?\d{1,2}))"
                  r"(?=\s*[a-zA-Zµμ°℃])")
"""Scientific notation before a unit: "1.5e1 mL", "1.5 x 10^1 mL" -> 15 mL."""
_PER_MINUTE = re.compile(r"(\d)\s*(?:(?:revs?|revolutions?|rotations?|turns?|r)\s*[·.*/]?\s*)?"
                         r"min\s*(?:\^\s*)?(?:-\s*1|−\s*1|⁻\s*¹)(?![\d])")
"""A rate per minute ("600 rev min-1", "300 min^-1", "500 rev·min⁻¹"): a stirring speed."""
_ROLE = re.compile(rf"\b(?:the\s+)?(?:(?:source|donor|receiving|receiver|target|destination|reaction)\s+)?"
                   rf"(?:vessel|container|reactor)\s+(?=(?:{'|'.join(sorted(set(ID_KINDS.values())))})_[A-Z]\b)"
                   rf"|\b(?:the\s+)?(?:source|donor|receiver|target|destination)\s+"
                   rf"(?=(?:{'|'.join(sorted(set(ID_KINDS.values())))})_[A-Z]\b)")
"""A role or class noun before an id ("from the donor vessel beaker_A", "into receiver flask_B"): the id says it."""


def _clock(m: re.Match[str]) -> str:
    return f"{int(m.group(1)) * 3600 + int(m.group(2)) * 60 + int(m.group(3))} s"


def _clock_unit(m: re.Match[str]) -> str:
    big = 3600 if m.group(3).startswith("h") else 60
    return f"{int(m.group(1)) * big + int(m.group(2)) * big // 60} s"


def _sci(m: re.Match[str]) -> str:
    exp = int(m.group(2) if m.group(2) is not None else m.group(3))
    return f"{round(float(m.group(1)) * 10.0 ** exp, 9):g}"


def _heading(m: re.Match[str]) -> str:
    return m.group(0) if _HAS_CONTENT.search(m.group(2)) else m.group(1) + " ; "


def normalise(text: str) -> str:
    """Lower-case, ids in canonical form (``beaker_A``), digits for number words, fractions of units
    resolved, unit spellings tightened. Ids keep their upper-case letter, everything else is lower. Line
    breaks (and their bullets) become ";", arrows words ("beaker_A -> flask_B": "to"; "flask_B <- 5 mL
    water": "receives"), a heading that names nothing before a colon is dropped."""
    t = rewrite_notation(text)
    t = _CLOCK_UNIT.sub(_clock_unit, _CLOCK.sub(_clock, t.strip()))
    t = _SCI.sub(_sci, t)
    # "2m30s", "for 7m": minutes written tight against the number (lower-case m only: "3M" is a molarity)
    t = re.sub(r"\b(\d+)m(\d+)s\b", r"\1 min \2 s", t)
    t = re.sub(r"(?<![\w.])(\d+(?:\.\d+)?)m\b(?!\.\d)", r"\1 min", t)
    t = arrows(t)
    t = re.sub(r"\s*(?:<-|←)\s*", " receives ", t)
    t = _LINE.sub(lambda m: " ; " if m.start() > 0 else "", t)
    t = _ID.sub(_id_sub, t)
    t = _POLITE.sub("", t)
    t = _ROLE.sub("", t)
    t = re.sub(r"(?<![A-Za-z_])([A-Za-z]+)", lambda m: m.group(1).lower(), t)
    t = re.sub(r"\b(should|must|shall|will|would|can|could|is|are|gets?|needs? to|has to|have to) then\b", r"\1", t)
    t = re.sub(r"(\d)\s*([½¼¾])", lambda m: m.group(1) + {"½": ".5", "¼": ".25", "¾": ".75"}[m.group(2)], t)
    t = t.replace("½", "0.5").replace("¼", "0.25").replace("¾", "0.75")
    t = re.sub(r"\bsat(?:d)?\.(?=\s)", "saturated", t)
    t = re.sub(r"\bsoln\.(?=\s|$|[,;)])", "solution", t)
    t = re.sub(r"\(\s*(?:rinse |wash |cleaning )?solvent\s*[:=-]\s*", "(", t)  # "(solvent: acetone)" -> "(acetone)"
    t = re.sub(r"\bno\.\s*(?=\d)", "number ", t)  # "cell no. 9"  # "sat. brine": an abbreviation, not a sentence end
    t = t.replace("℃", " °c").replace("°", " °").replace("º", " °")
    t = re.sub(r"(\d)\s*o\s?c\b", r"\1 °c", t)  # "60 oC": a letter o typed for the degree sign
    t = _PER_MINUTE.sub(r"\1 rpm", t)
    t = re.sub(r"(\d),(\d{3})\b", r"\1\2", t)
    t = _NUMBER_RUN.sub(lambda m: _words_to_number(m.group(0)), t)
    t = re.sub(r"\bhalf (?:a|an) (" + _TIME_UNIT + r"|" + _VOL_UNIT + r")\b", r"0.5 \1", t)
    t = re.sub(r"\b(?:a )?quarter of (?:a|an) (" + _TIME_UNIT + r")\b", r"0.25 \1", t)
    t = re.sub(r"\b(?:a|an|one) (" + _TIME_UNIT + r"|" + _VOL_UNIT + r") and a half\b", r"1.5 \1", t)
    t = re.sub(r"\b(\d+) and a half (" + _TIME_UNIT + r"|" + _VOL_UNIT + r")\b", r"\1.5 \2", t)
    t = re.sub(r"\b(\d+) (" + _TIME_UNIT + r"|" + _VOL_UNIT + r") and a half\b", r"\1.5 \2", t)
    t = re.sub(r"\ba (hundred|thousand)\b", r"1 \1", t)
    t = re.sub(r"\b1 hundred\b", "100", t)
    t = re.sub(r"\b1 thousand\b", "1000", t)
    t = re.sub(r"\ba couple of\b", "2", t)
    t = re.sub(r"\ba dozen\b", "12", t)
    # "a minute" is 1 min, "in a second step" is an ordinal
    t = re.sub(r"\b(?:a|an|one) (second|minute|hour|milliliter|millilitre|liter|litre)\b(?!\s+(?:step|stage|time|round|"
               r"portion|part|phase|run|wash|rinse|addition|one|flask|beaker|tube|bottle|vial|box)\b)", r"1 \1", t)
    t = re.sub(r"(\d)-(" + _TIME_UNIT + r"|" + _VOL_UNIT + r")\b", r"\1 \2", t)
    for pat, rep in _UNIT_FOLDS:
        t = re.sub(pat, rep, t)
    t = _COMPOUND_TIME.sub(_compound_time, t)
    t = _PREFIX.sub(_heading, t)
    return re.sub(r"[ \t]+", " ", rewrite_phrases(t))
