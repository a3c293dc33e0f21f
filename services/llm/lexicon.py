"""Word lists of the structured parser: operator verbs, labware kinds, stations, corners, connectives.

The verb lexicon is a hint, not the parser's main signal: the operator of a clause follows from the
slots it has (services/llm/parser.py), and a verb only decides between operators whose slots are all
present, or names an operator whose missing slot is then reported.
"""

from __future__ import annotations

from schemas.llm import Operator


def forms(*bases: str) -> list[str]:
    """Inflections of each base verb ("stir" -> stirs, stirred, stirring...), longest first."""
    out: set[str] = set()
    for b in bases:
        if " " in b:
            out.add(b)
            continue
        out |= {b, b + "s", b + "es", b + "ed", b + "d", b + "ing", b + b[-1] + "ed", b + b[-1] + "ing"}
        if b.endswith("y") and b[-2] not in "aeiou":
            out |= {b[:-1] + "ied", b[:-1] + "ies"}  # empty -> emptied
        if b.endswith("e"):
            out.add(b[:-1] + "ing")
    return sorted(out, key=len, reverse=True)


# The paper's training verbs, operator -> (imperative, gerund): MiniLM's exemplars (embed.py) are built from
# them, and the ``train``/``iid`` template splits (bench/llm_data/templates.py) are worded with them.
TRAIN_LEXICON: dict[Operator, tuple[tuple[str, str], ...]] = {
    "Add": (("add", "adding"), ("dispense", "dispensing")),
    "Transfer": (("transfer", "transferring"), ("pour", "pouring")),
    "Stir": (("stir", "stirring"), ("mix", "mixing")),
    "HeatChill": (("heat", "heating"), ("cool", "cooling")),
    "CleanVessel": (("clean", "cleaning"), ("wash", "washing")),
    "Move": (("move", "moving"), ("place", "placing")),
}


# Verb lexicon (base forms; VERBS adds the inflections). AMBIGUOUS verbs name more than one operator;
# the slots decide.
BASE_VERBS: dict[Operator, tuple[str, ...]] = {
    "Add": ("add", "dispense", "introduce", "charge", "dose", "fill", "top up", "supplement", "inject", "deliver",
            "treat", "quench", "trickle"),
    "Transfer": ("pour", "decant", "pump", "draw off", "drawn off", "pour off", "poured off", "pouring off",
                 "carry over", "carried over", "carrying over", "measure out", "measured out", "measuring out"),
    "Stir": ("stir", "mix", "agitate", "shake", "swirl", "blend", "homogenize", "homogenise"),
    "HeatChill": ("heat", "warm", "cool", "chill", "incubate", "keep", "hold", "maintain", "condition", "preheat",
                  "precool", "refrigerate", "held", "kept"),
    "CleanVessel": ("clean", "wash", "rinse", "swill", "scrub", "flush", "cleanse", "empty", "purge", "sanitize", "sanitise",
                    "sterilize", "sterilise", "disinfect", "decontaminate", "swab", "wipe", "scour", "degrease"),
    "Move": ("relocate", "carry", "shift", "transport", "position", "park", "deposit", "stage", "seat", "mount",
             "return"),
}
VERBS: dict[Operator, list[str]] = {op: forms(*bases) for op, bases in BASE_VERBS.items()}
AMBIGUOUS: list[str] = forms("move", "place", "bring", "transfer", "pipette", "pipet", "load") + [
    "take", "took", "taken", "brought", "put", "set",
]

KINDS = ("beaker", "flask", "tube", "vial", "bottle", "box")
KIND_WORDS = {"beaker": "beaker", "flask": "flask", "erlenmeyer": "flask", "test tube": "tube", "tube": "tube",
              "vial": "vial", "bottle": "bottle", "box": "box"}
GENERIC = ("vessel", "container", "mixture", "solution", "contents", "sample", "liquid")
"""Nouns that refer to the focus ("the mixture"), or describe the contents of a named vessel ("the
liquid in beaker_A")."""
STATIONS = {"stirrer": "stirrer", "stir plate": "stirrer", "stirring plate": "stirrer", "hotplate": "stirrer",
            "hot plate": "stirrer", "stirring station": "stirrer",
            "stirplate": "stirrer", "stir-plate": "stirrer", "scale": "scale", "scales": "scale", "balance": "scale",
            "weighing station": "scale"}
CELL_NOUNS = ("grid cell", "grid square", "grid", "cell", "position", "slot", "spot", "square", "location", "site",
              "bay", "tile", "g")
"""Nouns that, followed by a number 1..12, name a grid cell ("cell 4", "position 4", "G4")."""
# Row 1 (G1..G4) is nearest the arm ("front"), column 1 is at the arm's left (models/lab_layout.json).
CORNERS = {("front", "left"): "G1", ("front", "right"): "G4", ("back", "left"): "G9", ("back", "right"): "G12"}
ROW_WORDS = {"front": "front", "near": "front", "back": "back", "far": "back", "rear": "back"}

