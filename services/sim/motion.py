"""Arm motion of the ``Lab``: joint trajectories, stop, wrist velocity, tracking error and contacts.

A trajectory is tracked by the position servos against a cubic Hermite target. It *ends* when its
time is up and the arm has settled within ``GOAL_TOL_RAD`` of the last waypoint, or
``SETTLE_MAX_S`` after its time is up, whichever comes first (an industrial controller's
in-position check); ``trajectory_result()`` then holds its ``TrajectoryResult``. ``stop_arm``
ends it at once with ``completed=False`` and holds the arm where it is. While it runs, every
device tick checks for unexpected contacts (``services/sim/contacts.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from models import ARM_JOINTS
from models.paths import nearest_on_path
from schemas.sim import JointTrajectory, PathVelocity, TrajectoryResult, UnexpectedContact, WristVelocity
from services.sim.base import LabBase, SimError
from services.sim.contacts import ContactWatch
from services.sim.scene import TIMESTEP_S

GOAL_TOL_RAD = 1e-3
SETTLE_MAX_S = 0.5


@dataclass
class _Trajectory:
    t0: float
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    allowed: frozenset[str] = frozenset()
    slipped_from: int = 0  # how many slips the lab had counted when the trajectory started
    max_err: float = 0.0
    reached: bool = False
    contacts: dict[tuple[int, str], list[float]] = field(default_factory=dict)  # -> [first_s, max_depth_m]
    result: TrajectoryResult | None = None


def _hermite(tr: _Trajectory, t: float) -> np.ndarray:
    """Cubic Hermite target (6,) rad at trajectory time ``t`` s; holds the end points outside."""
    if t <= tr.t[0]:
        return tr.q[0]
    if t >= tr.t[-1]:
        return tr.q[-1]
    k = int(np.searchsorted(tr.t, t) - 1)
    h = tr.t[k + 1] - tr.t[k]
    s = (t - tr.t[k]) / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * tr.q[k] + h10 * h * tr.v[k] + h01 * tr.q[k + 1] + h11 * h * tr.v[k + 1]


class MotionMixin(LabBase):
    _traj: _Trajectory | None
    _wrist_cmd: tuple[int, float, float] | None
    _path_cmd: tuple[np.ndarray, float, float, float] | None  # path (n, 6), s, rate (points/s), end time
    _q_target: np.ndarray
    _watch: ContactWatch

    def run_for(self, seconds: float) -> None:
        raise NotImplementedError

    def _control(self) -> None:
        """Per physics step: the servo targets from the running trajectory or wrist command."""
        d = self.d
        t = d.time
        tr = self._traj
        if tr is not None and tr.result is None:
            self._q_target = _hermite(tr, t - tr.t0)
            err = float(np.max(np.abs(d.qpos[self._arm_qadr] - self._q_target)))
            if not tr.reached:
                tr.max_err = max(tr.max_err, err)
                tr.reached = t - tr.t0 >= tr.t[-1]
            elif err <= GOAL_TOL_RAD or t - tr.t0 >= tr.t[-1] + SETTLE_MAX_S:
                tr.result = self._trajectory_outcome(tr, True)
        if self._path_cmd is not None:
            path, s, rate, t_end = self._path_cmd
            if t < t_end:
                s = float(np.clip(s + rate * TIMESTEP_S, 0.0, len(path) - 1))
                k = min(int(s), len(path) - 2)
                self._q_target = path[k] + (s - k) * (path[k + 1] - path[k])
                self._path_cmd = (path, s, rate, t_end)
            else:
                self._path_cmd = None
        if self._wrist_cmd is not None:
            j, vel, t_end = self._wrist_cmd
            if t < t_end:
                lo, hi = self.m.jnt_range[j]
                self._q_target = self._q_target.copy()
                self._q_target[j] = float(np.clip(self._q_target[j] + vel * TIMESTEP_S, lo, hi))
            else:
                self._wrist_cmd = None
        d.ctrl[self._arm_act] = self._q_target

    def _watch_contacts(self) -> None:
        """Per device tick while a trajectory runs: record unexpected contacts."""
        tr = self._traj
        if tr is None or tr.result is not None:
            return
        # an object that slipped out of the grasp during this motion is reported as the slip it is,
        # not as the tool's contact with it (the cup or the pads are still against it)
        ignore = set(tr.allowed) | set(self.slipped[tr.slipped_from :])
        if self.held is not None:
            ignore.add(self.held)
            if self.bar_in == self.held:
                ignore.add("stir_bar")
        now = self.d.time - tr.t0
        for touch in self._watch.check(self.d, self.mounted, ignore):
            rec = tr.contacts.setdefault((touch.robot_geom, touch.other), [now, 0.0])
            rec[1] = max(rec[1], touch.depth_m)

    def _trajectory_outcome(self, tr: _Trajectory, completed: bool, detail: str = "") -> TrajectoryResult:
        m = self.m
        contacts = tuple(
            UnexpectedContact(
                robot_geom=m.geom(g).name or f"geom{g}",
                robot_part=self._watch.body_name[g],
                other=other,
                first_s=round(first, 6),
                max_depth_m=depth,
            )
            for (g, other), (first, depth) in sorted(tr.contacts.items(), key=lambda kv: kv[1][0])
        )
        return TrajectoryResult(
            header=self._header(),
            completed=completed,
            duration_s=float(tr.t[-1]) if completed else float(self.d.time - tr.t0),
            max_tracking_error_rad=tr.max_err,
            final_error_rad=float(np.max(np.abs(self.d.qpos[self._arm_qadr] - tr.q[-1]))),
            contacts=contacts,
            slipped=tuple(self.slipped[tr.slipped_from :]),
            detail=detail,
        )

    def trajectory_running(self) -> bool:
        return self._traj is not None and self._traj.result is None

    def execute_trajectory(self, traj: JointTrajectory) -> None:
        """Start tracking ``traj`` now (replaces any running one). Raises SimError on a malformed one."""
        t = np.asarray(traj.t_s, float)
        lengths = sorted({len(w) for w in traj.q_rad})
        if len(t) < 2 or len(traj.q_rad) != len(t) or lengths != [6]:
            raise SimError(
                "invalid_request",
                f"trajectory needs >= 2 waypoints of 6 joints, one per time; got "
                f"{len(t)} times, {len(traj.q_rad)} waypoints of lengths {lengths}",
            )
        q = np.asarray(traj.q_rad, float)
        if t[0] != 0.0 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)) or not np.all(np.isfinite(q)):
            raise SimError("invalid_request", "trajectory t_s must start at 0 and increase strictly (finite values)")
        lo, hi = self.m.jnt_range[:6, 0], self.m.jnt_range[:6, 1]
        bad = np.argwhere((q < lo - 1e-9) | (q > hi + 1e-9))
        if len(bad):
            k, j = bad[0]
            raise SimError("infeasible", f"waypoint {k}: {ARM_JOINTS[j]} = {q[k, j]:.4f} rad outside its limits")
        unknown = sorted(set(traj.allowed_contacts) - self._watch.labels())
        if unknown:
            raise SimError("unknown_object", f"allowed_contacts: unknown object {unknown[0]!r}", unknown[0])
        v = np.gradient(q, t, axis=0)
        v[0] = v[-1] = 0.0
        self._wrist_cmd = None
        self._path_cmd = None
        self._traj = _Trajectory(self.d.time, t, q, v, frozenset(traj.allowed_contacts), len(self.slipped))

    def run_trajectory(self, traj: JointTrajectory, settle_s: float = 0.3) -> TrajectoryResult:
        """Execute ``traj`` to its end plus ``settle_s`` and report tracking errors (final error
        measured after the settling)."""
        self.execute_trajectory(traj)
        self.run_for(traj.t_s[-1] + TIMESTEP_S)
        self.run_for(settle_s)
        tr = self._traj
        assert tr is not None
        res = self._trajectory_outcome(tr, True)
        if tr.result is None:
            tr.result = res
        return res

    def trajectory_result(self) -> TrajectoryResult | None:
        """The last trajectory's result once it has ended, else None."""
        return None if self._traj is None else self._traj.result

    def stop_arm(self, detail: str = "stopped") -> TrajectoryResult | None:
        """Halt the arm where it is now; ends a running trajectory (its result, ``completed=False``)."""
        self._wrist_cmd = None
        self._path_cmd = None
        self._q_target = self.d.qpos[self._arm_qadr].copy()
        tr = self._traj
        if tr is None or tr.result is not None:
            return None
        tr.result = self._trajectory_outcome(tr, False, detail)
        return tr.result

    def wrist_velocity(self, cmd: WristVelocity) -> None:
        """Drive one wrist joint's target at a constant rate for ``duration_s``. Raises SimError while
        a trajectory runs (stop it first) or for a negative duration."""
        if cmd.duration_s < 0 or not np.isfinite(cmd.velocity_rad_s):
            raise SimError("invalid_request", f"wrist velocity needs duration_s >= 0 and a finite velocity, got {cmd}")
        if self.trajectory_running():
            raise SimError("invalid_request", "wrist_velocity: a trajectory is running; stop it or wait for it")
        self._path_cmd = None
        self._wrist_cmd = (ARM_JOINTS.index(cmd.joint), cmd.velocity_rad_s, self.d.time + cmd.duration_s)

    def path_velocity(self, cmd: PathVelocity) -> None:
        """Drive the arm's targets along a joint path at a rate (``PathVelocity``). Raises SimError
        while a trajectory runs, for a path of fewer than 2 points of 6 joints, or bad numbers."""
        path = np.asarray(cmd.path_rad, float)
        if path.ndim != 2 or path.shape[0] < 2 or path.shape[1] != 6 or not np.all(np.isfinite(path)):
            raise SimError("invalid_request", f"path_velocity needs >= 2 finite 6-joint waypoints, got {path.shape}")
        if cmd.duration_s < 0 or not np.isfinite(cmd.rate_per_s):
            raise SimError("invalid_request", f"path_velocity needs duration_s >= 0 and a finite rate, got {cmd.rate_per_s}")
        if self.trajectory_running():
            raise SimError("invalid_request", "path_velocity: a trajectory is running; stop it or wait for it")
        lo, hi = self.m.jnt_range[:6, 0], self.m.jnt_range[:6, 1]
        if np.any(path < lo - 1e-9) or np.any(path > hi + 1e-9):
            raise SimError("invalid_request", "path_velocity: a waypoint is outside the joint limits")
        self._wrist_cmd = None
        self._path_cmd = (path, nearest_on_path(path, self._q_target), cmd.rate_per_s, self.d.time + cmd.duration_s)

