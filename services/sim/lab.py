"""``Lab``: the MuJoCo lab's pure core. It owns MjModel/MjData, steps deterministically and
exposes typed state readers and commands (message types from ``schemas.sim``).

Time: ``step(n)`` advances n physics steps of ``TIMESTEP_S``; devices (grasp gate, liquid,
scale, hotplate, stir bar) update every ``device_dt_s``. Real-time pacing is the service's job.

Parts: ``motion.py`` (trajectories, stop, wrist velocity, tracking error, unexpected contacts),
``effectors.py`` (tool change, touch-gated grasp, grip limit), ``devices.py`` (dosing pump, drain,
declared inventory), ``readers.py`` (typed state readers), ``base.py`` (config, ``SimError``,
shared attributes).
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from models import ARM_JOINTS, FLANGE_SITE, TOOL_NAMES, ToolName, load_labware, load_layout, load_tools
from schemas.sim import ResetReply
from services.sim import cameras
from services.sim.base import LabConfig, SimError, _as_float, _as_int, _xyz
from services.sim.contacts import ContactWatch
from services.sim.devices import DevicesMixin
from services.sim.effectors import EffectorsMixin
from services.sim.hotplate import HotplateModel
from services.sim.liquid import CARRY_SPEED_M_S, Contents, LiquidState, VesselFrame, VesselShape, reagent_names
from services.sim.motion import MotionMixin
from services.sim.placement import ScenePlan, default_plan, load_stir_bar, random_plan
from services.sim.readers import ReadersMixin
from services.sim.scale import ScaleModel
from services.sim.scene import SCALE_PLATE_MASS_KG, TIMESTEP_S, WRIST_BODY, build_scene, quat_yaw

G = 9.81
SETTLE_S = 0.3


def check_seed(seed: int | None) -> None:
    """Refuse a seed that numpy's generator cannot take (a negative one) before anything is reset."""
    if seed is not None and seed < 0:
        raise SimError("invalid_request", f"reset: seed {seed} is negative; a seed is a whole number >= 0")