CONNECTIVES = ("and then", "then", "after that", "after this", "after which", "afterwards", "afterward",
               "thereafter", "subsequently", "next", "finally", "lastly", "later", "followed by", "following that",
               "following this", "and", "also", "so", "now", "first", "firstly", "second", "secondly", "third",
               "please", "kindly", "start by", "continue by", "finish by", "to begin", "to start", "to finish",
               "initially", "at the end", "in the end", "thirdly", "in a second step", "in a third step",
               "in a final step", "as a final step", "in the next step", "upon completion", "on completion")
"""Discourse markers that join or open clauses and carry no slot; stripped from a clause's start."""
FUNCTION_WORDS = frozenset({"the", "a", "an", "too", "as", "well", "also", "and", "then", "likewise", "same",
                            "again", "please", "one", "other", "another"})
"""Words allowed around a bare object in a gapped clause ("clean beaker_A and flask_B too")."""

REAGENT_NAMES = {
    "h2o": "water", "dh2o": "water", "ddh2o": "water",
    "di water": "water", "etoh": "ethanol", "ethyl alcohol": "ethanol", "meoh": "methanol",
    "methyl alcohol": "methanol", "phme": "toluene", "methylbenzene": "toluene", "me2co": "acetone",
    "propanone": "acetone", "dimethyl ketone": "acetone", "ipa": "isopropanol", "isopropyl alcohol": "isopropanol",
    "2-propanol": "isopropanol", "dcm": "dichloromethane", "methylene chloride": "dichloromethane",
    "thf": "tetrahydrofuran", "etoac": "ethyl acetate", "mecn": "acetonitrile", "dmso": "dimethyl sulfoxide",
    "dmf": "dimethylformamide", "n-hexane": "hexane", "hexanes": "hexane", "nacl solution": "brine",
    "saturated nacl": "brine", "saturated sodium chloride": "brine", "aqueous nacl": "brine",
}
"""Common abbreviations and synonyms of reagents, to the name a protocol writes ("EtOH" -> "ethanol")."""
REAGENT_GRADES = frozenset({"deionised", "deionized", "distilled", "demineralised", "demineralized", "saturated",
                            "anhydrous", "dry", "absolute", "pure", "fresh", "neat", "reagent-grade", "hplc-grade",
                            "milli-q", "technical"})
"""Grade and purity words before a reagent's name: the protocol names the reagent ("saturated brine" -> "brine")."""


def canonical_reagent(words: list[str]) -> str | None:
    """The reagent that ``words`` name, without grade words or a trailing "solution", synonyms mapped
    (["deionised", "water"] -> "water", ["buffer", "solution"] -> "buffer"); None when nothing is left."""
    if " ".join(words) in REAGENT_NAMES:  # "saturated nacl" is brine, before "saturated" is dropped
        return REAGENT_NAMES[" ".join(words)]
    while words and words[0] in REAGENT_GRADES:
        words = words[1:]
    if len(words) > 1 and words[-1] in ("solution", "soln"):
        words = words[:-1]
    name = " ".join(words)
    name = REAGENT_NAMES.get(name, name)
    if len(words) > 1 and name not in SOLVENTS and words[-1] in _BASE_REAGENTS:
        return words[-1]  # "assay buffer", "tap water": a kind of a reagent the protocols name by its last word
    return name or None


_BASE_REAGENTS = frozenset({"water", "ethanol", "methanol", "acetone", "brine", "toluene", "hexane", "buffer"})
SOLVENTS = frozenset(REAGENT_NAMES.values()) | _BASE_REAGENTS | {"detergent", "soap", "soapy water"}
"""Liquids a vessel is rinsed with: "<unknown verb> beaker_A with <one of these>" is read as a cleaning."""


class PlaceError(ValueError):
    """A place phrase that names no single place ("the back corner", "cell 14")."""


def place_name(text: str, cell: str | None, station: str | None, corner: list[str | None]) -> str:
    """The place a phrase names: a cell number 1..12 (``cell``), a station word (``station``, a STATIONS key) or
    corner words (``corner``: row and side words, in any order). Raises PlaceError for a cell outside G1..G12 or
    a corner that is not one ("the back corner")."""
    if cell:
        n = int(cell)
        if not 1 <= n <= 12:
            raise PlaceError(f"there is no grid cell G{n}: cells are G1..G12")
        return f"G{n}"
    if station:
        return STATIONS[station]
    words = [w for w in corner if w]
    row = next((ROW_WORDS[w] for w in words if w in ROW_WORDS), None)
    side = next((w for w in words if w in ("left", "right")), None)
    if row is None or side is None:
        cands = [c for (r, s), c in CORNERS.items() if (row is None or r == row) and (side is None or s == side)]
        raise PlaceError(f"{text!r} is ambiguous: it could be {' or '.join(cands)}; say front/back and "
                         "left/right, or name the cell")
    return CORNERS[(row, side)]
