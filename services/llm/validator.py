"""The XDL Validator: three progressively stricter layers, each returning typed ValidationIssues.

1. syntax (``services.llm.xdl.parse``): well-formed XML, permitted tags only (case-sensitive),
   required attributes present, no unknown attributes, units parseable, places valid.
2. existence: every object named (Hardware components and step attributes) is in the World State's
   inventory or is fixed equipment from ``models/lab_layout.json``.
3. feasibility: each vessel's contents are simulated through the procedure (Add brings reagent from
   outside, Transfer moves volume, CleanVessel empties, Stir/HeatChill/Move leave volumes alone)
   and physically impossible steps are refused.

The layers run in order and validation stops at the first layer that finds anything, because a later
layer's verdict on a protocol that failed an earlier one would be about a different protocol (a step
that did not parse is missing from the simulation). Within a layer every issue is reported.
Messages count steps from 1: ``step 2 (Stir): cannot stir empty vessel beaker_A``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from models import Labware, Layout, load_labware, load_layout
from schemas.llm import (
    Add,
    CleanVessel,
    HeatChill,
    InventoryItem,
    IssueCode,
    Move,
    Step,
    Stir,
    Transfer,
    ValidationIssue,
    ValidationLayer,
)
from services.llm.units import format_number
from services.llm.xdl import hardware_ids, object_refs, op_name, parse

# Ranges of the simulated devices. Outside them a step cannot be done as written, so it is refused
# before anything moves rather than clipped by the device.
TEMP_RANGE_C = (-20.0, 150.0)
"""The hotplate-chiller's setpoint range: a Peltier stage reaches -20 °C; 150 °C is the hotplate's
safe limit for glassware holding open aqueous/organic liquids in this lab."""
STIR_RANGE_RPM = (50.0, 1500.0)
"""A magnetic stirrer's usable range: below 50 RPM the bar does not couple, above 1500 RPM it decouples
and spins out."""
TIME_RANGE_S = (1.0, 7200.0)
"""Stir/HeatChill durations: at least one second (a shorter hold is not a step the device can time),
at most two hours (one sim episode of a workflow)."""
VOLUME_EPS_ML = 1e-6
"""Float slack when comparing simulated volumes with capacities and amounts."""


@dataclass
class ValidationResult:
    """The verdict: ``ok`` when ``issues`` is empty; ``steps`` as parsed (complete only if syntax passed)."""

    steps: list[Step]
    issues: list[ValidationIssue] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.issues

    @property
    def layer(self) -> ValidationLayer | None:
        """The layer that refused the protocol, or None when it passed."""
        return self.issues[0].layer if self.issues else None


def _issue(layer: ValidationLayer, code: IssueCode, step_no: int, step: Step | None, message: str,
           attribute: str | None = None, object_id: str | None = None) -> ValidationIssue:
    op = op_name(step) if step is not None else None
    where = "document" if step is None else f"step {step_no} ({op})"
    return ValidationIssue(layer=layer, code=code, step=step_no, operator=op, attribute=attribute,
                           object_id=object_id, message=f"{where}: {message}")


class Validator:
    """Checks protocols against an inventory. Pure: no state survives between calls.

    ``labware`` gives capacities per kind, ``layout`` the fixed equipment (which exists but cannot move).
    """

    def __init__(self, labware: Labware | None = None, layout: Layout | None = None) -> None:
        self.labware = labware if labware is not None else load_labware()
        self.layout = layout if layout is not None else load_layout()
        self.equipment: tuple[str, ...] = tuple(self.layout.equipment)

    def capacity_ml(self, kind: str) -> float:
        """The capacity of a labware kind in mL. Raises ValueError listing the known kinds."""
        k = self.labware.kinds.get(kind)
        if k is None:
            raise ValueError(f"unknown labware kind {kind!r}; known: {', '.join(sorted(self.labware.kinds))}")
        return k.capacity_ml

    def validate_text(self, text: str, inventory: Sequence[InventoryItem]) -> ValidationResult:
        """All three layers on XDL text."""
        steps, issues = parse(text)
        if issues:
            return ValidationResult(steps, issues)
        issues = self.check_existence(steps, inventory, extra_ids=hardware_ids(text))
        if issues:
            return ValidationResult(steps, issues)
        return ValidationResult(steps, self.check_feasibility(steps, inventory))

    def validate_steps(self, steps: Sequence[Step], inventory: Sequence[InventoryItem]) -> ValidationResult:
        """Layers 2 and 3 on already-typed steps (layer 1 holds by construction of the Step structs)."""
        issues = self.check_existence(steps, inventory)
        if issues:
            return ValidationResult(list(steps), issues)
        return ValidationResult(list(steps), self.check_feasibility(steps, inventory))

    def check_existence(self, steps: Sequence[Step], inventory: Sequence[InventoryItem],
                        extra_ids: Iterable[str] = ()) -> list[ValidationIssue]:
        """Layer 2: every object id named is in the inventory or is fixed equipment."""
        known = {it.id for it in inventory} | set(self.equipment)
        issues: list[ValidationIssue] = []
        for oid in extra_ids:
            if oid not in known:
                issues.append(_issue("existence", "unknown_object", 0, None,
                                     f"hardware component {oid} is not in the inventory", "id", oid))
        for i, s in enumerate(steps, start=1):
            for attr, oid in object_refs(s):
                if oid not in known:
                    issues.append(_issue("existence", "unknown_object", i, s,
                                         f"{attr} {oid} is not in the inventory", attr, oid))
        return issues

    def check_feasibility(self, steps: Sequence[Step], inventory: Sequence[InventoryItem]) -> list[ValidationIssue]:
        """Layer 3: simulate each vessel's volume (mL) through the procedure and refuse impossible steps.

        A refused step leaves the simulated contents as they were, so later steps are judged against
        what the vessels would hold had the refused step been skipped.
        """
        vol = {it.id: float(it.volume_ml) for it in inventory}
        cap = {it.id: self.capacity_ml(it.kind) for it in inventory}
        issues: list[ValidationIssue] = []

        def bad(code: IssueCode, i: int, s: Step, msg: str, attr: str | None = None, oid: str | None = None) -> None:
            issues.append(_issue("feasibility", code, i, s, msg, attr, oid))

        def is_vessel(i: int, s: Step, attr: str, oid: str) -> bool:
            if oid in self.equipment:
                bad("not_a_vessel", i, s, f"{attr} {oid} is fixed equipment, not a vessel", attr, oid)
                return False
            if cap[oid] <= 0:
                bad("not_a_vessel", i, s, f"{attr} {oid} is not a vessel (it holds no liquid)", attr, oid)
                return False
            return True

        def time_ok(i: int, s: Step, t: float, oid: str) -> None:
            lo, hi = TIME_RANGE_S
            if not lo <= t <= hi:
                bad("out_of_range", i, s, f"time {format_number(t)} s is out of range "
                    f"[{format_number(lo)}, {format_number(hi)}] s", "time", oid)

        for i, s in enumerate(steps, start=1):
            match s:
                case Add(vessel=v, volume_ml=x):
                    if not is_vessel(i, s, "vessel", v):
                        continue
                    if x <= 0:
                        bad("out_of_range", i, s, f"volume {format_number(x)} mL must be positive", "volume", v)
                    elif vol[v] + x > cap[v] + VOLUME_EPS_ML:
                        bad("overfill", i, s, f"adding {format_number(x)} mL would overfill {v} "
                            f"({format_number(vol[v])} of {format_number(cap[v])} mL)", "volume", v)
                    else:
                        vol[v] += x
                case Transfer(from_vessel=a, to_vessel=b, volume_ml=x):
                    if a == b:
                        bad("same_vessel", i, s, f"cannot transfer {a} into itself", "to_vessel", a)
                        continue
                    if not (is_vessel(i, s, "from_vessel", a) and is_vessel(i, s, "to_vessel", b)):
                        continue
                    if x <= 0:
                        bad("out_of_range", i, s, f"volume {format_number(x)} mL must be positive", "volume", a)
                    elif vol[a] <= VOLUME_EPS_ML:
                        bad("empty_vessel", i, s, f"cannot transfer from empty vessel {a}", "from_vessel", a)
                    elif x > vol[a] + VOLUME_EPS_ML:
                        bad("insufficient_volume", i, s, f"cannot transfer {format_number(x)} mL from {a}: "
                            f"it holds {format_number(vol[a])} mL", "volume", a)
                    elif vol[b] + x > cap[b] + VOLUME_EPS_ML:
                        bad("overfill", i, s, f"transferring {format_number(x)} mL would overfill {b} "
                            f"({format_number(vol[b])} of {format_number(cap[b])} mL)", "to_vessel", b)
                    else:
                        vol[a] -= x
                        vol[b] += x
                case Stir(vessel=v, time_s=t, stir_speed_rpm=rpm):
                    if not is_vessel(i, s, "vessel", v):
                        continue
                    if vol[v] <= VOLUME_EPS_ML:
                        bad("empty_vessel", i, s, f"cannot stir empty vessel {v}", "vessel", v)
                    lo, hi = STIR_RANGE_RPM
                    if not lo <= rpm <= hi:
                        bad("out_of_range", i, s, f"stir_speed {format_number(rpm)} RPM is out of range "
                            f"[{format_number(lo)}, {format_number(hi)}] RPM", "stir_speed", v)
                    time_ok(i, s, t, v)
                case HeatChill(vessel=v, temp_c=c, time_s=t):
                    if not is_vessel(i, s, "vessel", v):
                        continue
                    if vol[v] <= VOLUME_EPS_ML:
                        bad("empty_vessel", i, s, f"cannot heat or chill empty vessel {v}", "vessel", v)
                    lo, hi = TEMP_RANGE_C
                    if not lo <= c <= hi:
                        bad("out_of_range", i, s, f"temp {format_number(c)} °C is out of range "
                            f"[{format_number(lo)}, {format_number(hi)}] °C", "temp", v)
                    time_ok(i, s, t, v)
                case CleanVessel(vessel=v):
                    if is_vessel(i, s, "vessel", v):
                        vol[v] = 0.0
                case Move(object=o):
                    if o in self.equipment:
                        bad("fixed_equipment", i, s, f"cannot move fixed equipment {o}", "object", o)
        return issues


def validate(text: str, inventory: Sequence[InventoryItem]) -> ValidationResult:
    """All three layers with the lab's own labware registry and layout."""
    return Validator().validate_text(text, inventory)
