"""What the skills need from the lab and the other services, as Protocols.

Every method returns its typed result or raises ``SkillError`` carrying an ``Error``. Times are
sim time: ``Clock.now_s`` is the sim's clock, and ``Clock.sleep_s`` waits for sim time to pass
(at the sim's real-time factor), so a control loop is reproducible at any speed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from schemas.base import Error
from schemas.perception import ScaleReading, TemperatureReading, WorldState
from schemas.planner import Goal, PlanReply
from schemas.sim import HotplateRaw, JointTrajectory, ToolState, TrajectoryResult

Joints = tuple[float, float, float, float, float, float]
PUMP_OVERASK = 1.5


class SkillError(Exception):
    """A skill cannot go on; ``error`` names why (and the object, where one is involved)."""

    def __init__(self, error: Error) -> None:
        super().__init__(f"[{error.code}] {error.message}")
        self.error = error


def fail(code: str, message: str, object_id: str | None = None) -> SkillError:
    return SkillError(Error(code=code, message=message, object_id=object_id, service="skills"))  # type: ignore[arg-type]


class Clock(Protocol):
    def now_s(self) -> float: ...

    def sleep_s(self, sim_seconds: float) -> None: ...


class Arm(Protocol):
    def run(self, trajectory: JointTrajectory) -> TrajectoryResult:
        """Execute and wait for the result (tracking error, completion, unexpected contacts)."""
        ...

    def path_rate(self, path: Sequence[Joints], rate_per_s: float, duration_s: float) -> None:
        """Move along the joint path ``path`` at ``rate_per_s`` points per second for ``duration_s``
        of sim time, from the point nearest where the arm is (fire and forget)."""
        ...

    def stop(self) -> None: ...

    def joints(self) -> Joints: ...

    def tool_state(self) -> ToolState: ...

    def grip(self, close: bool) -> ToolState: ...

    def suction(self, on: bool) -> ToolState: ...

    def couple(self, tool: str) -> ToolState: ...

    def release(self, tool: str) -> ToolState: ...


class Devices(Protocol):
    def hotplate(self, temp_c: float | None, rpm: float) -> None: ...

    def hotplate_state(self) -> HotplateRaw: ...

    def dispense(self, vessel: str, reagent: str, volume_ml: float) -> None:
        """Start the dosing pump into ``vessel`` on the scale; ``stop_dispense`` ends it. The pump is
        asked for ``PUMP_OVERASK`` times ``volume_ml``: the skill stops it at the mass on the scale."""
        ...

    def stop_dispense(self) -> None: ...

    def drain(self, vessel: str) -> None: ...


class Sensors(Protocol):
    def scale(self) -> ScaleReading:
        """The latest filtered scale reading (perception's stream)."""
        ...

    def temperature(self) -> TemperatureReading: ...


class Motion(Protocol):
    def ground(self) -> WorldState: ...

    def plan(self, world: WorldState, goal: Goal, tool: str, q_start: Joints) -> PlanReply: ...
