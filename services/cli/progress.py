"""How ``autochem run`` shows a run's progress events: a bar per step on a terminal, lines otherwise.

A step's bar advances through the phases in the order the schema lists them (``Phase``: reason,
tool_change, rearrange, ground, plan, execute, park); a phase met again (a second ``ground`` before
planning again) keeps the bar where it was, so that it never runs backwards. Step 0 is the
protocol itself (generate, validate). The bars are tqdm's; where the output is not a terminal (a
pipe, a log, CI) every phase is one plain line instead, with no carriage returns.
"""

from __future__ import annotations

import typing
from typing import IO, Protocol

from tqdm import tqdm

from schemas.executive import Phase, RunProgress

PHASES: tuple[str, ...] = typing.get_args(Phase)
PROTOCOL_PHASES = ("generate", "validate")
STEP_PHASES = tuple(p for p in PHASES if p not in (*PROTOCOL_PHASES, "finish"))


class Display(Protocol):
    def phase(self, p: RunProgress) -> None:
        """A phase of a step has started."""

    def note(self, text: str) -> None:
        """A line of its own (the run was accepted, a cancel was sent)."""

    def close(self) -> None:
        """The run has ended: finish what is shown."""


def describe(p: RunProgress) -> str:
    """One line for one event: ``step 2 Transfer: plan (Transfer with gripper2, attempt 1) [12.3 s]``."""
    if p.phase == "finish":
        return f"run ended: {p.detail} [{p.elapsed_s:.1f} s]"
    what = "protocol" if p.step == 0 else f"step {p.step} {p.operator}".rstrip()
    detail = f" ({p.detail})" if p.detail else ""
    return f"{what}: {p.phase}{detail} [{p.elapsed_s:.1f} s]"


class LineDisplay:
    """Every event a line on ``out``."""

    def __init__(self, out: IO[str]) -> None:
        self.out = out

    def phase(self, p: RunProgress) -> None:
        self.out.write(describe(p) + "\n")
        self.out.flush()

    def note(self, text: str) -> None:
        self.out.write(text + "\n")
        self.out.flush()

    def close(self) -> None:
        pass


class BarDisplay:
    """A tqdm bar per step on ``out`` (a terminal): closed, full, when the next step starts."""

    def __init__(self, out: IO[str]) -> None:
        self.out = out
        self._bar: tqdm[None] | None = None
        self._step = -1

    def _open(self, p: RunProgress) -> tqdm[None]:
        phases = PROTOCOL_PHASES if p.step == 0 else STEP_PHASES
        label = "protocol" if p.step == 0 else f"step {p.step} {p.operator}".rstrip()
        return tqdm(total=len(phases), desc=label, file=self.out, leave=True, dynamic_ncols=True,
                    bar_format="{desc:<20} {bar:20} [{elapsed}]{postfix}")

    def phase(self, p: RunProgress) -> None:
        if p.phase == "finish":
            return  # the report follows; close() ends the last bar
        if p.step != self._step:
            self._finish_bar(full=True)  # the step before has ended
            self._bar, self._step = self._open(p), p.step
        bar = self._bar
        assert bar is not None
        phases = PROTOCOL_PHASES if p.step == 0 else STEP_PHASES
        at = phases.index(p.phase) + 1 if p.phase in phases else bar.n
        if at > bar.n:
            bar.update(at - bar.n)
        bar.set_postfix_str(f"{p.phase}: {p.detail}"[:60] if p.detail else p.phase)

    def note(self, text: str) -> None:
        tqdm.write(text, file=self.out)

    def _finish_bar(self, full: bool = False) -> None:
        if self._bar is not None:
            if full and self._bar.total is not None:
                self._bar.update(self._bar.total - self._bar.n)
            self._bar.close()
            self._bar = None

    def close(self) -> None:
        self._finish_bar()


def display_for(out: IO[str], bars: bool | None = None) -> Display:
    """Bars when ``out`` is a terminal (or ``bars`` says so), lines otherwise."""
    if bars is None:
        bars = out.isatty()
    return BarDisplay(out) if bars else LineDisplay(out)
