"""One reply confirms a reading: a run of an unclear instruction fails with a typed question, and a run
request carrying the chosen reading runs it. The language is the llm core in-process (parser backend);
perception, planner, skills and the lab are fakes."""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec

from schemas.executive import RunProgress, RunReport, RunRequest
from schemas.llm import (
    GenerateReply,
    InventoryItem,
    Reading,
    ReasonReply,
    ReasonRequest,
    Stir,
    Transfer,
    ValidateReply,
)
from services.executive.dryrun import InProcessLanguage
from services.executive.service import Executive, Ports
from tests.executive.fakes import FakeLab, FakeLanguage, FakePerception, FakePlanner, FakeSkills
from tests.executive.test_workflow import CELLS
from tests.waits import wait_until

INVENTORY = (InventoryItem(id="beaker_A", kind="beaker", volume_ml=50.0, reagent="ethanol"),
             InventoryItem(id="flask_B", kind="flask"), InventoryItem(id="flask_C", kind="flask"))
UNCLEAR = "pour 10 mL from beaker_A into the flask, then stir it for 10 s"


@dataclass
class Language:
    """Generate and validate by the llm core; reason by the fake (the fake perception's poses are not a
    layout the real reasoner should judge)."""

    core: InProcessLanguage = field(default_factory=InProcessLanguage)
    fake: FakeLanguage = field(default_factory=lambda: FakeLanguage(()))
    calls: list[str] = field(default_factory=list)

    def generate(self, text: str, inventory: tuple[InventoryItem, ...]) -> GenerateReply:
        self.calls.append("generate")
        return self.core.generate(text, inventory)

    def validate(self, xdl: str, inventory: tuple[InventoryItem, ...]) -> ValidateReply:
        self.calls.append("validate")
        return self.core.validate(xdl, inventory)

    def reason(self, request: ReasonRequest) -> ReasonReply:
        return self.fake.reason(request)


def executive() -> tuple[Executive, Language, FakeSkills, list[RunProgress], list[RunReport]]:
    events: list[RunProgress] = []
    reports: list[RunReport] = []
    lang, skills = Language(), FakeSkills()
    ports = Ports(language=lang, perception=FakePerception(dict(CELLS)), planner=FakePlanner(), skills=skills,
                  lab=FakeLab(INVENTORY))
    ex = Executive(ports, events.append, reports.append)
    return ex, lang, skills, events, reports


def run(ex: Executive, reports: list[RunReport], req: RunRequest) -> RunReport:
    """Start ``req`` and wait for its final report."""
    run_id = ex.start(req).run_id
    got = wait_until(lambda: [r for r in reports if r.run_id == run_id], 10, f"the report of {run_id}")
    return got[0]


def test_the_chosen_reading_runs_with_one_reply() -> None:
    ex, lang, skills, events, reports = executive()
    asked = run(ex, reports, RunRequest(text=UNCLEAR))
    assert asked.status == "failed" and not asked.moved and skills.calls == []
    c = asked.clarification
    assert c is not None and c.kind == "ambiguous_object" and len(c.candidates) == 2
    assert c.question == ("'the flask' could be flask_B or flask_C; did you mean: Transfer 10 mL from beaker_A to "
                          "flask_B, then Stir flask_B for 10 s or Transfer 10 mL from beaker_A to flask_C, then Stir "
                          "flask_C for 10 s?")
    assert events[-1].phase == "finish" and events[-1].detail == f"failed: {c.question}"
    # the chemist picks the second reading: one reply, no second generation
    lang.calls.clear()
    events.clear()
    done = run(ex, reports, RunRequest(text=UNCLEAR, reading=c.candidates[1]))
    assert done.status == "succeeded" and done.moved and done.clarification is None
    assert done.summary == "Transfer 10 mL from beaker_A to flask_C, then Stir flask_C for 10 s"
    assert [s.operator for s in done.steps] == ["Transfer", "Stir"] and done.xdl == c.candidates[1].xdl
    assert lang.calls == ["validate"]
    assert "stir flask_C 250 10" in skills.calls
    said = [(e.phase, e.detail) for e in events if e.step == 0]
    assert said[0] == ("generate", f"the chosen reading: {done.summary}")
    assert said[1] == ("validate", f"about to run, once valid: {done.summary}")
    assert said[-1] == ("finish", f"succeeded: {done.summary}")


def test_a_plain_run_says_which_protocol_runs() -> None:
    ex, _, _, events, reports = executive()
    done = run(ex, reports, RunRequest(text="pour 10 mL from beaker_A into flask_B"))
    assert done.status == "succeeded" and done.summary == "Transfer 10 mL from beaker_A to flask_B"
    assert ("validate", "about to run, once valid: Transfer 10 mL from beaker_A to flask_B") in [
        (e.phase, e.detail) for e in events]


def test_a_reading_that_lacks_a_value_or_was_altered_is_refused_before_anything_moves() -> None:
    ex, lang, skills, _, reports = executive()
    asked = run(ex, reports, RunRequest(text="mvoe flask_B"))
    assert asked.clarification is not None
    lacking = asked.clarification.candidates[0]
    assert lacking.missing == ("place",)
    r1 = run(ex, reports, RunRequest(text="mvoe flask_B", reading=lacking))
    assert r1.status == "failed" and r1.error is not None and r1.error.field == "reading"
    assert "still lacks place" in r1.error.message
    # steps that are not what the XDL says: what would run is not what the chemist was shown
    good = run(ex, reports, RunRequest(text=UNCLEAR)).clarification
    assert good is not None
    altered = msgspec.structs.replace(good.candidates[0], steps=(
        Transfer(from_vessel="beaker_A", to_vessel="flask_B", volume_ml=40.0), Stir(vessel="flask_B", time_s=10.0)))
    r2 = run(ex, reports, RunRequest(text=UNCLEAR, reading=altered))
    assert r2.status == "failed" and r2.error is not None and "does not say what its steps say" in r2.error.message
    assert not r1.moved and not r2.moved and skills.calls == []


def test_a_reading_travels_in_the_run_request() -> None:
    reading = Reading(text="Stir flask_B for 10 s", xdl="<XDL/>", steps=(Stir(vessel="flask_B", time_s=10.0),))
    raw = msgspec.json.encode(RunRequest(text="stir the flask for 10 s", reading=reading))
    assert msgspec.json.decode(raw, type=RunRequest).reading == reading
    assert msgspec.json.decode(b'{"text": "x"}', type=RunRequest).reading is None
