"""bench/faults.py's verdicts: each criterion can fail a trial (the bench itself runs the whole system,
so it is run as a benchmark, not here)."""

from __future__ import annotations

from bench.faults import Trial, expectation, judge
from schemas.base import Error
from schemas.executive import RunReport, StepReport


def halted(service: str, elapsed_s: float, step_status: str = "failed") -> RunReport:
    err = Error(code="unavailable", service=service, message=f"the {service} service went away", step=1)
    return RunReport(run_id="r", text="t", status="failed", error=err, elapsed_s=elapsed_s, failed_step=1,
                     steps=(StepReport(index=1, operator="Move", status=step_status, error=err),))  # type: ignore[arg-type]


def trial(service: str, fault: str = "kill", arm_s: float | None = 0.3) -> Trial:
    return Trial(service, fault, 0, expectation(service, fault), arm_moving=True, arm_stopped_s=arm_s)


def test_what_each_fault_must_do() -> None:
    assert expectation("planner", "kill") == "halt" and expectation("recorder", "stop") == "halt"
    assert expectation("router", "kill") == "halt" and expectation("executive", "stop") == "halt"
    assert expectation("viz", "kill") == "ride" and expectation("heartbeat", "stop") == "ride"
    assert expectation("planner", "delay") == "ride"


def test_a_prompt_halt_that_names_the_service_passes() -> None:
    t = trial("planner")
    judge(t, halted("planner", 10.5), start_mono=100.0, t_fault=110.0)
    assert t.ok and t.halt_s == 0.5


def test_each_shortfall_fails_the_trial() -> None:
    late = trial("planner")
    judge(late, halted("planner", 12.5), start_mono=100.0, t_fault=110.0)
    assert any("halted 2.50 s after the fault" in f for f in late.failures)
    misnamed = trial("skills")
    judge(misnamed, halted("llm", 10.2), start_mono=100.0, t_fault=110.0)
    assert any("names 'llm'" in f for f in misnamed.failures)
    arm = trial("planner", arm_s=None)
    judge(arm, halted("planner", 10.2), start_mono=100.0, t_fault=110.0)
    assert any("arm was not still" in f for f in arm.failures)
    still = Trial("planner", "kill", 0, "halt", arm_moving=False, arm_stopped_s=0.1)
    judge(still, halted("planner", 10.2), start_mono=100.0, t_fault=110.0)
    assert any("not moving at the fault" in f for f in still.failures)
    rode = trial("viz")
    judge(rode, halted("viz", 10.2), start_mono=100.0, t_fault=110.0)
    assert any("should have gone on" in f for f in rode.failures)
    none = trial("planner")
    judge(none, None, start_mono=100.0, t_fault=110.0)
    assert none.failures == ["no report for the run"]
