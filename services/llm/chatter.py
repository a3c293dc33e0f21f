"""Conversational normalisation for the structured parser, on ``nlnorm.normalise``d text (issue 6, the chatty split).

Chatty requests carry words that name no slot but confuse slot extraction. This pass, run between
``normalise`` and ``slots.split_clauses``, rewrites them into the plain form the parser reads:

- self-corrections keep the last value: "6, sorry, 7 ml", "7 ml, actually make that 8 ml", "6... no, 8 ml",
  "4 - scratch that - 6 °c", "11 cc (correction: 9 cc)" -> "7 ml", "8 ml", "8 ml", "6 °c", "9 cc"; "2 ml of water,
  erm, 3 ml" -> "3 ml of water"; a correction in a clause of its own ("; actually, make it 4 ml", ". oh wait, g10,
  sorry") replaces the last quantity of its kind, or the last place; "into flask_B - no, sorry, into tube_A" and
  "to beaker_C, i mean beaker_A" keep the second object;
- a quantity restated in other units is one quantity: "900 s, i.e. 15 minutes", "360 s (that's 6 minutes)",
  "about 0.5 minutes - exactly 30 s" (only where both name the same kind of quantity and the same value);
- negated alternatives are dropped: "flask_B (not flask_C)", "flask_B - not flask_C -", "flask_B rather
  than flask_C", "not flask_C, flask_B", ", not to flask_C" -> "flask_B"; a sentence that only names an object
  named before is an echo and dropped, one that names a new object is the topic of the next ("now, beaker_A.");
- request frames and hedges go: "it would be great if you could", "what i'd like is for you to", "the plan is
  to", "you'll want to", "if it's not too much trouble", "basically", "maybe", "just"; so do sign-offs ("that's
  all"); a lone dash between clauses is a separator (a pair of dashes is a parenthesis);
- back references the number pass turned into digits ("the same 1", "that 1") become "it"; "the flask from
  before" is "the flask" (no source); "what's in X" is X ("5 ml of what's in X to go into Y": a pour); "and the
  same again into X" is the previous step on X; resumptive "in it" ("should end up with 5 ml of water in it") goes;
- "a bit of"/"a splash of" after "with"/"using" goes, and "(use X)" is "with X".

    converse("pour 6, sorry, 7 ml out of it into flask_A (not flask_B)")
    # -> "pour 7 ml out of it into flask_A"
"""

from __future__ import annotations

import math
import re

from services.llm.slots import PLACE, QUANT
from services.llm.units import parse_quantity, unit_kind

_ID = r"(?:beaker|flask|tube|vial|bottle|box)_[A-D]\b"
_NUM = r"(?<![\w.])\d+(?:\.\d+)?"
_Q = QUANT.pattern.replace("(?P<n>", "(?:").replace("(?P<u>", "(?:")  # unnamed, to use it twice
_FIX = (r"(?:sorry|no wait|wait|no|nope|oops|whoops|er|erm|um|uh|actually(?:,? make (?:that|it))?|make (?:that|it)"
        r"|correction|scratch that|strike that|i mean|i meant|rather|or rather|my bad|my mistake)")
_SEP = r"\s*(?:,|-|–|—|\.\.\.|…|\()?\s*"
_MARKS = rf"(?:\b{_FIX}\b[\s,:!.…-]*)+"
_CORRECTION = re.compile(rf"{_NUM}(?P<u>\s*[a-z°µμ/]+\b)?(?P<w>(?:\s+(?!{_FIX}\b)[a-z]+){{0,2}}){_SEP}{_MARKS}"
                         rf"(?P<b>\d+(?:\.\d+)?)(?P<bu>\s*[a-z°µμ/]+\b)?")
"""A value followed by a correction marker and another value ("2 ml of water, erm, 3 ml"): the second value, with
the first one's unit and words where it has none of its own ("3 ml of water")."""
_PREP = r"(?:into|to|onto|in|from|out of)\s+"
_ID_FIX = re.compile(rf"(?P<p>{_PREP})?{_ID}{_SEP}{_MARKS}(?=(?P<q>{_PREP})?{_ID})")
"""An object named, then corrected ("into beaker_C - no, sorry, into beaker_A"): the second one is meant."""
_LATE_MARK = r"(?:oh|actually|sorry|oops|no|wait|not\s+\d+(?:\.\d+)?(?:\s*[a-z°µμ]+)?)\b[,\s]*"
_LATE_FIX = re.compile(rf"\s*[;,.—–-]\s*(?:(?:{_LATE_MARK})+(?:(?:make (?:it|that)|change (?:it|that) to|i meant?)\s+)?"
                       rf"|(?:{_LATE_MARK})*(?:make (?:it|that)|change (?:it|that) to|i meant?)\s+)"
                       rf"(?P<fix>{_Q}|{PLACE.pattern})\s*,?\s*(?:actually|instead|please|sorry)?\s*(?=[.;!?]|$)")
