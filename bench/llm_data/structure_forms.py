"""Sentence shapes of the ``structures`` split (structures.py) that do not start with a verb: experimental-section
passives, key-value records, headless fragments, and two steps under one verb or one vessel."""

from __future__ import annotations

import random

from bench.llm_data.structure_words import (
    MMOL_PER_ML,
    SOLVENT,
    Refs,
    duration,
    number,
    place,
    reagent,
    seconds_adj,
    slots,
    speed,
    stir_tail,
    temperature,
    volume,
)
from schemas.llm import DEFAULT_STIR_SPEED_RPM, Add, CleanVessel, HeatChill, Move, Step, Stir, Transfer
from services.llm.units import format_number


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _heat_pp(c: float, rng: random.Random) -> tuple[str, str]:
    """A participle and preposition that agree with ``c`` (heated above 25 °C, cooled below 18 °C)."""
    forms = [("kept", "at"), ("held", "at"), ("brought", "to")]
    forms += [("heated", "to"), ("warmed", "to")] if c > 25 else [("cooled", "to")] if c < 18 else []
    return rng.choice(forms)


def _passive(s: Step, refs: Refs, rng: random.Random) -> tuple[str | None, str, str]:
    """An experimental-section sentence for ``s``: (the object that is its subject or None, the sentence, the
    predicate alone for a coordination with the same subject)."""
    subj: str | None = None
    match s:
        case Add(vessel=v, reagent=g, volume_ml=x):
            q, r = volume(x, rng, paper=rng.random() < 0.7), reagent(g, rng)
            if g in MMOL_PER_ML and rng.random() < 0.4:
                q += f", {format_number(round(x * MMOL_PER_ML[g], 1))} mmol"
            k = rng.randrange(4)
            if k == 0:
                text, pred = f"to {refs(v)} was added {r} ({q})", ""
            elif k == 1:
                text, pred = f"{r} ({q}) was added{rng.choice(('', ' dropwise', ' slowly'))} to {refs(v)}", ""
            else:
                pred = f"charged with {r} ({q})" if k == 2 else f"treated with {q.split(',')[0]} of {r}"
                subj, text = v, f"{refs(v)} was {pred}"
            refs.after(v, v)
        case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
            q = volume(x, rng, paper=rng.random() < 0.7)
            k = rng.randrange(4)
            pred = ""
            if k == 0:
                text = f"{q} of the contents of {refs(a)} was transferred to {refs(b)}"
            elif k == 1:
                text = f"an aliquot ({q}) of {refs(a)} was transferred into {refs(b)}"
            elif k == 2:
                text = f"{q} was pumped from {refs(a)} into {refs(b)}"
            else:
                dst = refs(b)
                pred = f"topped up with {q} from {refs(a)}"
                subj, text = b, f"{dst} was {pred}"
            refs.after(None, b, {b: "receiving", a: "source"})
        case Stir(vessel=v):
            name = refs(v)
            subj, pred = v, f"stirred {stir_tail(s, rng)}"
            text = f"{name} was {pred}"
            refs.after(v, v)
        case HeatChill(vessel=v, temp_c=c, time_s=t):
            name = refs(v)
            pp, prep = _heat_pp(c, rng)
            cc = temperature(c, rng) + (" (ice bath)" if c == 0 and rng.random() < 0.5 else "")
            pred = (f"{pp} {prep} {cc} for {duration(t, rng)}" if rng.random() < 0.6 or prep == "at"
                    else f"{pp} {prep} {cc} and kept at this temperature for {duration(t, rng)}")
            subj, text = v, f"{name} was {pred}"
            refs.after(v, v)
        case CleanVessel(vessel=v, solvent=sol):
            name = refs(v, mix=False)
            sv = "" if sol is None else rng.choice((" with {x}", " ({x})")).format(x=rng.choice(SOLVENT[sol]))
            subj, pred = v, rng.choice(("rinsed", "cleaned", "washed out")) + sv
            text = f"{name} was {pred}"
            refs.after(v, None)
        case Move(object=o, place=p):
            name = refs(o, mix=False)
            station = p in ("stirrer", "scale")
            verb = rng.choice(("placed on" if station else "placed in", "moved to", "returned to", "positioned at"))
            subj, pred = o, f"{verb} {place(p, rng)}"
            text = f"{name} was {pred}"
            refs.after(o, None)
        case _:
            raise AssertionError(s)
    return subj, text, pred


