"""Enumerated steps in running text: "1) ... 2) ...", "(i) ... (ii) ...", "a. ... b. ...", "Step 1 - ...", "#1 ...".

A list is recognised by its first marker (label 1, a or i, where an item can start: the text's start or
after ``;:,.``); the later markers are its next labels in the same format (prefix, brackets, punctuation),
looked for in order wherever a word can start. Requiring the sequence keeps a stray "c." (a unit) or "2."
from splitting a clause. Each marker becomes the separator " ; ".

    split_enumeration("procedure: a) clean tube_A b) flush bottle_B")
    # -> "procedure: ; clean tube_A ; flush bottle_B"
"""

from __future__ import annotations

import re

_LABELS = {"1": [str(i) for i in range(1, 13)], "a": list("abcdefgh"),
           "i": ["i", "ii", "iii", "iv", "v", "vi", "vii", "viii"]}
_FIRST = re.compile(r"(?:^|(?<=[;:,.])|(?<=[;:,.]\s)|(?<=\s[-–]))\s*(?P<pre>step\s+|#)?(?P<open>\()?(?P<lab>1|a|i)"
                    r"(?P<close>\)|\.|:|\s*[-–])?(?=\s)")


def _is_marker(m: re.Match[str]) -> bool:
    """Whether a first-marker candidate is one: punctuation or a prefix ("#1", "step 1"), brackets that close,
    and ":" or "-" only after a digit or a prefix ("a -", "i:" are words)."""
    pre, opened, close = m.group("pre") or "", m.group("open") or "", m.group("close") or ""
    if not (pre or close) or (opened and close != ")"):
        return False
    return close in (")", ".") or m.group("lab") == "1" or bool(pre)


def split_enumeration(t: str) -> str:
    """``t`` (normalised, lower case) with the markers of one enumerated list replaced by " ; "."""
    m = _FIRST.search(t)
    while m is not None and not _is_marker(m):
        m = _FIRST.search(t, m.end())
    if m is None:
        return t
    pre, opened, close = m.group("pre") or "", m.group("open") or "", (m.group("close") or "").strip()
    out, pos = t[: m.start()] + " ; ", m.end()
    for lab in _LABELS[m.group("lab")][1:]:
        pat = (r"(?:(?<=\s)|(?<=[;:,.])|^)" + (re.escape(pre.strip()) + r"\s*" if pre else "") + re.escape(opened)
               + re.escape(lab) + (r"\s*" + re.escape(close) if close in ("-", "–") else re.escape(close)) + r"(?=\s)")
        nxt = next((x for x in re.finditer(pat, t[pos:]) if not _TAKES_NUMBER.search(t[: pos + x.start()])), None)
        if nxt is None:
            break
        out += t[pos: pos + nxt.start()] + " ; "
        pos += nxt.end()
    return out + t[pos:]


_TAKES_NUMBER = re.compile(r"\b(?:cell|grid|position|slot|spot|square|location|site|bay|tile|no\.?|number|g)\s*#?\s*$")
"""A word before a number that makes it a cell ("cell 2.", "no. 3)"), not a list label."""