"""A correction in a sentence of its own ("add 2 ml of acetone; actually, make it 4 ml"): the last value of that
kind before it is the one corrected."""
_AGAIN = re.compile(rf"\b(?:(?:do|repeat)\s+)?(?:the same(?: thing)?(?: again)?|that again|this again|(?<=repeat )"
                    rf"(?:that|this|it))\s+(?:for|with|to|into|in|on|onto)\s+(?={_ID})")
""""..., and the same again into flask_B": the previous step on another object (the parser's gapping)."""
_ECHO = re.compile(rf"(?:^|(?<=[.;!?]))\s*(?:now,?\s*)?(?P<id>{_ID})\s*(?:[.!?]+|(?=;)|$)")
"""A sentence that only names an object: an echo where it was named before ("... for 1 minute? not flask_B,
tube_A."), else the topic of the next one ("now, beaker_A. stir it for 6 s")."""
_DASH = re.compile(r"\s+[-–—]\s+(?![\d.])")
"""A lone dash between clauses ("give it a wash - the same vessel then gets 4 ml"); a pair is a parenthesis, and
one before a value ("vortex tube_D - 9 s") gives the clause its slot."""
_PAREN_FIX = re.compile(rf"(?P<a>{_Q})\s*\(\s*{_FIX}\s*[:,-]?\s*(?P<b>{_Q})\s*\)")
_NOT_PREP = r"(?:(?:into|to|onto|in|on|from|out of|with)\s+)?"
_NEGATED = re.compile(
    rf"\s*[-–(]?\s*\bnot\s+{_NOT_PREP}{_ID}\s*!*\s*(?:,|\bbut\b)\s*(?={_NOT_PREP}{_ID})"
    rf"|\s*\(\s*(?:not|rather than|instead of)\s+{_NOT_PREP}{_ID}\s*!*\s*\)"
    rf"|\s*[-–]\s*(?:not|rather than|instead of)\s+{_NOT_PREP}{_ID}\s*!*\s*(?:[-–]|(?=[,.;]|$))"
    rf"|,?\s+(?:rather than|instead of|as opposed to)\s+{_NOT_PREP}{_ID}(?:\s*,(?=\s))?"
    rf"|,?\s+(?:(?:but|and) )?not\s+{_NOT_PREP}{_ID}\s*!*(?:\s*,(?=\s))?"
)
_RESTATE = re.compile(
    rf"(?P<a>{_Q})(?P<sep>\s*(?:,\s*)?(?:i\.e\.,?|ie,?|that is,?|that's|so|aka|or|in other words,?|which is|=)\s+"
    rf"|\s*\(\s*(?:i\.e\.,?\s*|that's\s+|that is\s+|=\s*|or\s+|so\s+)?)(?P<b>{_Q})(?P<close>\s*\))?")
_ABOUT = re.compile(rf"\b(?:about|around|roughly|approximately|approx\.?|~)\s*(?P<a>{_Q})\s*[-–,]\s*"
                    rf"(?:exactly|precisely|so|well,? exactly)\s+(?P<b>{_Q})")
_FRAMES = re.compile(
    r"\b(?:it(?: would|'d) be (?:great|nice|good|lovely|ideal|helpful|best|perfect) if you could"
    r"|what (?:i'd|i would|we'd|we would) like is for you to|what (?:i|we) (?:want|need) is for you to"
    r"|(?:i|we)(?:'d| would)? (?:like|want|need) you to|(?:i|we)(?:'d| would) appreciate it if you(?: could| would|'d)"
    r"|(?:would|will|could|is) it be (?:possible|ok|okay|alright|feasible) (?:for you )?to"
    r"|is it (?:possible|ok|okay|alright) (?:for you )?to"
    r"|it(?:'s| is| would be|'d be| might be| will be) (?:important|best|good|wise|a good idea|necessary|time) to"
    r"|if (?:it's|it is) not too much (?:trouble|bother)|if (?:it's|it is) (?:ok|okay|alright|possible)"
    r"|when(?:ever)? you (?:get|have) (?:a|1) (?:chance|moment|sec|second|minute)|when(?:ever)? you can"
    r"|(?:i'm|i am|we're|we are) going to need you to|(?:i'll|we'll) need you to|do me a favou?r and"
    r"|(?:i was|i'm) wondering if you could|any chance you could|be so kind as to|(?:please )?make sure (?:to|you)"
    r"|(?:please )?(?:remember|don't forget|do not forget) to|you'll want to|you will want to|you'd better"
    r"|(?:you|we) (?:need|have|ought) to|let's|the (?:plan|idea|goal|next thing) is to"
    r"|if you (?:could|would|can|don't mind|wouldn't mind)\b,?"
    r"|basically|actually|maybe|perhaps|probably|ideally|simply|just|kindly|go ahead and|first things first"
    r"|let me think(?:\.\.\.|…)?|(?:could|can|would) you(?: please)?(?: mind)?|(?:do|would) you mind"
    r"|on the nose|a total of|um|uh|erm)\b[,]?\s*")
_OPENER = re.compile(r"(^|[.;!?]\s+)(?:hey|hi|hello|okay so|ok so|so|okay|ok|alright|right|hmm+)\b(?!\s+that\b|-)"
                     r"\s*[,!\-–]*\s*")