_PAPER_OPEN = ("", "", "Reproduce this procedure: ", "Please repeat the following (from the SI): ",
               "Procedure as published - ", "Do exactly this: ", "Follow the literature prep: ")


def paper(steps: list[Step], refs: Refs, rng: random.Random) -> str:
    """An experimental section: past-tense passives joined by ". ", ", and ", "; ", ". Subsequently, "; a step on
    the object the sentence before was about may share its subject ("... was placed on the stirrer and stirred")."""
    out, last = "", None
    for k, s in enumerate(steps):
        subj, text, pred = _passive(s, refs, rng)
        if k == 0:
            out = _cap(text)
        elif pred and subj is not None and subj == last and rng.random() < 0.6:
            out += rng.choice((" and ", " and then ", ", then ")) + pred
        else:
            sep = rng.choice((". ", ", and ", "; ", ". Then ", ". Subsequently, ", ", then "))
            out += sep + (_cap(text) if sep == ". " else text)
        last = subj
    return rng.choice(_PAPER_OPEN) + out + ("" if out.endswith(".") else ".")


_LABEL = {Add: ("Add", "Addition", "ADD"), Transfer: ("Transfer", "Liquid transfer", "TRANSFER"),
          Stir: ("Stir", "Stirring", "STIR"), CleanVessel: ("Clean", "Rinse", "Cleaning"),
          Move: ("Move", "Relocate", "Position")}


def form_line(s: Step, refs: Refs, rng: random.Random, euro: bool) -> str:
    """One key-value record: "Stir | vessel: flask_B | t (s): 20 | rpm: 300"; units in the value or in the key."""
    kv = rng.choice((": ", " = ", ": "))
    fields: list[tuple[str, str]] = []

    def vol(x: float) -> tuple[str, str]:
        return ("vol (mL)", number(x, rng, euro)) if rng.random() < 0.3 else (
            rng.choice(("volume", "vol.", "V", "amount")), volume(x, rng, euro))

    def time(t: float) -> tuple[str, str]:
        r = rng.random()
        if r < 0.2:
            return "t (s)", format_number(t)
        if r < 0.3 and t >= 60 and t % 30 == 0:
            return "time (min)", number(t / 60, rng, euro)
        return rng.choice(("time", "duration", "t")), duration(t, rng, euro)

    match s:
        case Add(vessel=v, reagent=g, volume_ml=x):
            label = rng.choice(_LABEL[Add])
            fields = [(rng.choice(("vessel", "into", "target")), refs(v, False)),
                      (rng.choice(("reagent", "liquid", "what")), reagent(g, rng)), vol(x)]
        case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
            label = rng.choice(_LABEL[Transfer])
            fields = [(rng.choice(("from", "source")), refs(a, False)),
                      (rng.choice(("to", "destination", "into")), refs(b, False)), vol(x)]
        case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
            label = rng.choice(_LABEL[Stir])
            fields = [("vessel", refs(v, False)), time(t)]
            if rpm != DEFAULT_STIR_SPEED_RPM or rng.random() < 0.2:
                fields.append(("rpm", format_number(rpm)) if rng.random() < 0.3 else
                              (rng.choice(("speed", "stirring speed")), speed(rpm, rng)))
        case HeatChill(vessel=v, temp_c=c, time_s=t):
            label = rng.choice(("Heat",) if c > 25 else ("Cool",) if c < 18 else ("Hold",)) if rng.random() < 0.5 \
                else rng.choice(("Temperature", "Thermostat", "Heat/cool"))
            temp = ("T (°C)", format_number(c)) if rng.random() < 0.3 else (
                rng.choice(("T", "temp", "temperature")), temperature(c, rng))
            fields = [("vessel", refs(v, False)), temp, time(t)]
        case CleanVessel(vessel=v, solvent=sol):
            label = rng.choice(_LABEL[CleanVessel])
            fields = [("vessel", refs(v, False))]
            if sol is not None:
                fields.append((rng.choice(("solvent", "with")), rng.choice(SOLVENT[sol])))
        case Move(object=o, place=p):
            label = rng.choice(_LABEL[Move])
            fields = [(rng.choice(("object", "item", "what")), refs(o, False)),
                      (rng.choice(("to", "target", "destination", "place")), place(p, rng))]
        case _:
            raise AssertionError(s)
    sep = rng.choice(("; ", " | ") if any("," in v for _, v in fields) else (", ", "; ", " | "))
    head = rng.choice((": ", " | ", " - ", " — "))
    return label + head + sep.join(k + kv + v for k, v in fields)


