"""A fake lab for the skills: the pour plant behind the Arm, Clock and Sensors ports, a hotplate
with first-order dynamics, a pump; every call is recorded."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from bench.pour_plant import PourPlant
from schemas.base import Header, Pose
from schemas.perception import ScaleReading, TemperatureReading
from schemas.sim import HotplateRaw, JointTrajectory, ToolState, TrajectoryResult, UnexpectedContact
from services.perception.filters import SCALE_FILTER
from services.skills.ports import Joints


@dataclass
class FakeResult:
    completed: bool = True
    max_tracking_error_rad: float = 0.01
    contacts: tuple[UnexpectedContact, ...] = ()
    slipped: tuple[str, ...] = ()


@dataclass
class FakeLab:
    plant: PourPlant
    q: list[float] = field(default_factory=lambda: [0.0, -1.2, 1.4, -0.2, 1.57, 0.0])
    mounted: str | None = "two_finger"
    held: str | None = None
    within_reach: str | None = "beaker_A"
    calls: list[str] = field(default_factory=list)
    results: list[FakeResult] = field(default_factory=list)
    rate: float = 0.0
    rpm: float = 0.0
    rpm_set: float = 0.0
    temp: float = 20.0
    temp_set: float | None = None
    on_plate: str | None = "flask_B"
    bar_inside: bool = True
    pump_g_s: float = 0.0
    pumped_g: float = 0.0

    # Clock
    def now_s(self) -> float:
        return self.plant.t

    def sleep_s(self, sim_seconds: float) -> None:
        steps = max(1, round(sim_seconds / 0.01))
        for _ in range(steps):
            before = self.plant.tilt
            self.plant.step(0.01, self.rate)
            self.q[5] += self.plant.tilt - before  # the wrist's j6 carries the tilt
            self.rpm += (self.rpm_set - self.rpm) * (1 - math.exp(-0.01 / 1.5))
            target = self.temp_set if self.temp_set is not None else 20.0
            self.temp += (target - self.temp) * (1 - math.exp(-0.01 / 20.0))
            self.plant.tare_g += self.pump_g_s * 0.01
            self.pumped_g += self.pump_g_s * 0.01

    # Arm
    def run(self, trajectory: JointTrajectory) -> TrajectoryResult:
        self.calls.append(f"run {len(trajectory.q_rad)}")
        self.q = list(trajectory.q_rad[-1])
        r = self.results.pop(0) if self.results else FakeResult()
        return r  # type: ignore[return-value]

    def path_rate(self, path: Sequence[Joints], rate_per_s: float, duration_s: float) -> None:
        """The fake's pour paths turn j6 only (the plant's tilt): the rate along the path is a j6 rate."""
        self.rate = rate_per_s * (path[-1][5] - path[0][5]) / (len(path) - 1)

    def stop(self) -> None:
        self.calls.append("stop")
        self.rate = 0.0

    def joints(self) -> Joints:
        return tuple(self.q)  # type: ignore[return-value]

    def tool_state(self) -> ToolState:
        opening = 0.0 if self.held is not None or self.mounted in (None, "suction") else 0.1
        return ToolState(header=Header(), mounted=self.mounted, opening_m=opening, closed=self.held is not None,  # type: ignore[arg-type]
                         suction_on=False, held_object=self.held, T_base_tcp=Pose(position_m=(0.0, 0.0, 0.0)))

    def grip(self, close: bool) -> ToolState:
        """Closing takes hold of ``within_reach`` (None: nothing there to grasp)."""
        self.calls.append("grip close" if close else "grip open")
        self.held = self.within_reach if close else None
        return self.tool_state()

    def suction(self, on: bool) -> ToolState:
        self.calls.append("suction on" if on else "suction off")
        self.held = self.within_reach if on else None
        return self.tool_state()

    # Sensors
    def scale(self) -> ScaleReading:
        return ScaleReading(header=Header(stamp_ns=int(self.plant.t * 1e9)), mass_g=self.plant.filtered(),
                            raw_g=self.plant.filtered(), settled=True, delay_s=SCALE_FILTER.predicted_delay_s())

    def temperature(self) -> TemperatureReading:
        return TemperatureReading(header=Header(stamp_ns=int(self.plant.t * 1e9)), temp_c=self.temp, raw_c=self.temp,
                                  delay_s=1.15)

    # Devices
    def hotplate(self, temp_c: float | None, rpm: float) -> None:
        self.calls.append(f"hotplate {temp_c} {rpm:g}")
        self.temp_set, self.rpm_set = temp_c, rpm

    def hotplate_state(self) -> HotplateRaw:
        return HotplateRaw(header=Header(), plate_temp_c=self.temp, setpoint_c=self.temp_set, stirrer_rpm=self.rpm,
                           rpm_setpoint=self.rpm_set, vessel_on_plate=self.on_plate,
                           stirring=self.bar_inside and self.on_plate is not None and self.rpm > 1)

    def dispense(self, vessel: str, reagent: str, volume_ml: float) -> None:
        self.calls.append(f"dispense {vessel}")
        self.pump_g_s = 2.0

    def stop_dispense(self) -> None:
        self.calls.append("stop_dispense")
        self.pump_g_s = 0.0

    def drain(self, vessel: str) -> None:
        self.calls.append(f"drain {vessel}")
