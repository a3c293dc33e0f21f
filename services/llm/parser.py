"""The structured parser backend: slot extraction, operator choice and coreference, no model.

An instruction is normalised (``nlnorm``), rid of conversational chatter (``chatter``: corrections, hedges,
negated alternatives) and split into clauses (``slots.split_clauses``); each clause becomes one step:

- operator: decided by the slots the clause has, in this order: a temperature means HeatChill, a stir
  speed Stir, a volume Add (a reagent, no source) or Transfer (a source, or two vessels), a time alone
  Stir, a place Move, an object alone CleanVessel. A lexicon verb (``lexicon.BASE_VERBS``) picks among
  the operators the slots allow; a verb whose operator the slots do not allow is obeyed, so that its
  missing slot is reported ("Stir needs a time"), unless the clause has a quantity that operator has no
  use for ("empty 5 mL from A into B" is a pour). A clause that is only an object and an unknown verb is
  a CleanVessel only with a ``chooser`` (MiniLM) and a named solvent or a verb it confirms; else refused.
- objects: explicit ids ("beaker_A", "flask B"), definite descriptions ("the bottle": the most
  recently mentioned bottle, else the inventory's only bottle, else an error naming the candidates),
  "the same flask"/"that flask", pronouns ("it", "the mixture": the focus of the previous step, i.e.
  where the liquid went or what was handled; before any object, the first one named after it:
  "before stirring it, add 5 mL of water to beaker_A"), "the liquid in beaker_A" (a source);
- a clause that lacks a required slot takes it from the next clause when that one only adds slots
  about the same object ("bring beaker_A to 40 °C and hold it there for 20 s");
- coordination (``coordination``): "add 3 mL of brine and 2 mL of water to flask_B" shares the destination,
  "at the same speed" takes the previous step's value; "add 5 mL of water to A and 3 mL to B" shares the reagent
  (a volume and a destination only, after an Add); "rinse X twice" is the step two times; a Transfer that names
  only its source, with nothing after it to complete it, goes to the focus (the shared subject of "X was heated
  ..., then topped up with 5 mL from Y");
- order: "before stirring X, add Y" opening a sentence puts the Add first; "stir X after adding Y" likewise,
  while "After adding Y, stir X" is already in order.

Every id it outputs is in the inventory; anything it cannot resolve raises GenerationError naming
the words and the candidates. It never produces coordinates.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Protocol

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
from services.llm.backend import AmbiguousObject, GenerationError, MissingValue, NotUnderstood, UnknownVerb
from services.llm.chatter import converse
from services.llm.coordination import inherit_same, retarget, share_destination
from services.llm.lexicon import BASE_VERBS, FUNCTION_WORDS, GENERIC, KIND_WORDS, SOLVENTS
from services.llm.nlnorm import normalise
from services.llm.slots import MENTION, USES, Clause, Mention, PlaceError, fill_slots, split_clauses

__all__ = ["BASE_VERBS", "OperatorChooser", "StructuredParser"]


class _MissingSlot(MissingValue):
    """A clause names an operator but lacks one of its slots (it may come from the next clause).
    ``objects``: the missing slot is an object (a Transfer's destination)."""

    def __init__(self, message: str, operator: str, field: str, known: dict[str, str | float | None], words: str,
                 objects: bool = False) -> None:
        super().__init__(message, operator, field, known, words)
        self.objects = objects


_FIELD = {"volume": "volume_ml", "time": "time_s", "temp": "temp_c"}
"""A quantity slot -> the Step field it fills."""


class OperatorChooser(Protocol):
    """Picks the operator of a clause whose verb the lexicon does not know (services/llm/embed.py)."""

    def choose(self, clause: str, allowed: Sequence[Operator]) -> Operator | None:
        """The best of ``allowed`` for ``clause`` (normalised text), or None when none is close enough."""
        ...

    def confirms(self, phrase: str, op: Operator) -> bool:
        """Whether verb phrase ``phrase`` (objects and solvent removed: "sanitize", "give a wipe-down") clearly
        means ``op`` rather than any other operator."""
        ...


_SRC_BEFORE = re.compile(r"\b(?:from|out of|of)\s+$")
_DST_BEFORE = re.compile(r"\b(?:into|to|in|inside|onto|on)\s+$")
_DESCRIBES = re.compile(r"\s+(?:in|of|from|inside)\s+")  # "the liquid in beaker_A": a description, a source


class StructuredParser:
    """Backend ``parser``: deterministic slot extraction. See the module docstring.

    ``chooser``: consulted where slots allow several operators and no known verb decides, and where a
    clause is only an object with an unknown verb; without one, the slots' order decides and a bare
    object with an unknown verb is refused.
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
        clauses = split_clauses(converse(normalise(text)))
        if not clauses:
            raise GenerationError("invalid_request", f"no instruction found in {text!r}")
        history: list[str] = []  # objects in order of mention
        focus: str | None = None
        ordered: list[tuple[Clause, Step]] = []
        i = 0
        while i < len(clauses):
            c = clauses[i]
            ahead = " ".join(x.text for x in clauses[i + 1:])
            if i + 1 < len(clauses):
                share_destination(c, clauses[i + 1])
            self._slots(c, ids, history, focus, ahead)
            prev = ordered[-1][1] if ordered else None
            inherit_same(c, prev)
            try:
                step = self._step(c, focus, prev)
            except _MissingSlot as e:
                merged = None if i + 1 >= len(clauses) else self._complement(c, clauses[i + 1], ids, history, ahead,
                                                                                e.objects, focus)
                if merged is None and not (e.objects and focus is not None):
                    raise
                if merged is None:
                    step = self._step(c, focus, prev, ellipsis=True)
                else:
                    step = self._step(merged, focus, prev)
                    c = merged
                    i += 1
            if (ordered and isinstance(step, CleanVessel) and isinstance(prev, CleanVessel) and prev.solvent is None
                    and step.solvent is not None and c.gapped):
                # "wash beaker_A and flask_B with acetone": the solvent after the gapped object is both's
                ordered[-1] = (ordered[-1][0], CleanVessel(vessel=prev.vessel, solvent=step.solvent))
            focus = _focus_of(step)
            ordered.append((c, step))
            if re.search(r"\btwice\b", c.text):
                ordered.append((c, step))  # "rinse tube_C twice with acetone": the step two times
            i += 1
        # reorder (resolution above ran in reading order): "Before X, Y" opening a sentence puts Y first;
        # "Y after X" inside one puts X first ("After X, Y" opening a sentence is already in order)
        i = 0
        while i < len(ordered):
            c = ordered[i][0]
            if c.order == "before" and (c.initial or i == 0) and i + 1 < len(ordered):
                ordered[i], ordered[i + 1] = ordered[i + 1], ordered[i]
                i += 2
                continue
            if c.order == "after" and i > 0 and not (c.initial and i + 1 < len(ordered)):
                ordered[i - 1], ordered[i] = ordered[i], ordered[i - 1]
            i += 1
        return [s for _, s in ordered]

    def _complement(self, a: Clause, b: Clause, ids: list[str], history: list[str], ahead: str,
                    objects: bool, focus: str | None) -> Clause | None:
        """``a`` and ``b`` as one clause when ``b`` only adds what ``a`` lacks, with no verb of another operator:
        slots about ``a``'s object ("... and hold it there for 20 s"), or, where ``objects``, the destination ("take
        3 mL out of bottle_A and put it in beaker_B"; "... from bottle_A and into it": ``focus``); else None."""
        if not a.mentions:
            return None
        mark = len(history)
        b = Clause(text=b.text, order=b.order, verbs=list(b.verbs))  # a copy: on refusal ``b`` is read again
        self._slots(b, ids, history, focus if objects and focus else a.mentions[0].obj, ahead,
                    mark=len(history) - len(a.mentions))
        own = {m.obj for m in a.mentions}  # where a destination is missing, "put it in X": "it" is the liquid
        new = [m for m in b.mentions if m.obj not in own and (not objects or m.role == "dst" or m.text != "it")]
        a_ops = {v for v in a.verbs if v} | set(_candidates(a, None))
        if objects:
            a_ops |= {"Add", "Transfer"}  # "take 3 mL out of bottle_A and add it to beaker_B": the pour's destination
        if objects:
            bad = len(new) != 1 or new[0].role != "dst" or bool(b.quantities) or b.place is not None
        else:
            bad = bool(new) or not (b.quantities or b.place)
        if (bad or set(a.quantities) & set(b.quantities) or (a.place and b.place)
                or any(v and v not in a_ops for v in b.verbs)):
            del history[mark:]
            return None
        shift = len(a.text) + 5
        return Clause(text=f"{a.text} and {b.text}", order=a.order, initial=a.initial, verbs=a.verbs + b.verbs,
                      mentions=a.mentions + [Mention(m.start + shift, m.end + shift, m.text, m.obj, m.role)
                                             for m in b.mentions],
                      quantities={**a.quantities, **b.quantities}, place=a.place or b.place,
                      place_text=a.place_text or b.place_text, reagent=a.reagent or b.reagent,
                      solvent=a.solvent or b.solvent)

    def _slots(self, c: Clause, ids: list[str], history: list[str], focus: str | None, ahead: str,
               mark: int | None = None) -> None:
        try:
            t = fill_slots(c)
        except PlaceError as e:
            raise GenerationError("invalid_request", str(e)) from None
        inherited, mark = "", len(history) if mark is None else mark  # "the latter": of an earlier clause
        for mm in MENTION.finditer(t):
            before = t[max(0, mm.start() - 12): mm.start()]
            role = "src" if _SRC_BEFORE.search(before) else ("dst" if _DST_BEFORE.search(before) else "")
            d = _DESCRIBES.match(t, mm.end())
            if mm.group("dkind") in GENERIC and d and MENTION.match(t, d.end()):
                # "5 mL of the liquid in beaker_A" (a source), "to the solution in flask_B" (a destination):
                # the description stands for the vessel named next, which takes its role
                inherited = role or "src"
                continue
            role, inherited = inherited or role, ""
            oid = self._resolve(mm, ids, history[:mark] if mm.group("fl") and mark else history, focus, ahead)
            c.mentions.append(Mention(mm.start(), mm.end(), mm.group(0), oid, role))
            history.append(oid)

    def _resolve(self, m: re.Match[str], ids: list[str], history: list[str], focus: str | None,
                 ahead: str = "") -> str:
        if m.group("kind"):
            kind = KIND_WORDS[m.group("kind")]
            oid = f"{kind}_{m.group('up')}"
            if oid not in ids:
                raise GenerationError("unknown_object", f"{oid} is not in the inventory (present: "
                                      f"{', '.join(ids) or 'nothing'})", object_id=oid)
            return oid
        if m.group("fl"):  # "the latter": the object named last; "the former": the one named before it
            named, k = list(dict.fromkeys(reversed(history))), int(m.group("fl").endswith("former"))
            if len(named) <= k:
                raise GenerationError("invalid_request", f"cannot tell what {m.group(0)!r} refers to: name the object")
            return named[k]
        if m.group("pron") or m.group("dkind") in GENERIC:
            if focus is None and history:
                return history[-1]  # "stir beaker_B after adding water to it": named earlier in the sentence
            if focus is None:
                # cataphora ("before stirring it, add 5 mL of water to beaker_A"): the next object named
                nxt = next((x for x in MENTION.finditer(ahead) if x.group("kind")
                            or (x.group("dkind") and x.group("dkind") not in GENERIC)), None)
                if nxt is None:
                    raise GenerationError("invalid_request", f"cannot tell what {m.group(0)!r} refers to: no "
                                          "object is named in the instruction")
                return self._resolve(nxt, ids, [], None)
            return focus
        kind = KIND_WORDS[m.group("dkind")]
        for oid in reversed(history):
            if oid.rsplit("_", 1)[0] == kind:
                return oid
        if m.group("det") in ("the same", "same", "that", "this", "said") and focus and focus.startswith(kind + "_"):
            return focus
        cands = [i for i in ids if i.rsplit("_", 1)[0] == kind]
        if len(cands) == 1:
            return cands[0]
        if not cands:
            raise GenerationError("unknown_object", f"there is no {kind} in the inventory (present: "
                                  f"{', '.join(ids) or 'nothing'})")
        raise AmbiguousObject(f"{m.group(0)!r} is ambiguous: the inventory holds {', '.join(cands)}; name one",
                              words=m.group(0), kind_word=m.group("dkind"), candidates=cands)

    def _operator(self, c: Clause, focus: str | None, prev: Step | None) -> Operator | Step:
        """The clause's operator, or (for a gapped clause such as "and flask_B") the finished step."""
        cands = _candidates(c, focus)
        known = [v for v in c.verbs if v is not None]
        for v in known:
            if v in cands:
                return v
        if known:
            # "add 5 mL from beaker_A to flask_B" names a source: the slots make it a pour; a quantity the verb's
            # operator has no use for ("empty 5 mL from beaker_A into flask_B") means the slots are right
            if set(c.quantities) - USES[known[0]] or (known[0] in ("Add", "Transfer") and cands[0] in ("Add", "Transfer")):
                return cands[0]
            return known[0]
        if cands != ["CleanVessel"]:
            if len(cands) > 1 and self.chooser is not None:
                return self.chooser.choose(_generic(c), cands) or cands[0]
            return cands[0]
        objs = [m.obj for m in c.mentions]
        if not objs and not c.verbs and isinstance(prev, CleanVessel) and c.solvent is not None:
            return CleanVessel(vessel=prev.vessel, solvent=c.solvent)  # "wash X with acetone, then with water"
        rest = set(re.sub(r"[^a-z ]", " ", _strip_mentions(c)).split())
        if c.solvent is not None:
            rest -= {"with", "using", *c.solvent.split()}
        if prev is not None and objs and rest <= FUNCTION_WORDS:
            # gapping ("clean beaker_A and flask_B"): the clause is only an object, so it repeats the
            # previous operation; a clause with an unknown word beside the object is not guessed at
            step = retarget(prev, objs[0])
            c.gapped = True
            if isinstance(step, CleanVessel) and c.solvent is not None:
                step = CleanVessel(vessel=step.vessel, solvent=c.solvent)
            return step
        if not c.verbs and self.chooser is not None:
            # only an object and an unknown verb: a cleaning only when a known solvent is named ("sluice beaker_A
            # with water") or the verb itself clearly means cleaning; "paint beaker_A", "then leave it" are refused
            if (c.solvent in SOLVENTS or self.chooser.confirms(_verb_phrase(c), "CleanVessel")):
                return "CleanVessel"
        raise UnknownVerb(f"cannot tell which operation {c.text!r} asks for", verb=_verb_phrase(c), words=c.text,
                          objects=[(m.obj, m.role) for m in c.mentions])

    def _step(self, c: Clause, focus: str | None, prev: Step | None, ellipsis: bool = False) -> Step:
        """The step of clause ``c``. ``ellipsis``: a Transfer that names only its source goes to ``focus`` (the
        subject of a coordination: "... was heated ..., then topped up with 5 mL from beaker_B")."""
        q = c.quantities
        objs = [m.obj for m in c.mentions]
        src = [m.obj for m in c.mentions if m.role == "src"]
        dst = [m.obj for m in c.mentions if m.role == "dst"]
        if (c.reagent is None and "volume" in q and isinstance(prev, Add) and dst and len(objs) == len(dst)
                and all(v in (None, "Add") for v in c.verbs)):
            c.reagent = prev.reagent  # "add 5 mL of water to beaker_A and 3 mL to flask_B": the same reagent
        op = self._operator(c, focus, prev)
        if not isinstance(op, str):
            return op
        where = f"{c.text!r}"

        def need(kind: str, what: str, **known: str | float | None) -> float:
            if kind not in q:
                raise _MissingSlot(f"{where}: {op} needs a {what}, none is given", op, _FIELD[kind], known, c.text)
            return q[kind]

        def one() -> str:
            pool = list(dst or objs) if op == "Add" else list(objs)
            o = pool[0] if pool else focus
            if o is None:
                raise NotUnderstood(f"{where}: {op} names no object")
            return o

        if op == "Add":
            if c.reagent is None:
                raise _MissingSlot(f"{where}: Add names no reagent", op, "reagent",
                                   {"volume_ml": q.get("volume"), "vessel": next(iter(dst or objs), focus)}, c.text)
            v = one()
            return Add(vessel=v, reagent=c.reagent, volume_ml=need("volume", "volume", vessel=v, reagent=c.reagent))
        if op == "Transfer":
            a = src[0] if src else next((o for o in objs if o not in dst), focus)
            b = dst[0] if dst else next((o for o in objs if o != a), None)
            if b is None and src and len(objs) == 1 and focus not in (None, a) and ellipsis:
                b = focus  # "... was heated to 79 °C, then topped up with 12 mL from beaker_B": the subject's
            if a is None or b is None:
                raise _MissingSlot(f"{where}: Transfer needs a source and a destination", op,
                                   "from_vessel" if a is None else "to_vessel",
                                   {"from_vessel": a, "to_vessel": b, "volume_ml": q.get("volume")}, c.text, objects=True)
            return Transfer(from_vessel=a, to_vessel=b, volume_ml=need("volume", "volume", from_vessel=a, to_vessel=b))
        if op == "Stir":
            v = one()
            if "speed" in q:
                return Stir(vessel=v, time_s=need("time", "time", vessel=v, stir_speed_rpm=q["speed"]),
                            stir_speed_rpm=q["speed"])
            return Stir(vessel=v, time_s=need("time", "time", vessel=v))
        if op == "HeatChill":
            v = one()
            temp = need("temp", "temperature", vessel=v, time_s=q.get("time"))
            return HeatChill(vessel=v, temp_c=temp, time_s=need("time", "time", vessel=v, temp_c=temp))
        if op == "CleanVessel":
            return CleanVessel(vessel=one(), solvent=c.solvent)
        if c.place is None:
            raise _MissingSlot(f"{where}: Move needs a place (G1..G12, stirrer or scale)", op, "place",
                               {"object": objs[0] if objs else focus}, c.text)
        return Move(object=one(), place=c.place)


def _candidates(c: Clause, focus: str | None) -> list[Operator]:
    """The operators ``c``'s slots allow, most specific first (see the module docstring)."""
    q = c.quantities
    if "temp" in q:
        return ["HeatChill"]
    if "speed" in q:
        return ["Stir"]
    if "volume" in q:
        objs = {m.obj for m in c.mentions}
        has_src = any(m.role == "src" for m in c.mentions)
        has_dst = any(m.role == "dst" for m in c.mentions)
        out: list[Operator] = []
        if c.reagent is not None and not has_src:
            out.append("Add")
        if has_src or len(objs) >= 2 or (focus is not None and has_dst and c.reagent is None):
            out.append("Transfer")
        return out or ["Add"]
    if "time" in q:
        return ["Stir"]
    if c.place is not None:
        return ["Move"]
    return ["CleanVessel"]


def _strip_mentions(c: Clause) -> str:
    t = c.text
    for m in sorted(c.mentions, key=lambda x: -x.start):  # by span: "it" inside "sanitize" is not a mention
        t = t[: m.start] + " " + t[m.end:] if t[m.start:m.end] == m.text else t.replace(m.text, " ")
    return t.replace(c.place_text, " ") if c.place_text else t


_AUX = frozenset({"we", "you", "i", "should", "must", "will", "would", "can", "could", "need", "needs", "to", "be",
                  "is", "are", "have", "has", "had", "get", "give", "let", "out", "up", "down", "off", "it", "them",
                  "good", "quick", "thorough", "thoroughly", "now", "just"})


def _verb_phrase(c: Clause) -> str:
    """What is left of ``c`` without its objects, solvent, auxiliaries and function words ("we should give
    beaker_A a quick wipe-down with water" -> "wipe-down")."""
    t = re.sub(r"\b(?:with|using)\b.*$", " ", _strip_mentions(c))
    words = [w for w in re.findall(r"[a-z][a-z'-]*", t) if w not in FUNCTION_WORDS | _AUX]
    return " ".join(words)


def _generic(c: Clause) -> str:
    """The clause with each object mention (an id, "it", "the same flask") replaced by "the <kind>"."""
    t = c.text
    for m in sorted(c.mentions, key=lambda x: -x.start):
        if t[m.start:m.end] == m.text:
            t = t[: m.start] + f"the {m.obj.rsplit('_', 1)[0]}" + t[m.end:]
    return t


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
