"""Noisy, seeded training sentences for the tagger: (sentence, one label per word, the steps it says).

Each sample starts from its ground truth: steps are drawn (all six operators, 1-4 steps, values over wide
ranges), then worded from pieces, each piece carrying the span type of services/llm/tagging.py that its
words get (an operator word, a quantity with its unit, an object, a place, a reagent, a clause separator, an
order word, or noise). The wording is written here, from the phenomena the tagger must handle, and never
from an evaluation split's sentences: several verbs per operator (some shared between operators: "move",
"put", "bring", "set"), active, passive and object-first clauses, typos, abbreviations (EtOH, mL., sec),
fillers, asides and sign-offs, reordering ("before ...", "... after ...", "but first"), references ("it",
"the same flask", "repeat for X", gapping), negated and already-done actions that are no step, spelled-out
numbers and decimals, bullet lists under a heading, arrow and plus notation. The verbs of the ``heldout`` and
``novel`` template splits (bench/llm_data/templates.py) are left out, so that those splits stay unseen.

Every sample is checked by assembling its own labels (``tagging.assemble``) back into its steps; a sample
that does not is dropped (``make_samples`` counts them).

    samples = make_samples(seed=0, n=1000)
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass

from schemas.llm import Add, CleanVessel, HeatChill, InventoryItem, Move, Operator, Step, Stir, Transfer
from services.llm.tagging import assemble, words
from services.llm.units import format_number

Piece = tuple[str, str | None]
"""Text and its span type (None: noise, label O)."""

# (imperative, gerund, past participle); none of them is a heldout or novel split verb
VERBS: dict[Operator, tuple[tuple[str, str, str], ...]] = {
    "Add": (("add", "adding", "added"), ("dispense", "dispensing", "dispensed"), ("dose", "dosing", "dosed"),
            ("inject", "injecting", "injected"), ("deliver", "delivering", "delivered"), ("put", "putting", "put"),
            ("squirt", "squirting", "squirted"), ("meter", "metering", "metered"), ("top up", "topping up", "topped up"),
            ("drip", "dripping", "dripped"), ("supply", "supplying", "supplied"), ("load", "loading", "loaded")),
    "Transfer": (("transfer", "transferring", "transferred"), ("pour", "pouring", "poured"),
                 ("move", "moving", "moved"), ("pump", "pumping", "pumped"), ("draw", "drawing", "drawn"),
                 ("aspirate", "aspirating", "aspirated"), ("dispense", "dispensing", "dispensed"),
                 ("shift", "shifting", "shifted"), ("portion", "portioning", "portioned"),
                 ("syringe", "syringing", "syringed"), ("take", "taking", "taken")),
    "Stir": (("stir", "stirring", "stirred"), ("mix", "mixing", "mixed"), ("shake", "shaking", "shaken"),
             ("blend", "blending", "blended"), ("spin", "spinning", "spun"), ("vortex", "vortexing", "vortexed"),
             ("rock", "rocking", "rocked"), ("churn", "churning", "churned"), ("stir up", "stirring up", "stirred up"),
             ("homogenise", "homogenising", "homogenised"), ("rotate", "rotating", "rotated")),
    "HeatChill": (("heat", "heating", "heated"), ("cool", "cooling", "cooled"), ("keep", "keeping", "kept"),
                  ("hold", "holding", "held"), ("bring", "bringing", "brought"), ("maintain", "maintaining", "maintained"),
                  ("set", "setting", "set"), ("refrigerate", "refrigerating", "refrigerated"),
                  ("equilibrate", "equilibrating", "equilibrated"), ("leave", "leaving", "left"),
                  ("bake", "baking", "baked"), ("temper", "tempering", "tempered")),
    "CleanVessel": (("clean", "cleaning", "cleaned"), ("wash", "washing", "washed"), ("flush", "flushing", "flushed"),
                    ("cleanse", "cleansing", "cleansed"), ("purge", "purging", "purged"), ("wipe", "wiping", "wiped"),
                    ("scour", "scouring", "scoured"), ("sanitise", "sanitising", "sanitised"),
                    ("sterilise", "sterilising", "sterilised"), ("decontaminate", "decontaminating", "decontaminated"),
                    ("swab", "swabbing", "swabbed"), ("wash out", "washing out", "washed out"),
                    ("clean out", "cleaning out", "cleaned out")),
    "Move": (("move", "moving", "moved"), ("place", "placing", "placed"), ("put", "putting", "put"),
             ("shift", "shifting", "shifted"), ("transport", "transporting", "transported"),
             ("position", "positioning", "positioned"), ("park", "parking", "parked"), ("set", "setting", "set"),
             ("bring", "bringing", "brought"), ("take", "taking", "taken"), ("slide", "sliding", "slid"),
             ("deposit", "depositing", "deposited"), ("stage", "staging", "staged")),
}
KINDS = ("beaker", "flask", "tube", "bottle", "vial")
LETTERS = ("A", "B", "C", "D")
REAGENT_FORMS: dict[str, tuple[str, ...]] = {
    "water": ("water", "H2O", "deionised water", "DI water", "distilled water", "dH2O"),
    "ethanol": ("ethanol", "EtOH", "absolute ethanol", "ethyl alcohol"), "methanol": ("methanol", "MeOH"),
    "acetone": ("acetone", "propanone"), "brine": ("brine", "saturated brine", "sat. NaCl"),
    "toluene": ("toluene", "PhMe"), "hexane": ("hexane", "hexanes", "n-hexane"), "buffer": ("buffer", "buffer solution"),
    "isopropanol": ("isopropanol", "IPA"), "dichloromethane": ("dichloromethane", "DCM"),
}
_WORD_NUM = {0: "zero", 1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight",
             9: "nine", 10: "ten", 11: "eleven", 12: "twelve", 15: "fifteen", 20: "twenty", 25: "twenty-five",
             30: "thirty", 40: "forty", 50: "fifty", 60: "sixty"}
PREFIXES = ("", "", "", "please ", "Please ", "could you ", "Can you ", "I'd like you to ", "kindly ", "Hi, ",
            "ok so ", "Right, ", "go ahead and ", "Next up: ", "Hey robot, ", "we need to ", "Now ", "um, ",
            "Task: ", "For the assay, ", "When you get a chance, ")
SIGNOFFS = ("", "", "", ".", " thanks!", ". Thanks.", ", cheers", ". Thank you very much.", " ta", " - J.", "!",
            ". Let me know when done.", " pls", " asap", " :)")
SEPS = (", once that is done, ", "; when finished, ", ". Once done, ", ", and once that is done, ", ", then ", " then ",
        " and then ", "; ", ". ", ", and ", " and ", ", after that ", ". Next, ", ", afterwards ",
        " -> ", " → ", " + ", "; next ", ". Then ", ", next ", ", followed by ", ". After that, ", ", subsequently, ",
        " & then ", ", and finally ", ". Finally, ")
PURPOSES = (" to make room", ", to dissolve the solid", " so that it can be reused", " for the workup",
            " so the reaction can proceed", " (to mix it well)", " to get rid of the residue", ", for later",
            " in order to homogenise", " as discussed")
FILLERS = ("carefully", "gently", "quickly", "slowly", "(if possible)", "(for the assay)", "right away", "now",
           "just", "(the usual)", "as before", "dropwise", "again", "(see notes)")


def _typo(w: str, rng: random.Random) -> str:
    """One random edit (swap, drop, double, replace) inside a word of four letters or more."""
    if len(w) < 4 or not w.isalpha():
        return w
    i = rng.randrange(1, len(w) - 1)
    r = rng.random()
    if r < 0.3:
        return w[:i] + w[i + 1] + w[i] + w[i + 2:]
    if r < 0.55:
        return w[:i] + w[i + 1:]
    if r < 0.8:
        return w[:i] + w[i] + w[i:]
    return w[:i] + rng.choice("aeiourstnl") + w[i + 1:]


def _noisy(text: str, rng: random.Random, p: float) -> str:
    return " ".join(_typo(w, rng) if rng.random() < p else w for w in text.split(" "))


def _steps(rng: random.Random) -> list[Step]:
    n = rng.choices((1, 2, 3, 4), weights=(25, 35, 28, 12))[0]
    ids = [f"{k}_{rng.choice(LETTERS)}" for k in rng.sample(KINDS, 3)]
    out: list[Step] = []
    focus = ids[0]
    for _ in range(n):
        op: Operator = rng.choice(("Add", "Transfer", "Stir", "HeatChill", "CleanVessel", "Move"))
        v = focus if rng.random() < 0.5 and not focus.startswith("box_") else rng.choice(ids)
        vol = float(rng.randint(1, 25)) if rng.random() < 0.7 else rng.choice((0.5, 1.5, 2.5, 12.5, 0.25, 7.5, 40.0))
        t = float(rng.randint(1, 30)) if rng.random() < 0.6 else float(rng.choice((45, 60, 90, 120, 150, 180, 300, 600)))
        if op == "Add":
            out.append(Add(vessel=v, reagent=rng.choice(list(REAGENT_FORMS)), volume_ml=vol))
        elif op == "Transfer":
            out.append(Transfer(from_vessel=rng.choice([i for i in ids if i != v]), to_vessel=v, volume_ml=vol))
        elif op == "Stir":
            rpm = rng.choice((250.0, 250.0, 200.0, 300.0, 500.0, 800.0, 1000.0))
            out.append(Stir(vessel=v, time_s=t, stir_speed_rpm=rpm))
        elif op == "HeatChill":
            temp = float(rng.randint(0, 20)) if rng.random() < 0.4 else float(rng.randint(21, 95))
            out.append(HeatChill(vessel=v, temp_c=-float(rng.randint(1, 10)) if rng.random() < 0.05 else temp, time_s=t))
        elif op == "CleanVessel":
            out.append(CleanVessel(vessel=v, solvent=rng.choice((None, None, "water", "ethanol", "acetone", "isopropanol"))))
        else:
            obj = v if rng.random() < 0.7 else f"box_{rng.choice(LETTERS)}"
            out.append(Move(object=obj, place=rng.choice([f"G{i}" for i in range(1, 13)] + ["stirrer", "scale"])))
        focus = out[-1].to_vessel if isinstance(out[-1], Transfer) else out[-1].object if isinstance(out[-1], Move) \
            else out[-1].vessel
    return out


class _Realiser:
    """Words one protocol: every method returns pieces; ``focus`` is the previous step's object."""

    def __init__(self, rng: random.Random, inventory: tuple[InventoryItem, ...]) -> None:
        self.rng = rng
        self.inv = inventory
        self.focus: str | None = None
        self.typo = rng.choice((0.0, 0.03, 0.08))

    def num(self, x: float) -> str:
        r = self.rng.random()
        if x >= 100 and x % 100 == 0 and r < 0.2:
            return {1000: "one thousand"}.get(int(x), f"{_WORD_NUM[int(x) // 100]} hundred")
        if x == int(x) and int(x) in _WORD_NUM and r < 0.15:
            return _WORD_NUM[int(x)]
        if x != int(x) and r < 0.2 and int(x) in _WORD_NUM:
            frac = format_number(x - int(x))[2:]
            if frac == "5" and self.rng.random() < 0.5:
                return f"{_WORD_NUM[int(x)]} and a half"
            return f"{_WORD_NUM[int(x)]} point " + " ".join(_WORD_NUM[int(d)] for d in frac)
        if x != int(x) and r < 0.3:
            return format_number(x).replace(".", ",")
        return format_number(x) if r < 0.9 else f"{x:.1f}"

    def glue(self, a: str, b: str) -> str:
        return a + ("" if a[-1:].isdigit() and self.rng.random() < 0.3 and b[:1].isalpha() and len(b) < 6 else " ") + b

    def vol(self, x: float) -> Piece:
        rng = self.rng
        r = rng.random()
        if r < 0.06 and x < 5:
            return self.glue(format_number(x * 1000), rng.choice(("uL", "µL", "microlitres"))), "VOL"
        if r < 0.1:
            return self.glue(format_number(x / 1000), rng.choice(("L", "litres"))), "VOL"
        unit = rng.choice(("mL", "ml", "mL", "mls", "millilitres", "milliliters", "cc", "mL.", "ML", "cm3"))
        return self.glue(self.num(x), _noisy(unit, rng, self.typo * 2)), "VOL"

    def time(self, t: float) -> Piece:
        rng = self.rng
        if t % 60 == 0 and rng.random() < 0.6:
            m = t / 60
            return ("a minute" if m == 1 and rng.random() < 0.4 else self.glue(self.num(m), rng.choice(
                ("min", "mins", "minutes", "minute" if m == 1 else "minutes")))), "TIME"
        if t == 30 and rng.random() < 0.3:
            return "half a minute", "TIME"
        if t % 30 == 0 and t > 30 and rng.random() < 0.4:
            return self.glue(format_number(t / 60), rng.choice(("min", "minutes"))), "TIME"
        unit = rng.choice(("s", "sec", "secs", "seconds", "second" if t == 1 else "seconds", "s."))
        return self.glue(self.num(t), _noisy(unit, rng, self.typo * 2)), "TIME"

    def temp(self, c: float) -> Piece:
        rng = self.rng
        if rng.random() < 0.05 and c == int(c):
            return f"{format_number(c + 273.15)} K", "TEMP"
        if c < 0 and rng.random() < 0.3:
            return f"minus {_WORD_NUM.get(int(-c), format_number(-c))} degrees", "TEMP"
        unit = rng.choice(("°C", " °C", " C", "C", " degrees", " degrees Celsius", " deg C", "ºC", " degrees C"))
        return self.num(c) + unit, "TEMP"

    def speed(self, rpm: float) -> Piece:
        unit = self.rng.choice((" rpm", " RPM", "rpm", " revs per minute", " rotations per minute", " rev/min", " r.p.m."))
        return self.num(rpm) + unit, "SPEED"

    def place(self, p: str) -> Piece:
        rng = self.rng
        if p == "stirrer":
            return rng.choice(("the stirrer", "the stir plate", "the hotplate", "the stirring plate", "stirrer")), "PLACE"
        if p == "scale":
            return rng.choice(("the scale", "the balance", "scale", "the scales")), "PLACE"
        n = int(p[1:])
        corner = {1: "the front left corner", 4: "the front right corner", 9: "the back left corner",
                  12: "the back right corner"}.get(n)
        if corner and rng.random() < 0.3:
            return corner.replace("back", rng.choice(("back", "far", "rear"))).replace(
                "front", rng.choice(("front", "near"))), "PLACE"
        num = _WORD_NUM[n] if rng.random() < 0.15 else str(n)
        return rng.choice((p, p, f"grid {p}", f"cell {num}", f"grid cell {num}", f"position {num}", f"position #{n}",
                           f"slot {num}", f"spot {num}", f"g{n}", f"location {p}")), "PLACE"

    def obj(self, oid: str, role: str = "TGT", ref_ok: bool = True) -> list[Piece]:
        rng = self.rng
        kind, letter = oid.rsplit("_", 1)
        unique = sum(1 for i in self.inv if i.kind == kind) == 1
        if ref_ok and oid == self.focus and rng.random() < 0.45:
            form = rng.choice(("it", "it", f"the same {kind}", f"this {kind}", "the mixture", "the solution",
                               "that vessel", f"the {kind}" if unique else "it"))
            return [(form, role)]
        if unique and rng.random() < 0.1:
            return [(f"the {_noisy(kind, rng, self.typo)}", role)]
        k = _noisy(kind, rng, self.typo)
        k = k.capitalize() if rng.random() < 0.25 else k
        if rng.random() < 0.06:
            other = f"{k} {rng.choice([x for x in LETTERS if x != letter])}"
            return [(f"{k} {letter}", role), (rng.choice((f" (not {other})", f" rather than {other}",
                                                          f" (and not {other})")), None)]
        if role == "SRC" and rng.random() < 0.1:
            return [(rng.choice(("the liquid in ", "the contents of ", "the solution in ")) + f"{k}_{letter}", role)]
        form = rng.choice((f"{k}_{letter}", f"{k}_{letter}", f"{k} {letter}", f"{k}-{letter}", f"the {k} {letter}",
                           f"{k} {letter.lower()}" if rng.random() < 0.2 else f"{k}_{letter}", f"{k} #{letter}",
                           f"vessel {k}_{letter}"))
        return [(form, role)]

    def verb(self, op: Operator, form: int) -> Piece:
        v = self.rng.choice(VERBS[op])[form]
        return _noisy(v, self.rng, self.typo), {"Add": "ADD", "Transfer": "TRANSFER", "Stir": "STIR",
                                                "HeatChill": "HEAT", "CleanVessel": "CLEAN", "Move": "MOVE"}[op]

    def reagent(self, name: str) -> Piece:
        return _noisy(self.rng.choice(REAGENT_FORMS[name]), self.rng, self.typo / 2), "REAGENT"

    def clause(self, s: Step, form: int = 0) -> list[Piece]:
        """One step's clause; ``form`` 0 imperative, 1 gerund (after "before"/"after"), 2 passive."""
        rng = self.rng
        sp: Callable[[str], Piece] = lambda t: (t, None)  # noqa: E731
        passive = form == 2
        if form == 0 and rng.random() < 0.04:
            return self.record(s)
        vform, form = (2, 0) if form == 3 else (form, form)
        be = sp(rng.choice((" is ", " should be ", " must be ", " needs to be ", " gets ", " to be ", " was ")))
        fill: list[Piece] = [sp(" " + rng.choice(FILLERS) + " ")] if rng.random() < 0.12 else [sp(" ")]
        out: list[Piece]
        match s:
            case Add(vessel=v, reagent=g, volume_ml=x):
                prep = sp(rng.choice((" to ", " into ", " in ", " to ")))
                if passive and rng.random() < 0.4:
                    out = [*self.obj(v), be, self.verb("Add", 2), sp(rng.choice((" with ", " with "))), self.vol(x),
                           sp(" of "), self.reagent(g)]
                elif passive:
                    out = [self.vol(x), sp(" of "), self.reagent(g), be, self.verb("Add", 2), prep, *self.obj(v)]
                elif form == 0 and rng.random() < 0.06:
                    out = [sp(rng.choice(("I ", "we ", "I'd "))), (rng.choice(("want", "need", "like")), "ADD"), sp(" "),
                           self.vol(x), sp(" of "), self.reagent(g), prep, *self.obj(v)]
                elif rng.random() < 0.2:
                    out = [self.verb("Add", vform), sp(" "), *self.obj(v), sp(" with "), self.vol(x), sp(" of "),
                           self.reagent(g)]
                elif rng.random() < 0.15:
                    out = [self.verb("Add", vform), sp(" "), self.reagent(g), sp(" ("), self.vol(x), sp(") "), prep,
                           *self.obj(v)]
                else:
                    out = [self.verb("Add", vform), *fill, self.vol(x), sp(rng.choice((" of ", " of ", " "))),
                           self.reagent(g), prep, *self.obj(v)]
            case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
                src = [sp(rng.choice((" from ", " out of ", " from "))), *self.obj(a, "SRC")]
                dst = [sp(rng.choice((" into ", " to ", " in ", " over to "))), *self.obj(b, "TGT", ref_ok=False)]
                if passive:
                    out = [self.vol(x), be, self.verb("Transfer", 2), *src, *dst]
                elif rng.random() < 0.25:
                    out = [self.verb("Transfer", vform), *fill, self.vol(x), *dst, *src]
                else:
                    out = [self.verb("Transfer", vform), *fill, self.vol(x), *src, *dst]
            case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
                tm = [sp(rng.choice((" for ", " for ", " ", " during ", " for a period of ", ", time: "))), self.time(t)]
                spd = [] if rpm == 250.0 else [sp(rng.choice((" at ", " at ", " @ ", " "))), self.speed(rpm)]
                tail = tm + spd if rng.random() < 0.5 else spd + tm
                if passive:
                    out = [*self.obj(v), be, self.verb("Stir", 2), *tail]
                elif rng.random() < 0.1 and form == 0:
                    out = [sp("give "), *self.obj(v), sp(" a "), ("stir", "STIR"), *tail]
                else:
                    out = [self.verb("Stir", vform), sp(" "), *self.obj(v), *tail]
            case HeatChill(vessel=v, temp_c=c, time_s=t):
                tp = [sp(rng.choice((" to ", " at ", " at ", " to ", " at a temperature of ", " to +"))), self.temp(c)]
                tm = [sp(rng.choice((" for ", " for ", " ", " for a period of ", ", duration ", " ("))), self.time(t)]
                if tm[0][0] == " (":
                    tm.append(sp(")"))
                tail = tp + tm if rng.random() < 0.7 else tm + tp
                if passive:
                    out = [*self.obj(v), be, self.verb("HeatChill", 2), *tail]
                else:
                    out = [self.verb("HeatChill", vform), sp(" "), *self.obj(v), *tail]
            case CleanVessel(vessel=v, solvent=sol):
                tail = [] if sol is None else [sp(rng.choice((" with ", " using ", " with some "))), self.reagent(sol)]
                if passive:
                    out = [*self.obj(v), be, self.verb("CleanVessel", 2), *tail]
                elif form == 0 and rng.random() < 0.1:
                    out = [sp("give "), *self.obj(v), sp(rng.choice((" a ", " a good ", " a quick "))),
                           (rng.choice(("wash", "clean", "wipe", "clean-out", "wash-out")), "CLEAN"), *tail]
                else:
                    out = [self.verb("CleanVessel", vform), *fill, *self.obj(v), *tail]
            case Move(object=o, place=p):
                prep = sp(rng.choice((" to ", " onto ", " on ", " over to ", " into ", " at ", " to ")))
                if passive:
                    out = [*self.obj(o), be, self.verb("Move", 2), prep, self.place(p)]
                elif form == 0 and rng.random() < 0.08:
                    out = [*self.obj(o), sp(" "), (rng.choice(("goes", "belongs", "should go", "ends up", "needs to go")),
                                                   "MOVE"), sp(rng.choice((" to ", " in ", " on ", " at "))), self.place(p)]
                elif rng.random() < 0.15:
                    out = [self.verb("Move", vform), prep, self.place(p), sp(" "), *self.obj(o)]
                else:
                    out = [self.verb("Move", vform), sp(" "), *self.obj(o), prep, self.place(p)]
        self.focus = s.to_vessel if isinstance(s, Transfer) else s.object if isinstance(s, Move) else s.vessel
        return out

    def record(self, s: Step) -> list[Piece]:
        """A key-value record: "Stir | vessel: beaker_A, time: 20 s, speed: 300 rpm"."""
        rng = self.rng
        sep = rng.choice((", ", "; ", " | "))
        op = {"Add": "ADD", "Transfer": "TRANSFER", "Stir": "STIR", "HeatChill": "HEAT", "CleanVessel": "CLEAN",
              "Move": "MOVE"}[type(s).__name__]
        word = rng.choice({"Add": ("Add", "Addition"), "Transfer": ("Transfer", "Liquid transfer"),
                           "Stir": ("Stir", "Stirring", "Mix"), "HeatChill": ("Heat", "Temperature hold", "Cool"),
                           "CleanVessel": ("Clean", "Cleaning", "Wash"), "Move": ("Move", "Relocation", "Place")}
                          [type(s).__name__])
        out: list[Piece] = [(word, op), (rng.choice((": ", " | ", " - ")), None)]
        fields: list[list[Piece]] = []
        match s:
            case Add(vessel=v, reagent=g, volume_ml=x):
                fields = [[("vessel: ", None), *self.obj(v)], [("reagent: ", None), self.reagent(g)],
                          [("volume: ", None), self.vol(x)]]
            case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
                fields = [[("from: ", None), *self.obj(a, "SRC")], [("to: ", None), *self.obj(b, ref_ok=False)],
                          [("volume: ", None), self.vol(x)]]
            case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
                fields = [[("vessel: ", None), *self.obj(v)], [("time: ", None), self.time(t)]]
                fields += [] if rpm == 250.0 else [[("speed: ", None), self.speed(rpm)]]
            case HeatChill(vessel=v, temp_c=c, time_s=t):
                fields = [[("vessel: ", None), *self.obj(v)], [("temperature: ", None), self.temp(c)],
                          [("time: ", None), self.time(t)]]
            case CleanVessel(vessel=v, solvent=sol):
                fields = [[("vessel: ", None), *self.obj(v)]] + ([] if sol is None else [[("solvent: ", None),
                                                                                          self.reagent(sol)]])
            case Move(object=o, place=p):
                fields = [[(rng.choice(("what: ", "object: ")), None), *self.obj(o)], [("to: ", None), self.place(p)]]
        for i, f in enumerate(fields):
            out += ([(sep, None)] if i else []) + f
        self.focus = s.to_vessel if isinstance(s, Transfer) else s.object if isinstance(s, Move) else s.vessel
        return out

    def negated(self, s: Step) -> list[Piece]:
        """A step the sentence says is not to be done, or is done already: words labelled O only."""
        saved = self.focus
        pieces = self.clause(s, self.rng.choice((0, 2)))
        self.focus = saved
        body = "".join(t for t, _ in pieces).strip()
        frame = self.rng.choice(("don't {b}", "do not {b}", "no need to {b}", "(I already did: {b})", "never {b}",
                                 "skip: {b}", "we won't {b}", "there is no need to {b}"))
        return [(frame.format(b=body), None)]


