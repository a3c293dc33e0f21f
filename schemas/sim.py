"""Messages and routes of the sim service. See schemas/keys.py for the key layout.

Frames: every pose is in the arm base frame (``frame="base"``: x toward the grid, y left, z up,
origin at the arm base on the table top). Joint order is ``models.ARM_JOINTS`` (j1..j6).
Ground truth (``VesselContents``, ``GroundTruthPoses``) is for evaluation only: perception and
skills must learn the world from cameras and sensors.
"""

from __future__ import annotations

from typing import Literal

from schemas.base import Header, Message, Pose
from schemas.keys import Route

ToolSlot = Literal["two_finger", "three_finger", "suction"]
WristJoint = Literal["j4", "j5", "j6"]


class SimClock(Message, frozen=True, kw_only=True):
    """Sim time. ``real_time_factor`` is the achieved sim/wall ratio over the last second."""

    header: Header
    sim_time_ns: int
    step: int
    real_time_factor: float


class JointStates(Message, frozen=True, kw_only=True):
    """Arm joints j1..j6: position (rad), velocity (rad/s), actuator effort (N m)."""

    header: Header
    position_rad: tuple[float, ...]
    velocity_rad_s: tuple[float, ...]
    effort_nm: tuple[float, ...]


class ToolState(Message, frozen=True, kw_only=True):
    """Mounted tool (None when bare flange), its grip opening (m), vacuum, and the held object."""

    header: Header
    mounted: ToolSlot | None
    opening_m: float
    closed: bool
    suction_on: bool
    held_object: str | None
    T_base_tcp: Pose


class ScaleRaw(Message, frozen=True, kw_only=True):
    """Displayed scale reading (g, 0.01 g steps, with noise, latency and settling)."""

    header: Header
    mass_g: float
    stable: bool


class HotplateRaw(Message, frozen=True, kw_only=True):
    """Raw hotplate-stirrer telemetry. ``stirring`` is true only when a stir bar sits in a vessel on the plate."""

    header: Header
    plate_temp_c: float
    setpoint_c: float | None
    stirrer_rpm: float
    rpm_setpoint: float
    vessel_on_plate: str | None
    stirring: bool


class FrameHeader(Message, frozen=True, kw_only=True):
    """JSON companion of a camera frame; the pixels travel as raw bytes (``encoding``, row-major, top row first)."""

    header: Header
    camera: str
    width_px: int
    height_px: int
    encoding: Literal["rgb8"] = "rgb8"


class VesselContent(Message, frozen=True, kw_only=True):
    object_id: str
    volume_ml: float
    mass_g: float
    parts_ml: dict[str, float]
    viscosity_cp: float
    temp_c: float
    stir_bar_inside: bool
    spilled_ml: float


class VesselContents(Message, frozen=True, kw_only=True):
    """Ground truth contents of every vessel plus the total spilled (evaluation only)."""

    header: Header
    vessels: tuple[VesselContent, ...]
    spilled_ml: float
    total_liquid_mass_g: float


class ObjectPose(Message, frozen=True, kw_only=True):
    object_id: str
    T_base_obj: Pose


class GroundTruthPoses(Message, frozen=True, kw_only=True):
    """Ground-truth poses of every labware object and the stir bar (evaluation only)."""

    header: Header
    objects: tuple[ObjectPose, ...]


class ResetRequest(Message, frozen=True, kw_only=True):
    """Reset to the default scene (``seed`` None) or a randomised one drawn from ``seed``."""

    seed: int | None = None


class ResetReply(Message, frozen=True, kw_only=True):
    header: Header
    seed: int | None
    arm_q_rad: tuple[float, ...]
    cells: dict[str, str]


class JointTrajectory(Message, frozen=True, kw_only=True):
    """Waypoints ``q_rad[k]`` (6 values each) reached at ``t_s[k]`` after the start (t_s[0] = 0, increasing).
    Between waypoints the target is a cubic Hermite interpolant (velocities from finite differences)."""

    t_s: tuple[float, ...]
    q_rad: tuple[tuple[float, ...], ...]


class TrajectoryResult(Message, frozen=True, kw_only=True):
    header: Header
    completed: bool
    duration_s: float
    max_tracking_error_rad: float
    final_error_rad: float


class WristVelocity(Message, frozen=True, kw_only=True):
    """Hold ``joint`` at ``velocity_rad_s`` for ``duration_s`` of sim time (closed-loop pouring)."""

    joint: WristJoint = "j6"
    velocity_rad_s: float
    duration_s: float = 0.1


class GripperCommand(Message, frozen=True, kw_only=True):
    action: Literal["open", "close"]


class SuctionCommand(Message, frozen=True, kw_only=True):
    on: bool


class ToolCommand(Message, frozen=True, kw_only=True):
    """Couple the tool docked under the flange, or release the mounted one into its rack slot."""

    action: Literal["couple", "release"]
    tool: ToolSlot


class ToolReply(Message, frozen=True, kw_only=True):
    header: Header
    mounted: ToolSlot | None


class HotplateSetpoint(Message, frozen=True, kw_only=True):
    """Heater setpoint (°C; None = heater off) and stirrer speed (rpm; 0 = off)."""

    temp_c: float | None = None
    stir_rpm: float = 0.0


class PosesRequest(Message, frozen=True, kw_only=True):
    objects: tuple[str, ...] = ()


ROUTES: tuple[Route, ...] = (
    Route("sim", "state", "clock", SimClock, doc="sim time, published every tick"),
    Route("sim", "state", "joints", JointStates, doc="arm joint states"),
    Route("sim", "state", "tool", ToolState, doc="mounted tool, grip and held object"),
    Route("sim", "state", "scale", ScaleRaw, doc="raw scale reading"),
    Route("sim", "state", "hotplate", HotplateRaw, doc="raw hotplate-stirrer reading"),
    Route("sim", "state", "cam1", FrameHeader, doc="camera 1 frame header; pixels in the payload"),
    Route("sim", "state", "cam2", FrameHeader, doc="camera 2 frame header; pixels in the payload"),
    Route("sim", "state", "contents", VesselContents, doc="ground-truth contents (evaluation only)"),
    Route("sim", "rpc", "reset", ResetRequest, ResetReply, doc="reset to a scene from a seed"),
    Route("sim", "rpc", "trajectory", JointTrajectory, TrajectoryResult, doc="execute a joint trajectory"),
    Route("sim", "cmd", "wrist_velocity", WristVelocity, doc="wrist joint velocity for pouring"),
    Route("sim", "rpc", "gripper", GripperCommand, ToolReply, doc="open or close the mounted gripper"),
    Route("sim", "rpc", "suction", SuctionCommand, ToolReply, doc="vacuum on or off"),
    Route("sim", "rpc", "tool", ToolCommand, ToolReply, doc="couple or release a tool at the rack"),
    Route("sim", "rpc", "hotplate", HotplateSetpoint, HotplateRaw, doc="heater and stirrer setpoints"),
    Route("sim", "rpc", "poses", PosesRequest, GroundTruthPoses, doc="ground-truth poses (evaluation only)"),
)