class Lab(MotionMixin, EffectorsMixin, DevicesMixin, ReadersMixin):
    """The simulated lab. Not thread-safe: the service shell owns one and calls it from one thread."""

    def __init__(self, config: LabConfig | None = None) -> None:
        self.config = config or LabConfig()
        self.scene = build_scene()
        self.m = mujoco.MjModel.from_xml_string(self.scene.xml, self.scene.assets)
        self.d = mujoco.MjData(self.m)
        m = self.m
        lw, tools = load_labware(), load_tools()
        self._arm_qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS])
        self._arm_vadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in ARM_JOINTS])
        self._arm_act = np.array([m.actuator(f"a{i + 1}").id for i in range(6)])
        self._flange = m.site(FLANGE_SITE).id
        self._wrist = m.body(WRIST_BODY).id
        self._eq = {m.eq(i).name: i for i in range(m.neq)}
        self._body = {o: m.body(o).id for o in (*self.scene.objects, "stir_bar")}
        self._geom_obj = {m.geom(f"{o}_geom").id: o for o in self.scene.objects}
        self._geom_obj[m.geom("stir_bar_geom").id] = "stir_bar"
        self._obj_geom = {o: g for g, o in self._geom_obj.items()}
        self._conaffinity0 = m.geom_conaffinity.copy()
        self._pads = {t: {m.geom(g).id for g in p.pad_geoms} for t, p in self.scene.tools.items()}
        tool_parts = self.scene.tools.items()
        self._finger_pads = {t: [m.geom(g).id for g in p.pad_geoms][: len(p.finger_actuators)] for t, p in tool_parts}
        self._finger_act = {t: [m.actuator(a).id for a in p.finger_actuators] for t, p in self.scene.tools.items()}
        self._finger_q = {t: [m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in self._finger_act[t]] for t in self.scene.tools}
        self._tool_body: dict[str, int] = {t: m.body(f"tool_{t}").id for t in TOOL_NAMES}
        self._tcp_site: dict[str, int] = {t: m.site(f"{t}_tcp").id for t in TOOL_NAMES}
        self._tcp_offset: dict[str, float] = {t: tools.tools[t].flange_to_tcp_m for t in TOOL_NAMES}
        self._spec = {o: lw.kinds[lw.kind_of(o)] for o in self.scene.objects}
        self._shapes = {
v: VesselShape.of_kind(self._spec[v]) for v in self.scene.vessels
        }
        self._vessel_ids = np.array([self._body[v] for v in self.scene.vessels])
        self._vessel_half_h = np.array([self._spec[v].height_m / 2 for v in self.scene.vessels])
        self._vessel_lip_r = np.array([self._shapes[v].lip_radius_m for v in self.scene.vessels])
        self._vessel_r_eff = np.array([self._shapes[v].radius_m for v in self.scene.vessels])
        self._mass0 = {o: float(m.body_mass[self._body[o]]) for o in self.scene.objects}
        self._inertia0 = {o: m.body_inertia[self._body[o]].copy() for o in self.scene.objects}
        self._sensor_adr = m.sensor_adr[m.sensor("scale_force").id]
        self._gravcomp0 = m.body_gravcomp.copy()
        self._bar = load_stir_bar()
        layout = load_layout()
        st = layout.equipment["stirrer"]
        self._plate_xy = np.array(layout.grid.centre(st.cell))
        self._plate_half = np.array(st.size_m[:2]) / 2
        self._plate_top = st.size_m[2]
        sc = layout.equipment["scale"]
        self._scale_xy = np.array(layout.grid.centre(sc.cell))
        self._scale_half = np.array(sc.size_m[:2]) / 2
        self._scale_top = sc.size_m[2]
        self._watch = ContactWatch(m, self.scene.objects)
        cams = layout.cameras
        self.intrinsics = cameras.intrinsics_from_fovy(
            _as_int(cams["width_px"]), _as_int(cams["height_px"]), _as_float(cams["fovy_deg"])
        )
        self.camera_rate_hz = _as_float(cams["rate_hz"])
        self._rig: cameras.CameraRig | None = None
        self._steps_per_tick = max(1, round(self.config.device_dt_s / TIMESTEP_S))
        self._wall_mark = (time.perf_counter(), 0.0)
        self.reset(None)

    def reset(self, seed: int | None) -> ResetReply:
        """Reset to the default scene (seed None) or a random one from ``seed``; same seed, same scene.

        A random draw is kept only if every tag is detected by at least one camera (``tags_visible``),
        as a lab technician would turn the labels toward the cameras; otherwise the next draw from
        the same generator is tried. Raises SimError("internal") after ``max_draws`` draws.
        """
        rng = np.random.default_rng(0 if seed is None else [1, seed])
        if seed is None:
            self._apply(default_plan(), rng, seed)
        else:
            draws = 0
            while True:
                draws += 1
                self._apply(random_plan(rng), rng, seed)
                if not self.config.require_visible_tags or not self.tags_hidden():
                    break
                if draws >= self.config.max_draws:
                    raise SimError("internal", f"seed {seed}: no draw with every tag visible in {draws} tries")
            self.draws = draws
        return self._reset_reply()

    def set_scene(self, plan: ScenePlan) -> ResetReply:
        """Reset to ``plan`` exactly: its placements and arm configuration, water at ``plan.fills_ml`` in
        each vessel (0 where not given), every tool in the rack. The manifest's seed is None."""
        self._apply(plan, np.random.default_rng(0), None)
        return self._reset_reply()

    def _reset_reply(self) -> ResetReply:
        plan = self.plan
        cells = {p.object_id: p.cell for p in plan.placements if p.cell is not None}
        return ResetReply(header=self._header(), seed=self.seed, arm_q_rad=tuple(plan.arm_q_rad), cells=cells)

    def tags_hidden(self) -> list[str]:
        """Objects whose tag neither camera's frame shows to ``cv2.aruco`` (AprilTag 36h11), in id order.

        A cheap ray-cast pre-check (``cameras.tag_view``) rejects hopeless scenes before rendering.
        """
        views = {
            o: [cameras.tag_view(self.m, self.d, self.intrinsics, c, o) for c in self.scene.cameras]
            for o in self.scene.objects
        }
        rough = [o for o, vs in views.items() if not any(v.facing() for v in vs)]
        if rough:
            return rough
        seen = set().union(*(cameras.detect_tags(self.render(c)) for c in self.scene.cameras))
        return [o for o, tid in load_labware().instances.items() if tid not in seen]

    def _apply(self, plan: ScenePlan, rng: np.random.Generator, seed: int | None) -> None:
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        d.eq_active[:] = 0
        m.body_gravcomp[:] = self._gravcomp0
        m.geom_conaffinity[:] = self._conaffinity0  # pad contacts switched off for a held object come back
        for p in plan.placements:
            a = m.jnt_qposadr[m.joint(f"{p.object_id}_free").id]
            d.qpos[a : a + 3] = (p.x_m, p.y_m, self._spec[p.object_id].full_height_m / 2)
            d.qpos[a + 3 : a + 7] = quat_yaw(p.yaw_rad)
        a = m.jnt_qposadr[m.joint("stir_bar_free").id]
        d.qpos[a : a + 3] = (*plan.stir_bar_xy_m, self._bar.radius_m)
        d.qpos[self._arm_qadr] = plan.arm_q_rad
        d.ctrl[self._arm_act] = plan.arm_q_rad
        self._q_target = np.array(plan.arm_q_rad, float)
        for t in TOOL_NAMES:
            for act in self._finger_act[t]:
                d.ctrl[act] = m.actuator_ctrlrange[act, 1]
            for qa in self._finger_q[t]:
                d.qpos[qa] = m.jnt_range[m.actuator_trnid[self._finger_act[t][0], 0], 1]
        mujoco.mj_forward(m, d)
        for t in TOOL_NAMES:
            self._lock_in_rack(t)
        self.mounted: ToolName | None = None
        self.closed = False
        self.suction_on = False
        self.held: str | None = None
        self.slipped: list[str] = []
        self._regrasp_blocked = False
        self.bar_in: str | None = None
        self._traj = None
        self._wrist_cmd = None
        self._path_cmd = None
        self._dose = None
        self.liquid = LiquidState(contents=self._initial_contents(plan, rng, seed), shapes=dict(self._shapes))
        self._declare()
        self._update_masses()
        self.scale = ScaleModel(self.config.scale, np.random.default_rng(rng.integers(2**32)))
        self.hotplate = HotplateModel(self.config.hotplate, np.random.default_rng(rng.integers(2**32)))
        self.seed, self.plan, self.draws = seed, plan, 1
        self.step(round(SETTLE_S / TIMESTEP_S))
        d.time = 0.0
        self._step_count = 0
        self._wall_mark = (time.perf_counter(), 0.0)

    def _initial_contents(self, plan: ScenePlan, rng: np.random.Generator, seed: int | None) -> dict[str, Contents]:
        names = reagent_names()
        out = {}
        for v in self.scene.vessels:
            r = "water" if seed is None else names[int(rng.integers(len(names)))]
            out[v] = Contents({r: plan.fills_ml.get(v, 0.0)}, self.config.hotplate.ambient_c)
        return out

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, running the devices every ``device_dt_s``."""
        m, d = self.m, self.d
        bad = mujoco.mjtWarning.mjWARN_BADQACC
        for _ in range(n):
            self._control()
            before, t_before = d.warning[bad].number, d.time
            mujoco.mj_step(m, d)
            if d.warning[bad].number != before or d.time < t_before:
                # MuJoCo has just reset the data to recover; the run is void, so say so loudly.
                raise SimError("internal", f"physics diverged at sim step {self._step_count} (bad accelerations)")
            self._step_count = getattr(self, "_step_count", 0) + 1
            if self._step_count % self._steps_per_tick == 0:
                self._devices(self._steps_per_tick * TIMESTEP_S)

    def run_for(self, seconds: float) -> None:
        self.step(max(0, round(seconds / TIMESTEP_S)))

    def _devices(self, dt: float) -> None:
        d = self.d
        self._grasp_gate()
        self._grip_limit()
        self._stir_bar()
        self._watch_contacts()
        self._pump_tick(dt)
        frames = self._vessel_frames()
        moved = self.liquid.step(dt, frames)
        if moved:
            self._update_masses()
        self.hotplate.step(dt)
        on_plate = self.vessel_on_plate()
        for v, c in self.liquid.contents.items():
            c.temp_c = self.hotplate.contents_step(c.temp_c, v == on_plate, dt)
        self.scale.sample(d.time, dt, self.scale_true_g())

    def scale_true_g(self) -> float:
        """Load on the scale plate from the force sensor (g): plate-to-housing force minus the plate's tare."""
        fz = float(self.d.sensordata[self._sensor_adr + 2])
        return (fz / G - SCALE_PLATE_MASS_KG) * 1000.0

    def _vessel_frames(self) -> dict[str, VesselFrame]:
        """Tilt (rad), lip and rim-centre points (base frame) of every vessel, vectorised over vessels."""
        d = self.d
        ids = self._vessel_ids
        axis = d.xmat[ids][:, [2, 5, 8]]  # third column of each row-major R: the vessel z axis (base frame)
        tilt = np.arccos(np.clip(axis[:, 2], -1.0, 1.0))
        top = d.xpos[ids] + axis * self._vessel_half_h[:, None]
        # Steepest-descent direction within the rim plane: -z with its axial part removed.
        down = -np.eye(3)[2] + axis * axis[:, 2:3]
        n = np.linalg.norm(down, axis=1)
        safe = np.where(n > 1e-9, n, 1.0)[:, None]
        lip = top + np.where((n > 1e-9)[:, None], down / safe, 0.0) * self._vessel_lip_r[:, None]
        out = {}
        for k, v in enumerate(self.scene.vessels):
            carried = False
            if self.held == v:
                # carried = both its centre and its lip move: a transport, which sloshes when
                # tilted. Turning it about its lip (a pour) or about its own middle (the wrist) is
                # not a transport and sloshes nothing.
                vel = np.zeros(6)
                mujoco.mj_objectVelocity(self.m, d, mujoco.mjtObj.mjOBJ_BODY, int(ids[k]), vel, 0)
                v_lip = vel[3:] + np.cross(vel[:3], lip[k] - d.xpos[ids[k]])
                carried = min(float(np.linalg.norm(v_lip)), float(np.linalg.norm(vel[3:]))) > CARRY_SPEED_M_S
            out[v] = VesselFrame(float(tilt[k]), _xyz(lip[k]), _xyz(top[k]), carried)
        return out

    def _update_masses(self) -> None:
        m = self.m
        for v, c in self.liquid.contents.items():
            b = self._body[v]
            new = self._mass0[v] + c.mass_g / 1000.0
            if abs(m.body_mass[b] - new) > 1e-12:
                m.body_inertia[b] = self._inertia0[v] * (new / self._mass0[v])
                m.body_mass[b] = new

    def vessel_on_plate(self) -> str | None:
        """The vessel standing on the hotplate's top (centre over the plate, base within 1 cm), if any."""
        p = self.d.xpos[self._vessel_ids]
        over = np.all(np.abs(p[:, :2] - self._plate_xy) < self._plate_half, axis=1)
        seated = np.abs(p[:, 2] - self._vessel_half_h - self._plate_top) < 0.01
        hits = np.flatnonzero(over & seated)
        return self.scene.vessels[int(hits[0])] if len(hits) else None

    def _stir_bar(self) -> None:
        if self.bar_in is not None or self.held == "stir_bar":
            return
        d = self.d
        ids = self._vessel_ids
        rel = d.xpos[self._body["stir_bar"]] - d.xpos[ids]
        local = np.einsum("kji,kj->ki", d.xmat[ids].reshape(-1, 3, 3), rel)  # R^T (p_bar - p_vessel)
        h = self._vessel_half_h
        # Captured once it lies on the vessel's floor, not while it falls through the opening.
        on_floor = (local[:, 2] >= -h) & (local[:, 2] <= -h + 3 * self._bar.radius_m)
        inside = np.hypot(local[:, 0], local[:, 1]) < self._vessel_r_eff
        hits = np.flatnonzero(on_floor & inside)
        if len(hits):
            v = self.scene.vessels[int(hits[0])]
            self._attach_here(f"bar_in_{v}")
            self.bar_in = v

    def stirring(self) -> bool:
        """True when the stirrer spins (> 10 rpm) under a vessel that holds the stir bar."""
        on = self.vessel_on_plate()
        return on is not None and self.bar_in == on and self.hotplate.rpm > 10.0

    def set_hotplate(self, temp_c: float | None, stir_rpm: float) -> None:
        try:
            self.hotplate.set_temperature(temp_c)
            self.hotplate.set_rpm(stir_rpm)
        except ValueError as e:
            raise SimError("invalid_request", str(e)) from None