def nominal(s: Step, refs: Refs, rng: random.Random) -> str:
    """A headless fragment: "a 5 mL aliquot of beaker_A into flask_B", "a 20-second stir of flask_B at 300 rpm",
    "an acetone rinse of tube_C", "box_A over to G4"."""
    sl = slots(s, refs, rng, it=False)
    forms: tuple[str, ...]
    match s:
        case Add():
            forms = ("{q} {r} into {v}", "a {q} portion of {r} into {v}", "{r} ({q}) to {v}")
        case Transfer():
            forms = ("{q} from {src} to {dst}", "a {q} aliquot of {src} into {dst}")
        case Stir(time_s=t, stir_speed_rpm=rpm):
            sp = "" if rpm == DEFAULT_STIR_SPEED_RPM and rng.random() < 0.85 else f" at {speed(rpm, rng)}"
            forms = (f"a {seconds_adj(t)} stir of {{v}}{sp}", "{v} stirred {tail}")
        case HeatChill(time_s=t):
            forms = (f"a {seconds_adj(t)} hold of {{v}} at {{c}}", "{v} kept at {c} for {t}")
        case CleanVessel(solvent=sol):
            art = "an" if sol in ("acetone", "ethanol") else "a"
            forms = ("a rinse of {v}{sv}", "{v} rinsed{sv}") + ((f"{art} {sol} rinse of {{v}}",) if sol else ())
        case Move():
            forms = ("{o} to {p}", "{o} over to {p}", "{o} moved to {p}")
        case _:
            raise AssertionError(s)
    return rng.choice(forms).format(**sl)


def can_group(a: Step, b: Step) -> bool:
    """Whether two consecutive steps can share one verb (same operator) or one vessel heading."""
    if type(a) is type(b):
        return not (isinstance(a, CleanVessel) and isinstance(b, CleanVessel) and a.solvent != b.solvent
                    and None in (a.solvent, b.solvent))
    return _vessel(a) is not None and _vessel(a) == _vessel(b)


def _vessel(s: Step) -> str | None:
    """The one vessel of an Add, Stir, HeatChill or CleanVessel (None for a Transfer or a Move)."""
    return s.vessel if isinstance(s, Add | Stir | HeatChill | CleanVessel) else None


def _bare(s: Step, rng: random.Random) -> str:
    """A verb phrase for ``s`` without its vessel, under a vessel heading: "add 5 mL water", "stir for 20 s"."""
    match s:
        case Add(reagent=g, volume_ml=x):
            return f"{rng.choice(('add', 'pour in'))} {volume(x, rng)} {reagent(g, rng)}"
        case Stir():
            return f"stir {stir_tail(s, rng)}"
        case HeatChill(temp_c=c, time_s=t):
            pp, prep = _heat_pp(c, rng)
            verb = {"kept": "keep", "held": "hold", "brought": "bring", "heated": "heat", "warmed": "warm",
                    "cooled": "cool"}[pp]
            return f"{verb} {prep} {temperature(c, rng)} for {duration(t, rng)}"
        case CleanVessel(solvent=sol):
            return rng.choice(("rinse", "clean")) + ("" if sol is None else f" with {rng.choice(SOLVENT[sol])}")
    raise AssertionError(s)


def grouped(a: Step, b: Step, refs: Refs, rng: random.Random) -> str:
    """Two consecutive steps (``can_group``) under one verb ("move box_A to G4 and flask_B to G6", "add 5 and 3 mL
    of water to beaker_A and flask_B, respectively") or one vessel heading ("flask_B: add ..., then stir ...")."""
    text = _same_op(a, b, refs, rng) if type(a) is type(b) else None
    if text is None:
        v = refs(str(_vessel(a)), False)
        head = rng.choice(("{v}: ", "in {v}, ", "for {v}: ")).format(v=v)
        text = head + _bare(a, rng) + rng.choice((", then ", " and then ", "; then ")) + _bare(b, rng)
    last = b.object if isinstance(b, Move) else b.to_vessel if isinstance(b, Transfer) else b.vessel
    refs.after(None if isinstance(b, Transfer) else last, None if isinstance(b, CleanVessel | Move) else last)
    return text


