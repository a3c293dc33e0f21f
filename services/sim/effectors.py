"""Tools, grippers and welds of the ``Lab``: tool change, the touch-gated grasp, the grip limit.

Grasp (touch-gated weld, see ``services/sim/tools.py`` for why): after ``gripper("close")`` or
``suction(True)`` the fingers close under force-limited position control; at the first device
tick where the mounted tool's pads touch one object (both pads / 2 of 3 fingers / the cup), a
weld from the wrist to that object engages at its *current* relative pose. Opening releases it.
Tool change: ``tool("couple", t)`` needs the flange within ``DOCK_TOL_M`` and ``DOCK_TOL_DEG``
of the tool's coupling face; the rack weld then hands the tool to the flange weld.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from models import TOOL_NAMES, ToolName, load_layout
from services.sim.base import LabBase, SimError
from services.sim.tools import PAD_CONTYPE

DOCK_TOL_M = 0.005
DOCK_TOL_DEG = 3.0


class EffectorsMixin(LabBase):
    def _grasp_gate(self) -> None:
        if self.mounted is None or self.held is not None:
            return
        if not (self.closed or self.suction_on) or self._regrasp_blocked:
            return
        d = self.d
        pads = self._pads[self.mounted]
        touching: dict[str, set[int]] = {}
        depth: dict[int, float] = {}  # pad geom -> its deepest penetration (m)
        g1, g2, dist = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon], d.contact.dist[: d.ncon]
        for a, b, dd in zip(g1, g2, dist, strict=True):
            a, b = int(a), int(b)
            for pad, other in ((a, b), (b, a)):
                if pad in pads and other in self._geom_obj:
                    touching.setdefault(self._geom_obj[other], set()).add(pad)
                    depth[pad] = max(depth.get(pad, 0.0), -float(dd))
        need = self.scene.tools[self.mounted].min_pads_touching
        for obj, ps in touching.items():
            if len(ps) >= need:
                if obj == "stir_bar" and self.bar_in is not None:
                    d.eq_active[self._eq[f"bar_in_{self.bar_in}"]] = 0
                    self.bar_in = None
                self._attach_here(f"grasp_{obj}")
                self.held = obj
                self._compensate(self._body[obj], True)
                self._pad_contacts(obj, False)
                # Hold the fingers where they touch the surface: the weld carries the load, and
                # squeezing on through stiff pad contacts against a welded body makes the solver
                # diverge. With the pad contacts off (above) each finger is backed out of the
                # object by its penetration and stopped there, not left to coast.
                fingers = zip(self._finger_act[self.mounted], self._finger_q[self.mounted], self._finger_pads[self.mounted],
                              strict=True)
                for act, qa, pad in fingers:
                    q = float(self.d.qpos[qa]) + depth.get(pad, 0.0)
                    self.d.qpos[qa] = self.d.ctrl[act] = q
                    self.d.qvel[self.m.jnt_dofadr[self.m.actuator_trnid[act, 0]]] = 0.0
                return

    def _lock_in_rack(self, tool: str) -> None:
        """Weld ``tool`` at its nominal slot pose (+z down): the slot's locating pins centre it."""
        e = self._eq[f"rack_{tool}"]
        self.m.eq_data[e, 3:6] = load_layout().rack_slot(tool)
        self.m.eq_data[e, 6:10] = (0.0, 1.0, 0.0, 0.0)
        self.d.eq_active[e] = 1

    def grasp_force_n(self) -> float:
        """Force (N) the grasp weld transmits to the held object; 0 when nothing is held."""
        if self.held is None:
            return 0.0
        d = self.d
        e = self._eq[f"grasp_{self.held}"]
        rows = np.flatnonzero((d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (d.efc_id[: d.nefc] == e))
        return float(np.linalg.norm(d.efc_force[rows[:3]])) if len(rows) else 0.0

    def _grip_limit(self) -> None:
        """A grasp holds at most ``grip_force_limit_n``: pushed harder (say, into the table or another
        vessel) the object slips out, as from real fingers, instead of the weld fighting the contact."""
        if self.held is not None and self.grasp_force_n() > self.config.grip_force_limit_n:
            self.slipped.append(self.held)
            self._release_held()
            self._regrasp_blocked = True  # the fingers stay shut on nothing until opened again

    def _compensate(self, body: int, on: bool) -> None:
        """Payload compensation for ``body``'s subtree (a tool or a held object), as a cobot's
        controller configured with its payload does; without it the position servos sag 5-7 mrad."""
        m = self.m
        for b in range(m.nbody):
            a = b
            while a != 0 and a != body:
                a = m.body_parentid[a]
            if a == body:
                m.body_gravcomp[b] = 1.0 if on else 0.0

    def gripper(self, action: str) -> None:
        """Open or close the mounted finger gripper. Raises SimError without one."""
        if self.mounted not in ("two_finger", "three_finger"):
            raise SimError("invalid_request", f"gripper {action}: mounted tool is {self.mounted!r}, not a finger gripper")
        if action not in ("open", "close"):
            raise SimError("invalid_request", f"gripper action {action!r}; actions: open, close")
        self.closed = action == "close"
        self._regrasp_blocked = False
        for act in self._finger_act[self.mounted]:
            self.d.ctrl[act] = self.m.actuator_ctrlrange[act, 0 if self.closed else 1]
        if not self.closed:
            self._release_held()

    def suction(self, on: bool) -> None:
        """Vacuum on or off. Raises SimError unless the suction tool is mounted."""
        if self.mounted != "suction":
            raise SimError("invalid_request", f"suction: mounted tool is {self.mounted!r}, not suction")
        self.suction_on = on
        self._regrasp_blocked = False
        if not on:
            self._release_held()

    def _release_held(self) -> None:
        if self.held is not None:
            self.d.eq_active[self._eq[f"grasp_{self.held}"]] = 0
            self._compensate(self._body[self.held], False)
            self._pad_contacts(self.held, True)
            self.held = None

    def _pad_contacts(self, obj: str, on: bool) -> None:
        """Switch the pads' contacts with ``obj`` on or off. While it is held the weld carries it:
        stiff pad contacts squeezing a welded body spike (80 N within one step when the arm turns
        the vessel at pouring speed) and diverge, so they are off until the release."""
        g = self._obj_geom[obj]
        bit = int(PAD_CONTYPE)
        a = int(self.m.geom_conaffinity[g])
        self.m.geom_conaffinity[g] = (a | bit) if on else (a & ~bit)

    def _dock_error(self, tool: str) -> tuple[float, float]:
        """Distance (m) and axis angle (deg) between the flange frame and the tool's coupling face."""
        d = self.d
        R_f = d.site_xmat[self._flange].reshape(3, 3)
        R_t = d.xmat[self._tool_body[tool]].reshape(3, 3)
        dist = float(np.linalg.norm(d.site_xpos[self._flange] - d.xpos[self._tool_body[tool]]))
        cos = (np.trace(R_f.T @ R_t) - 1) / 2
        return dist, math.degrees(math.acos(float(np.clip(cos, -1, 1))))

    def tool(self, action: str, tool: str) -> ToolName | None:
        """Couple ``tool`` from its rack slot or release it there; returns the mounted tool after."""
        if tool not in TOOL_NAMES:
            raise SimError("invalid_request", f"unknown tool {tool!r}; tools: {', '.join(TOOL_NAMES)}")
        name = TOOL_NAMES[TOOL_NAMES.index(tool)]  # typed as ToolName
        if action == "couple":
            if self.mounted is not None:
                raise SimError("invalid_request", f"couple {tool}: {self.mounted} is already mounted")
            dist, ang = self._dock_error(tool)
            if dist > DOCK_TOL_M or ang > DOCK_TOL_DEG:
                raise SimError(
                    "infeasible",
                    f"couple {tool}: flange is {dist * 1000:.1f} mm / {ang:.1f} deg from the tool "
                    f"(tolerance {DOCK_TOL_M * 1000:.0f} mm / {DOCK_TOL_DEG:.0f} deg)",
                )
            self.d.eq_active[self._eq[f"rack_{tool}"]] = 0
            self.d.eq_active[self._eq[f"couple_{tool}"]] = 1  # nominal relpose: the coupling self-centres
            self._compensate(self._tool_body[tool], True)
            self.mounted, self.closed, self.suction_on = name, False, False
        elif action == "release":
            if self.mounted != tool:
                raise SimError("invalid_request", f"release {tool}: mounted tool is {self.mounted!r}")
            if self.held is not None:
                raise SimError("invalid_request", f"release {tool}: still holding {self.held}", self.held)
            slot = np.array(load_layout().rack_slot(tool))
            R_t = self.d.xmat[self._tool_body[tool]].reshape(3, 3)
            dist = float(np.linalg.norm(self.d.xpos[self._tool_body[tool]] - slot))
            ang = math.degrees(math.acos(float(np.clip(-R_t[2, 2], -1, 1))))
            if dist > DOCK_TOL_M or ang > DOCK_TOL_DEG:
                raise SimError("infeasible", f"release {tool}: tool is {dist * 1000:.1f} mm / {ang:.1f} deg from its slot")
            self.gripper("open") if tool != "suction" else self.suction(False)
            self.d.eq_active[self._eq[f"couple_{tool}"]] = 0
            self._compensate(self._tool_body[tool], False)
            self._lock_in_rack(tool)
            self.mounted = None
        else:
            raise SimError("invalid_request", f"tool action {action!r}; actions: couple, release")
        return self.mounted
