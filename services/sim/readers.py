"""Typed state readers of the ``Lab`` (message types from ``schemas.sim``)."""

from __future__ import annotations

import pathlib
import time

import mujoco
import numpy as np

from schemas.base import Header
from schemas.calibration import CalibrationFile
from schemas.sim import (
    FrameHeader,
    GroundTruthPoses,
    HotplateRaw,
    JointStates,
    ObjectPose,
    ScaleRaw,
    SimClock,
    ToolState,
    VesselContent,
    VesselContents,
)
from services.sim import cameras
from services.sim.base import LabBase, SimError, _pose


class ReadersMixin(LabBase):
    @property
    def steps(self) -> int:
        """Physics steps since the last reset."""
        return self._step_count

    def header(self) -> Header:
        """A header stamped with the sim time now."""
        return self._header()

    def clock(self) -> SimClock:
        wall0, sim0 = self._wall_mark
        now = time.perf_counter()
        rtf = (self.d.time - sim0) / (now - wall0) if now > wall0 else 0.0
        return SimClock(
            header=self._header(), sim_time_ns=round(self.d.time * 1e9), step=self._step_count, real_time_factor=rtf
        )

    def joint_states(self) -> JointStates:
        d = self.d
        return JointStates(
            header=self._header(),
            position_rad=tuple(float(a) for a in d.qpos[self._arm_qadr]),
            velocity_rad_s=tuple(float(a) for a in d.qvel[self._arm_vadr]),
            effort_nm=tuple(float(a) for a in d.actuator_force[self._arm_act]),
        )

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) m and rotation (3, 3): the mounted tool's TCP, or the bare flange."""
        d = self.d
        if self.mounted is None:
            return d.site_xpos[self._flange].copy(), d.site_xmat[self._flange].reshape(3, 3).copy()
        s = self._tcp_site[self.mounted]
        return d.site_xpos[s].copy(), d.site_xmat[s].reshape(3, 3).copy()

    def tool_state(self) -> ToolState:
        opening = 0.0
        if self.mounted in ("two_finger", "three_finger"):
            qs = [float(self.d.qpos[a]) for a in self._finger_q[self.mounted]]
            opening = 2 * float(np.mean(qs))
        p, R = self.tcp_pose()
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, R.ravel())
        return ToolState(
            header=self._header(),
            mounted=self.mounted,
            opening_m=opening,
            closed=self.closed,
            suction_on=self.suction_on,
            held_object=self.held,
            T_base_tcp=_pose(p, q),
        )

    def scale_raw(self) -> ScaleRaw:
        return ScaleRaw(header=self._header(), mass_g=self.scale.reading_g, stable=self.scale.stable)

    def hotplate_raw(self) -> HotplateRaw:
        hp = self.hotplate
        return HotplateRaw(
            header=self._header(),
            plate_temp_c=hp.thermocouple_c(),
            setpoint_c=hp.setpoint_c,
            stirrer_rpm=hp.rpm,
            rpm_setpoint=hp.rpm_setpoint,
            vessel_on_plate=self.vessel_on_plate(),
            stirring=self.stirring(),
        )

    def contents(self) -> VesselContents:
        vs = []
        for v, c in self.liquid.contents.items():
            vs.append(
                VesselContent(
                    object_id=v,
                    volume_ml=c.volume_ml,
                    mass_g=c.mass_g,
                    parts_ml=dict(c.parts_ml),
                    viscosity_cp=c.viscosity_cp,
                    temp_c=c.temp_c,
                    stir_bar_inside=self.bar_in == v,
                    spilled_ml=self.liquid.spilled_by.get(v, 0.0),
                )
            )
        return VesselContents(
            header=self._header(),
            vessels=tuple(vs),
            spilled_ml=sum(self.liquid.spilled_ml.values()),
            total_liquid_mass_g=self.liquid.total_mass_g,
            dispensed_ml=sum(self.liquid.dispensed_ml.values()),
            drained_ml=sum(self.liquid.drained_ml.values()),
        )

    def poses(self, objects: tuple[str, ...] = ()) -> GroundTruthPoses:
        names = objects or (*self.scene.objects, "stir_bar")
        unknown = [o for o in names if o not in self._body]
        if unknown:
            raise SimError("unknown_object", f"unknown object {unknown[0]!r}", unknown[0])
        d = self.d
        out = tuple(ObjectPose(object_id=o, T_base_obj=_pose(d.xpos[self._body[o]], d.xquat[self._body[o]])) for o in names)
        return GroundTruthPoses(header=self._header(), objects=out)

    def render(self, cam: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB frame of ``cam``; the renderer is created on first use."""
        if self._rig is None:
            self._rig = cameras.CameraRig(self.m, self.scene.cameras, self.intrinsics)
        return self._rig.render(self.d, cam)

    def frame(self, cam: str) -> tuple[FrameHeader, bytes]:
        """A camera frame as it goes on the bus: the JSON header and the rgb8 pixels, top row first."""
        img = self.render(cam)
        h, w, _ = img.shape
        return FrameHeader(header=self._header(), camera=cam, width_px=w, height_px=h), img.tobytes()

    def calibration(self) -> CalibrationFile:
        return cameras.calibration(self.m, self.d, self.scene.cameras, self.intrinsics, self.camera_rate_hz)

    def write_calibration(self, path: pathlib.Path) -> None:
        cameras.write_calibration(path, self.calibration())

    def close(self) -> None:
        if self._rig is not None:
            self._rig.close()
            self._rig = None
