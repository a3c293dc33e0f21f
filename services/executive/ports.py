"""What the executive needs from the other services, as Protocols.

Every method either returns its typed result or raises ``PortError`` carrying the service's
``Error``; a port never returns None for a failure.
"""

from __future__ import annotations

from typing import Protocol

from schemas.base import Error
from schemas.executive import PourOutcome
from schemas.llm import GenerateReply, InventoryItem, ReasonReply, ReasonRequest, Step, ValidateReply
from schemas.perception import WorldState
from schemas.planner import FeasibilityReply, Goal, PlanReply
from schemas.skills import PourSpec

Joints = tuple[float, float, float, float, float, float]


class PortError(Exception):
    """A service refused or failed; ``error`` says which and why."""

    def __init__(self, error: Error) -> None:
        super().__init__(f"[{error.code}] {error.message}")
        self.error = error


class Language(Protocol):
    def generate(self, text: str, inventory: tuple[InventoryItem, ...]) -> GenerateReply: ...

    def validate(self, xdl: str, inventory: tuple[InventoryItem, ...]) -> ValidateReply: ...

    def reason(self, request: ReasonRequest) -> ReasonReply: ...


class Perception(Protocol):
    def ground(self, targets: tuple[str, ...], required: tuple[str, ...], mounted_tool: str | None) -> WorldState: ...


class Planner(Protocol):
    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> PlanReply: ...

    def feasibility(self, world: WorldState, goal: Goal, tool: str, q_start: Joints, seed: int) -> FeasibilityReply:
        """The planner's cheap test of every block of ``goal``, and the neighbours that block one."""
        ...


class Skills(Protocol):
    """The skill library. Long skills block until done and raise PortError on failure or time-out."""

    def mounted_tool(self) -> str | None: ...

    def joints(self) -> Joints: ...

    def change_tool(self, tool: str) -> None: ...

    def execute(self, plan: PlanReply, pour: PourSpec | None) -> PourOutcome | None:
        """Run the trajectory; where it holds a Pour segment, pour ``pour`` closed-loop on the scale."""
        ...

    def add(self, vessel: str, reagent: str, volume_ml: float) -> None: ...

    def stir(self, vessel: str, rpm: float, time_s: float) -> None: ...

    def heat(self, vessel: str, temp_c: float, time_s: float) -> None: ...

    def clean(self, vessel: str) -> None: ...

    def stop(self) -> None:
        """Stop the arm and every device now (cancel)."""
        ...


class Lab(Protocol):
    """The lab notebook: what each vessel is known to hold, and the reagents' densities."""

    def inventory(self) -> tuple[InventoryItem, ...]: ...

    def density_g_per_ml(self, reagent: str | None) -> float: ...

    def apply(self, step: Step, pour: PourOutcome | None) -> None:
        """Record a finished procedure (what moved where)."""
        ...
