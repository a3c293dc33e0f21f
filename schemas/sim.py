"""Messages and routes of the sim service. See schemas/keys.py for the key layout.

Frames: every pose is in the arm base frame (``frame="base"``: x toward the grid, y left, z up,
origin at the arm base on the table top). Joint order is ``models.ARM_JOINTS`` (j1..j6).
Ground truth (``VesselContents``, ``GroundTruthPoses``) is for evaluation only: perception and
skills must learn the world from cameras and sensors. Every ``header.stamp_ns`` is sim time.

Long commands follow the action pattern of ``schemas.skills``: ``sim/rpc/trajectory`` and
``sim/rpc/dispense`` reply ``Accepted`` at once (``goal_id`` = the caller's request id) and exactly
one done event (``TrajectoryResult``, ``DispenseResult``) follows with that goal id. A second goal of
the same kind while one runs is refused (``invalid_request``, naming the running goal).

Camera routes are binary: the payload is the raw rgb8 image (row-major, top row first), the
attachment is the JSON ``FrameHeader``; subscribers get ``(FrameHeader, bytes)``.
"""

from __future__ import annotations

from typing import Literal

from schemas.base import Accepted, Header, Message, Pose
from schemas.keys import MOVE_RATE, STREAM_RATE, Route
from schemas.llm import InventoryItem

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
    """JSON companion of a camera frame; the pixels travel as raw bytes (``encoding``, row-major, top row
    first), ``width_px * height_px * 3`` of them."""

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
    """Ground truth contents of every vessel plus the totals (evaluation only).

    ``total_liquid_mass_g`` is what is in the vessels plus what was spilled; the dosing pump adds to
    it (``dispensed_ml``) and the drain takes from it (``drained_ml``), so
    ``total - dispensed mass + drained mass`` never changes.
    """

    header: Header
    vessels: tuple[VesselContent, ...]
    spilled_ml: float
    total_liquid_mass_g: float
    dispensed_ml: float = 0.0
    drained_ml: float = 0.0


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
    Between waypoints the target is a cubic Hermite interpolant (velocities from finite differences).

    ``allowed_contacts``: objects the arm or tool may touch on the way without it counting as an
    unexpected contact (the object an approach ends at; the held object is always allowed)."""

    t_s: tuple[float, ...]
    q_rad: tuple[tuple[float, ...], ...]
    allowed_contacts: tuple[str, ...] = ()


class UnexpectedContact(Message, frozen=True, kw_only=True):
    """A robot geom (arm link or mounted tool part) that touched something it should not have.

    ``robot_geom``: the MuJoCo geom (``fr5_link3_geom``, ``two_finger_pad0``, ...); ``robot_part``: its
    body (``fr5_link3``, ``tool_two_finger``); ``other``: the object id or fixed thing (``table``,
    ``scale``, ``stirrer``, a parked tool ``tool_suction``, ``stir_bar``); ``first_s``: trajectory time
    of the first touch; ``max_depth_m``: the deepest penetration seen (the arm passes through, so
    depth says how bad it was)."""

    robot_geom: str
    robot_part: str
    other: str
    first_s: float
    max_depth_m: float


class TrajectoryResult(Message, frozen=True, kw_only=True):
    """Outcome of a trajectory goal (``sim/event/trajectory_done``; ``goal_id`` = the request id).

    ``completed`` is False when it was stopped, replaced or cut short by a reset (``detail`` says
    which). ``final_error_rad`` is the largest joint error to the last waypoint when it ended.
    ``contacts`` lists every unexpected contact; a trajectory with contacts still completes (the
    skill decides what that means). ``slipped``: objects that slipped out of the grasp while it ran
    (pushed past the tool's grip force limit); the tool's touching such an object afterwards is part
    of the slip, not listed in ``contacts``."""

    header: Header
    completed: bool
    duration_s: float
    max_tracking_error_rad: float
    final_error_rad: float
    goal_id: str = ""
    contacts: tuple[UnexpectedContact, ...] = ()
    slipped: tuple[str, ...] = ()
    detail: str = ""


class WristVelocity(Message, frozen=True, kw_only=True):
    """Hold ``joint`` at ``velocity_rad_s`` for ``duration_s`` of sim time (closed-loop pouring).
    Refused while a trajectory runs."""

    joint: WristJoint = "j6"
    velocity_rad_s: float
    duration_s: float = 0.1


class PathVelocity(Message, frozen=True, kw_only=True):
    """Move the arm along ``path_rad`` (joint configurations, rad, joined by straight lines) at
    ``rate_per_s`` path points per second (negative: backwards) for ``duration_s`` of sim time,
    starting from the point of the path nearest the current joint targets, and stopping at its
    ends. The closed-loop pour tilts the held vessel about its lip this way, along the plan's Pour
    segment. Refused while a trajectory runs."""

    path_rad: tuple[tuple[float, float, float, float, float, float], ...]
    rate_per_s: float
    duration_s: float = 0.1


class StopArm(Message, frozen=True, kw_only=True):
    """Halt the arm where it is now (ends a running trajectory with ``completed=False``)."""

    reason: str = ""


class ArmStopped(Message, frozen=True, kw_only=True):
    header: Header
    stopped_goal: str | None
    position_rad: tuple[float, ...]


class GripperCommand(Message, frozen=True, kw_only=True):
    action: Literal["open", "close"]


class SuctionCommand(Message, frozen=True, kw_only=True):
    on: bool


class ToolCommand(Message, frozen=True, kw_only=True):
    """Couple the tool docked under the flange, or release the mounted one into its rack slot."""

    action: Literal["couple", "release"]
    tool: ToolSlot


class HotplateSetpoint(Message, frozen=True, kw_only=True):
    """Heater setpoint (°C; None = heater off) and stirrer speed (rpm; 0 = off)."""

    temp_c: float | None = None
    stir_rpm: float = 0.0


class PosesRequest(Message, frozen=True, kw_only=True):
    objects: tuple[str, ...] = ()


class CaptureRequest(Message, frozen=True, kw_only=True):
    """Render ``cameras`` now (empty: all) and publish them on their routes."""

    cameras: tuple[str, ...] = ()


class CaptureReply(Message, frozen=True, kw_only=True):
    """The headers of the frames just published (same stamp: one instant of sim time)."""

    header: Header
    frames: tuple[FrameHeader, ...]


class DispenseRequest(Message, frozen=True, kw_only=True):
    """Dosing pump over the scale: add ``volume_ml`` of ``reagent`` to ``vessel`` (standing on the scale)
    at ``flow_ml_s``. The pump stops by itself at ``volume_ml``; ``sim/rpc/dispense_stop`` stops it early
    (a skill closing the loop on the scale asks for more than it wants and stops at the mass)."""

    vessel: str
    reagent: str
    volume_ml: float
    flow_ml_s: float = 1.0


class DispenseResult(Message, frozen=True, kw_only=True):
    """Outcome of a dispense goal (``sim/event/dispense_done``). ``spilled_ml``: what left the nozzle
    while the vessel was not under it (lifted off the scale mid-dose)."""

    header: Header
    goal_id: str
    vessel: str
    reagent: str
    requested_ml: float
    dispensed_ml: float
    spilled_ml: float
    completed: bool
    detail: str = ""


class DispenseStop(Message, frozen=True, kw_only=True):
    reason: str = ""


class DispenseStopped(Message, frozen=True, kw_only=True):
    """Reply of ``dispense_stop``: the stopped goal (None when the pump was idle) and what it delivered."""

    header: Header
    stopped_goal: str | None
    dispensed_ml: float


class DrainRequest(Message, frozen=True, kw_only=True):
    """Empty ``vessel`` in place and, with ``solvent``, rinse it with ``rinse_ml`` of that solvent
    (drained too). Everything removed is accounted as drained, never as spilled."""

    vessel: str
    solvent: str | None = None
    rinse_ml: float = 10.0


class DrainReply(Message, frozen=True, kw_only=True):
    header: Header
    vessel: str
    drained_ml: float
    rinse_ml: float
    drained_parts_ml: dict[str, float]


class ManifestRequest(Message, frozen=True, kw_only=True):
    pass


class Manifest(Message, frozen=True, kw_only=True):
    """The inventory declared at the last reset, as a chemist keys it into the lab notebook: every
    labware object with its kind and, for vessels, the volume and reagent it was filled with. It is
    *declared*, not sensed: it does not change as liquid moves (``contents`` is the ground truth)."""

    header: Header
    seed: int | None
    items: tuple[InventoryItem, ...]


CLOCK = Route("sim", "state", "clock", SimClock, doc="sim time, 50 Hz of sim time")
JOINTS = Route("sim", "state", "joints", JointStates, doc="arm joint states, 50 Hz")
TOOL = Route("sim", "state", "tool", ToolState, doc="mounted tool, grip and held object: on change and 5 Hz")
SCALE_RAW = Route("sim", "state", "scale", ScaleRaw, doc="raw scale reading, 50 Hz")
HOTPLATE_RAW = Route("sim", "state", "hotplate", HotplateRaw, doc="raw hotplate-stirrer reading, 10 Hz")
# a frame is width x height x 3 bytes (1280 x 960: 3.7 MB), far past the default payload limit
FRAME_MAX_BYTES = 64 << 20
CAM1 = Route("sim", "state", "cam1", FrameHeader, lossy=True, binary=True, max_request_bytes=FRAME_MAX_BYTES,
             doc="camera 1: rgb8 pixels in the payload, FrameHeader in the attachment")
CAM2 = Route("sim", "state", "cam2", FrameHeader, lossy=True, binary=True, max_request_bytes=FRAME_MAX_BYTES,
             doc="camera 2: rgb8 pixels in the payload, FrameHeader in the attachment")
CONTENTS = Route("sim", "state", "contents", VesselContents, doc="ground-truth contents, 2 Hz (evaluation only)")
CAMERAS: dict[str, Route] = {"cam1": CAM1, "cam2": CAM2}

RESET = Route("sim", "rpc", "reset", ResetRequest, ResetReply, doc="reset to a scene from a seed")
TRAJECTORY = Route("sim", "rpc", "trajectory", JointTrajectory, Accepted, doc="action: execute a joint trajectory",
                   rate=MOVE_RATE)
TRAJECTORY_DONE = Route("sim", "event", "trajectory_done", TrajectoryResult, doc="one per trajectory goal")
STOP = Route("sim", "rpc", "stop", StopArm, ArmStopped, doc="halt the arm where it is")
WRIST_VELOCITY = Route("sim", "cmd", "wrist_velocity", WristVelocity, doc="wrist joint velocity for pouring",
                       rate=STREAM_RATE)
PATH_VELOCITY = Route("sim", "cmd", "path_velocity", PathVelocity, doc="move along a joint path (pouring)",
                      rate=STREAM_RATE)
GRIPPER = Route("sim", "rpc", "gripper", GripperCommand, ToolState, doc="open or close the mounted gripper",
                rate=MOVE_RATE)
SUCTION = Route("sim", "rpc", "suction", SuctionCommand, ToolState, doc="vacuum on or off", rate=MOVE_RATE)
TOOL_CHANGE = Route("sim", "rpc", "tool", ToolCommand, ToolState, doc="couple or release a tool at the rack",
                    rate=MOVE_RATE)
HOTPLATE = Route("sim", "rpc", "hotplate", HotplateSetpoint, HotplateRaw, doc="heater and stirrer setpoints",
                  rate=MOVE_RATE)
POSES = Route("sim", "rpc", "poses", PosesRequest, GroundTruthPoses, doc="ground-truth poses (evaluation only)")
CAPTURE = Route("sim", "rpc", "capture", CaptureRequest, CaptureReply, doc="render and publish the cameras now")
DISPENSE = Route("sim", "rpc", "dispense", DispenseRequest, Accepted, doc="action: dosing pump over the scale",
                 rate=MOVE_RATE)
DISPENSE_DONE = Route("sim", "event", "dispense_done", DispenseResult, doc="one per dispense goal")
DISPENSE_STOP = Route("sim", "rpc", "dispense_stop", DispenseStop, DispenseStopped, doc="stop the dosing pump now")
DRAIN = Route("sim", "rpc", "drain", DrainRequest, DrainReply, doc="empty and rinse a vessel in place",
               rate=MOVE_RATE)
MANIFEST = Route("sim", "rpc", "manifest", ManifestRequest, Manifest, doc="inventory declared at reset")

ROUTES: tuple[Route, ...] = (
    CLOCK, JOINTS, TOOL, SCALE_RAW, HOTPLATE_RAW, CAM1, CAM2, CONTENTS,
    RESET, TRAJECTORY, TRAJECTORY_DONE, STOP, WRIST_VELOCITY, PATH_VELOCITY, GRIPPER, SUCTION, TOOL_CHANGE, HOTPLATE,
    POSES, CAPTURE, DISPENSE, DISPENSE_DONE, DISPENSE_STOP, DRAIN, MANIFEST,
)