@dataclass(frozen=True)
class Sample:
    """One training sentence: its text, one label per word of ``tagging.words(text)``, the steps it says and
    the inventory its objects are in."""

    text: str
    labels: tuple[str, ...]
    steps: tuple[Step, ...]
    inventory: tuple[InventoryItem, ...]


def _inventory(steps: list[Step], rng: random.Random) -> tuple[InventoryItem, ...]:
    ids: list[str] = []
    for s in steps:
        for a in ("vessel", "from_vessel", "to_vessel", "object"):
            oid = getattr(s, a, None)
            if isinstance(oid, str) and oid not in ids:
                ids.append(oid)
    extra = [f"{k}_{rng.choice(LETTERS)}" for k in KINDS if rng.random() < 0.4]
    return tuple(InventoryItem(id=i, kind=i.rsplit("_", 1)[0]) for i in dict.fromkeys(ids + extra))


def _label(pieces: list[Piece]) -> tuple[str, tuple[str, ...]]:
    text, marks = "", []
    for t, kind in pieces:
        marks.append((len(text), len(text) + len(t), kind))
        text += t
    labels: list[str] = []
    prev: tuple[int, int] | None = None
    for w in words(text):
        piece = next((m for m in marks if m[0] <= w.start < m[1]), None)
        if piece is None or piece[2] is None:
            labels.append("O")
            prev = None
            continue
        labels.append(("I-" if prev == piece[:2] else "B-") + piece[2])
        prev = piece[:2]
    return text, tuple(labels)