def _same_op(a: Step, b: Step, refs: Refs, rng: random.Random) -> str | None:
    match a, b:
        case Add(), Add():
            if a.vessel == b.vessel:
                return None if rng.random() < 0.5 else (f"add {volume(a.volume_ml, rng)} of {reagent(a.reagent, rng)} "
                                                        f"and then {volume(b.volume_ml, rng)} of "
                                                        f"{reagent(b.reagent, rng)} to {refs(a.vessel, False)}")
            q1, q2 = volume(a.volume_ml, rng), volume(b.volume_ml, rng)
            if a.reagent == b.reagent:
                r = reagent(a.reagent, rng)
                if rng.random() < 0.5:
                    n1 = q1.rsplit(" ", 1)[0] if " " in q1 and q1.endswith(q2.rsplit(" ", 1)[-1]) else q1
                    return f"add {n1} and {q2} of {r} to {refs(a.vessel, False)} and {refs(b.vessel, False)}, respectively"
                return f"add {q1} of {r} to {refs(a.vessel, False)} and {q2} to {refs(b.vessel, False)}"
            return (f"add {q1} of {reagent(a.reagent, rng)} to {refs(a.vessel, False)} and {q2} of "
                    f"{reagent(b.reagent, rng)} to {refs(b.vessel, False)}")
        case Transfer(), Transfer():
            q1, q2 = volume(a.volume_ml, rng), volume(b.volume_ml, rng)
            if a.from_vessel == b.from_vessel and a.to_vessel != b.to_vessel:
                src = refs(a.from_vessel, False)
                return f"from {src}, transfer {q1} to {refs(a.to_vessel, False)} and {q2} to {refs(b.to_vessel, False)}"
            return (f"transfer {q1} from {refs(a.from_vessel, False)} to {refs(a.to_vessel, False)} and {q2} from "
                    f"{refs(b.from_vessel, False)} to {refs(b.to_vessel, False)}")
        case Stir(), Stir():
            v1 = refs(a.vessel, False)
            if a.vessel == b.vessel:
                return f"stir {v1} {stir_tail(a, rng)}, then again {stir_tail(b, rng)}"
            return f"stir {v1} {stir_tail(a, rng)} and {refs(b.vessel, False)} {stir_tail(b, rng)}"
        case HeatChill(), HeatChill():
            hot, cold = a.temp_c > 25 and b.temp_c > 25, a.temp_c < 18 and b.temp_c < 18
            verb = "heat" if hot else "cool" if cold else "bring"
            v1 = refs(a.vessel, False)
            t1 = f"to {temperature(a.temp_c, rng)} for {duration(a.time_s, rng)}"
            t2 = f"to {temperature(b.temp_c, rng)} for {duration(b.time_s, rng)}"
            if a.vessel == b.vessel:
                return f"{verb} {v1} {t1}, then {t2}"
            return f"{verb} {v1} {t1} and {refs(b.vessel, False)} {t2}"
        case CleanVessel(), CleanVessel():
            def sv(sol: str | None) -> str:
                return "" if sol is None else f" with {rng.choice(SOLVENT[sol])}"
            v1 = refs(a.vessel, False)
            if a.vessel == b.vessel:
                if a.solvent == b.solvent:
                    return f"{rng.choice(('rinse', 'clean'))} {v1} twice{sv(a.solvent)}"
                return f"rinse {v1}{sv(a.solvent)} and then{sv(b.solvent)}"
            if a.solvent == b.solvent:
                return f"clean {v1} and {refs(b.vessel, False)}{sv(a.solvent)}"
            return f"rinse {v1}{sv(a.solvent)} and {refs(b.vessel, False)}{sv(b.solvent)}"
        case Move(), Move():
            def to(p: str) -> str:
                return ("onto " if p in ("stirrer", "scale") else "to ") + place(p, rng)
            o1 = refs(a.object, False)
            if a.object == b.object:
                return f"move {o1} {to(a.place)} and from there {to(b.place)}"
            if rng.random() < 0.5 and "," not in (p1 := place(a.place, rng)) + (p2 := place(b.place, rng)):
                return f"move {o1} and {refs(b.object, False)} to {p1} and {p2}, respectively"
            return f"move {o1} {to(a.place)} and {refs(b.object, False)} {to(b.place)}"
    return None