_SIGNOFF = re.compile(r"[,.;!?]?\s*\b(?:that's all|that is all|that's it|appreciate it|much appreciated)\b[.!]*"
                      r"(?=\s*(?:$|[.;!?]))")
_BACKREF = re.compile(r"\b(?:the same|that|this)\s+1\b(?!\.\d)")
_FROM_BEFORE = re.compile(r"\s+(?:from before|from earlier|from above|from the last step|from the previous step"
                          r"|(?:i|we) (?:mentioned|used) (?:before|earlier|above))\b")
_WHATS_IN = re.compile(r"\b(?:of\s+)?(?:what's|what is|whatever is|whatever's|the stuff|the liquid that is) in\s+"
                       rf"(?={_ID}|the\s|it\b)")
_SOLVENT_AMOUNT = re.compile(r"\b(with|using)\s+(?:a (?:little )?bit of|a splash of|a dash of|a drop of|a touch of"
                             r"|a little)\s+")
_IN_IT = re.compile(r"\b(end up with|ends up with|have|has|contain|contains)\b((?:[^.;,]|\.(?=\d))*?)\s+in (?:it|there)\b")
"""Resumptive "in it" ("flask_B should end up with 5 ml of water in it"): the subject again, not a destination."""
_USE = re.compile(r"\(\s*(?:use|using|with)\s+([^()]*)\)")


def _value(q: re.Match[str]) -> tuple[str, float] | None:
    u = "°c" if q.group("u") in ("degrees", "degree") else q.group("u")
    kind = unit_kind(u)
    return (kind, parse_quantity(f"{q.group('n')} {u}", kind)) if kind is not None else None


def _same(a: str, b: str) -> bool:
    """Whether quantity texts ``a`` and ``b`` are one quantity in two spellings ("900 s", "0.25 hour")."""
    qa, qb = QUANT.fullmatch(a.strip()), QUANT.fullmatch(b.strip())
    if qa is None or qb is None:
        return False
    va, vb = _value(qa), _value(qb)
    return va is not None and vb is not None and va[0] == vb[0] and math.isclose(va[1], vb[1], abs_tol=1e-6)


def _restate(m: re.Match[str]) -> str:
    return m.group("a") if _same(m.group("a"), m.group("b")) and (
        m.group("close") is not None or "(" not in m.group("sep")) else m.group(0)


def _about(m: re.Match[str]) -> str:
    return m.group("b") if _same(m.group("a"), m.group("b")) else m.group(0)


def _correct(m: re.Match[str]) -> str:
    unit = m.group("bu") or m.group("u") or ""
    rest = m.string[m.end():]
    words = m.group("w") if m.group("w") and not rest.startswith(m.group("w")) else ""
    return m.group("b") + unit + words


def _late_fix(t: str) -> str:
    """``_LATE_FIX`` applied: the corrected value replaces the last one of its kind (a quantity or a place)."""
    while (m := _LATE_FIX.search(t)) is not None:
        new = m.group("fix").strip()
        if (b := QUANT.fullmatch(new)) is not None:
            kind = _value(b)
            before = [q for q in QUANT.finditer(t, 0, m.start())
                      if kind is not None and (v := _value(q)) is not None and v[0] == kind[0]]
        else:
            before = list(PLACE.finditer(t, 0, m.start()))
        if not before:
            return t
        a = before[-1]
        t = t[: a.start()] + new + t[a.end(): m.start()] + t[m.end():]
    return t


def _id_fix(m: re.Match[str]) -> str:
    return "" if m.group("q") or not m.group("p") else m.group("p")


def converse(t: str) -> str:
    """``t`` (normalised) with corrections, restatements, negated alternatives, request frames, hedges and
    sign-offs resolved or dropped. See the module docstring."""
    t = _USE.sub(r" with \1", t)
    t = _PAREN_FIX.sub(lambda m: m.group("b"), t)
    t = re.sub(r"\babout\s*-\s*no,?\s*exactly\s*-\s*", "", t)
    t = _CORRECTION.sub(_correct, t)
    t = _late_fix(t)
    t = _ID_FIX.sub(_id_fix, t)
    t = _ABOUT.sub(_about, t)
    t = _RESTATE.sub(_restate, t)
    t = _NEGATED.sub(" ", t)
    t = _ECHO.sub(lambda m: "" if t.find(m.group("id")) < m.start() else f" as for {m.group('id')} ;", t)
    t = _AGAIN.sub("", t)
    t = _FRAMES.sub("", t)
    t = _OPENER.sub(r"\1", t)
    t = _SIGNOFF.sub(".", t)
    t = _BACKREF.sub(lambda m: m.group(0) if QUANT.match(t, m.end() - 1) else " it", t)
    t = _FROM_BEFORE.sub("", t)
    t = _WHATS_IN.sub("from ", t)
    t = _IN_IT.sub(r"\1\2", t)
    t = _SOLVENT_AMOUNT.sub(r"\1 ", t)
    t = ".".join(_DASH.sub(" ; ", x) if len(_DASH.findall(x)) == 1 else x for x in t.split("."))
    return re.sub(r"[ \t]+", " ", t).strip()