def _sentence(steps: list[Step], rng: random.Random, inv: tuple[InventoryItem, ...]) -> tuple[list[Piece], list[Step]]:
    rz = _Realiser(rng, inv)
    sp = lambda t: (t, None)  # noqa: E731
    said = list(steps)
    if len(steps) == 2 and rng.random() < 0.25:  # reordered, or order words that keep the written order
        a, b = steps
        r = rng.random()
        if r < 0.25:  # "before <B>, <A>": the first clause happens later
            bc = rz.clause(b, 1)
            body = [(rng.choice(("Before", "before", "Prior to")), "LATER"), sp(" "), *bc, (",", "SEP"), sp(" "),
                    *rz.clause(a)]
        elif r < 0.45:  # "<B> after <A>"
            bc = rz.clause(b)
            body = [*bc, sp(" "), (rng.choice(("after", "after", "once you are done")), "EARLIER"), sp(" "),
                    *rz.clause(a, 1)]
        elif r < 0.65:  # "<B>, but first <A>"
            bc = rz.clause(b)
            word = rng.choice((", but first", ". Before that,", "; beforehand,", ", but before that", ". First, though,",
                               "; prior to that,"))
            body = [*bc, (word, "EARLIER"), sp(" "), *rz.clause(a)]
        elif r < 0.85:  # "once you have <A>, <B>": in the written order
            word, form = rng.choice((("Once you have", 3), ("After you have", 3), ("When you have", 3), ("After", 1),
                                     ("Upon", 1)))
            ac = rz.clause(a, form)
            body = [(word, "SEP"), sp(" "), *ac, (",", "SEP"), sp(" "), *rz.clause(b)]
        else:  # "<A> before <B>": in the written order
            ac = rz.clause(a)
            body = [*ac, sp(" "), ("before", "SEP"), sp(" "), *rz.clause(b, 1)]
        return [sp(rng.choice(PREFIXES)), *body, sp(rng.choice(SIGNOFFS))], said
    bullets = rng.random() < 0.12 and len(steps) > 1
    out: list[Piece] = []
    if bullets:
        out.append(sp(rng.choice(("Protocol:", "Steps:", "To do", "Prep for run 3:", "Plan"))))
    else:
        out.append(sp(rng.choice(PREFIXES)))
    joined = False
    for i, s in enumerate(steps):
        prev = steps[i - 1] if i else None
        if bullets:
            out += [sp("\n"), (rng.choice(("-", "*", "•", f"{i + 1}.", f"{i + 1})")), "SEP"), sp(" ")]
        elif i and i + 1 < len(steps) and rng.random() < 0.08:  # ". Once you have <A>, <B>"
            out += [(rng.choice((". Once you have", "; once you have", ". After you have", ", and when you have")), "SEP"),
                    sp(" "), *rz.clause(s, 3), (",", "SEP"), sp(" ")]
            joined = True
            continue
        elif i and not joined:
            out.append((rng.choice(SEPS), "SEP"))
        joined = False
        if prev is not None and type(prev) is type(s) and not isinstance(s, Transfer) and rng.random() < 0.5:
            if isinstance(s, Add) and isinstance(prev, Add) and s.reagent == prev.reagent:
                out += [rz.vol(s.volume_ml), sp(rng.choice((" to ", " into "))), *rz.obj(s.vessel, ref_ok=False)]
                rz.focus = s.vessel
                continue
            same = {f: getattr(prev, f) for f in prev.__struct_fields__ if f not in ("vessel", "object")}
            if all(getattr(s, f) == v for f, v in same.items()) and rz.focus != (
                    s.object if isinstance(s, Move) else getattr(s, "vessel", None)):
                target: str = s.object if isinstance(s, Move) else getattr(s, "vessel", "")
                out += [(rng.choice(("repeat for", "do the same for", "same for", "do the same with", "repeat with")),
                         "REPEAT"), sp(" "), *rz.obj(target, ref_ok=False)]
                rz.focus = target
                continue
        out += rz.clause(s, 2 if rng.random() < 0.15 else 0)
        if rng.random() < 0.07:
            out.append(sp(rng.choice(PURPOSES)))
        if rng.random() < 0.08:
            out += [sp(rng.choice((", but ", ". ", "; "))), *rz.negated(rng.choice(steps))]
    if rng.random() < 0.08:
        out = [*rz.negated(_steps(rng)[0]), sp(rng.choice((". ", "; ", ", but "))), *out]
    out.append(sp(rng.choice(SIGNOFFS)))
    return out, said


def make_samples(seed: int, n: int) -> tuple[list[Sample], int]:
    """``n`` samples deterministic in ``seed`` and how many drawn ones were dropped because their own labels
    did not assemble back into their steps."""
    rng = random.Random(f"tagger/{seed}")
    out: list[Sample] = []
    dropped = 0
    while len(out) < n:
        steps = _steps(rng)
        inv = _inventory(steps, rng)
        pieces, said = _sentence(steps, rng, inv)
        text, labels = _label(pieces)
        try:
            ok = assemble(words(text), labels, inv, text) == said
        except Exception:  # noqa: BLE001 - a sample that the assembly refuses is dropped and counted
            ok = False
        if not ok:
            dropped += 1
            continue
        if rng.random() < 0.05:
            text = text.lower()
        out.append(Sample(text, labels, tuple(said), inv))
    return out, dropped
