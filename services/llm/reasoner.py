"""The Action Reasoner (embedded default): main tool, rearrange?, auxiliary tool and target grid for one
procedure, from geometry alone (paper Section III-B3). Discrete outputs only: a cell, never coordinates.

Tool choice (labware.json geometry, tools.json spans):
- Transfer: ``two_finger``, the side grasp that lets the source tilt to pour.
- Stir, HeatChill, Add: ``three_finger``, a top grasp that keeps a cylindrical vessel upright on the way
  to the stirrer (Stir/HeatChill: the hotplate-stirrer) or the scale (Add: reagent is dosed by weight).
- Move: ``suction`` when the object lists suction as a grasp and either its footprint is wider than the
  three-finger span or its top is a narrow capped neck (opening radius < half the body radius, a bottle:
  the cup seals on the cap, fingers would close on a tapering shoulder); else ``three_finger``.
- CleanVessel: no arm motion (rinsed in place), ``main_tool`` None.

Blocking criterion (an obstacle is any object the step does not manipulate; all discs in the table plane):
- clearance: the obstacle's footprint disc intersects the disc the tool needs around a pick or place
  site: object radius + tool reach (half the tool's grip span; suction: none) + CLEARANCE_MARGIN_M;
- corridor (side grasp only): the obstacle disc meets the strip from the arm base to the pick site,
  of half-width half the two-finger span + FINGER_M, along which the open jaws approach;
- pour: the obstacle disc is within the source's full height of the destination's rim, the circle the
  tilted source sweeps while pouring.
- plan failure: an object named in ``ReasonRequest.blocking`` (a failed plan of the step reached into it)
  blocks whatever the discs say.
Target grid: free (no object, no fixed equipment, not marked unavailable), reachable (centre between
REACH_M), not blocking the current step (and, for an edge target, not the next step). In the next
procedure's zone (the cells adjacent to its site) when the next procedure manipulates the obstacle
(category ``zone``), else the free perimeter cell farthest from the current work (category ``edge``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from models import CELLS, Labware, LabwareKind, Layout, Tools, load_labware, load_layout, load_tools
from schemas.base import ErrorCode
from schemas.llm import (
    Add,
    CleanVessel,
    GridCategory,
    HeatChill,
    Move,
    PlacedObject,
    Rearrangement,
    ReasonReply,
    ReasonRequest,
    Step,
    Stir,
    ToolChoice,
    Transfer,
)

CLEARANCE_MARGIN_M = 0.01
"""Slack between a gripper finger and a neighbour, for perception noise (about the tag-pose error)."""
FINGER_M = 0.015
"""Thickness of a two-finger jaw beyond its grip span."""
REACH_M = (0.20, 0.85)
"""Radial band (from the arm base) where the FR5 places objects upright: closer folds the arm onto
itself, farther is past its 0.92 m reach minus the tool length."""
NECK_RATIO = 0.5
"""Opening radius / body radius below which the top is a capped neck that the suction cup seals on."""

Site = tuple[float, float]


class ReasonError(ValueError):
    """The procedure cannot be reasoned about as given (unknown object, no tool fits, no free cell).

    ``code``: ``unknown_object`` (an id or kind that is not there, named in ``object_id``), or
    ``infeasible`` (no tool fits, no free cell).
    """

    def __init__(self, message: str, code: ErrorCode = "infeasible", object_id: str | None = None) -> None:
        super().__init__(message)
        self.code: ErrorCode = code
        self.object_id = object_id


@dataclass(frozen=True)
class _Need:
    """A disc around ``site`` that must stay clear of obstacles, for ``tool``, for the object ``obj``."""

    site: Site
    radius_m: float  # the manipulated object's radius plus the tool's reach
    corridor_half_m: float = 0.0  # > 0: the side-grasp approach strip from the base
    pour_m: float = 0.0  # > 0: the pour circle around this (destination) site


class Reasoner:
    """Pure; ``reason`` runs in well under a millisecond for a 12-cell grid."""

    name = "geometry"

    def __init__(self, labware: Labware | None = None, tools: Tools | None = None,
                 layout: Layout | None = None) -> None:
        self.labware = labware if labware is not None else load_labware()
        self.tools = tools if tools is not None else load_tools()
        self.layout = layout if layout is not None else load_layout()
        self.station_cell = {k: e.cell for k, e in self.layout.equipment.items()}

    def kind(self, name: str) -> LabwareKind:
        k = self.labware.kinds.get(name)
        if k is None:
            raise ReasonError(f"unknown labware kind {name!r}; known: {', '.join(sorted(self.labware.kinds))}",
                              code="unknown_object")
        return k

    @staticmethod
    def radius_m(k: LabwareKind) -> float:
        """Footprint disc radius: a cylinder's radius, a box's half-diagonal."""
        return k.radius_m if k.primitive == "cylinder" else math.hypot(k.size_m[0], k.size_m[1]) / 2

    def tool_for(self, op: str, k: LabwareKind) -> ToolChoice | None:
        """The main tool for operator ``op`` on an object of kind ``k``. Raises ReasonError if none fits."""
        if op == "CleanVessel":
            return None
        span3 = self.tools.tools["three_finger"].max_grip_width_m
        span2 = self.tools.tools["two_finger"].max_grip_width_m
        w = k.footprint_width_m
        if op == "Transfer":
            if "two_finger" in k.graspable and w <= span2:
                return "two_finger"
            raise ReasonError(f"no side grasp for a {w:.3f} m wide object: the two-finger span is {span2} m")
        if op == "Move":
            capped = k.primitive == "cylinder" and k.opening_radius_m < NECK_RATIO * k.radius_m
            if "suction" in k.graspable and (w > span3 or k.primitive == "box" or capped):
                return "suction"
        if "three_finger" in k.graspable and w <= span3:
            return "three_finger"
        if op == "Move" and "two_finger" in k.graspable and w <= span2:
            return "two_finger"
        raise ReasonError(f"no tool can carry a {w:.3f} m wide {k.primitive} for {op}")

    def _pos(self, o: PlacedObject) -> Site:
        return o.position_m if o.position_m is not None else self.layout.grid.centre(o.cell)

    def _place_site(self, place: str) -> Site:
        return self.layout.grid.centre(self.station_cell.get(place, place))

    def _needs(self, step: Step, objs: dict[str, PlacedObject]) -> tuple[list[_Need], list[str]]:
        """The clear discs a step needs, and the ids it manipulates."""
        def get(oid: str) -> PlacedObject:
            if oid not in objs:
                raise ReasonError(f"{oid} is not in the obstacle layout", code="unknown_object", object_id=oid)
            return objs[oid]

        def reach(tool: ToolChoice | None) -> float:
            return 0.0 if tool in (None, "suction") else self.tools.tools[tool].max_grip_width_m / 2

        match step:
            case Transfer(from_vessel=a, to_vessel=b):
                src, dst = get(a), get(b)
                ks, kd = self.kind(src.kind), self.kind(dst.kind)
                half = self.tools.tools["two_finger"].max_grip_width_m / 2 + FINGER_M
                return [
                    _Need(self._pos(src), self.radius_m(ks) + reach("two_finger") + CLEARANCE_MARGIN_M, half),
                    _Need(self._pos(dst), self.radius_m(kd), pour_m=ks.full_height_m),
                ], [a, b]
            case Move(object=o, place=p):
                ob = get(o)
                k = self.kind(ob.kind)
                r = self.radius_m(k) + reach(self.tool_for("Move", k)) + CLEARANCE_MARGIN_M
                return [_Need(self._pos(ob), r), _Need(self._place_site(p), r)], [o]
            case Stir(vessel=v) | HeatChill(vessel=v) | Add(vessel=v):
                ob = get(v)
                k = self.kind(ob.kind)
                r = self.radius_m(k) + reach(self.tool_for(type(step).__name__, k)) + CLEARANCE_MARGIN_M
                station = "scale" if isinstance(step, Add) else "stirrer"
                return [_Need(self._pos(ob), r), _Need(self._place_site(station), r)], [v]
            case CleanVessel(vessel=v):
                get(v)
                return [], [v]
        raise AssertionError(step)

    @staticmethod
    def blocks(need: _Need, pos: Site, r_obs: float) -> bool:
        """Whether an obstacle disc (centre ``pos``, radius ``r_obs``) violates ``need``."""
        d = math.dist(need.site, pos)
        if d < need.radius_m + r_obs:
            return True
        if need.pour_m > 0 and d < need.radius_m + need.pour_m + r_obs:
            return True
        if need.corridor_half_m > 0:
            sx, sy = need.site
            L = math.hypot(sx, sy)
            t = (pos[0] * sx + pos[1] * sy) / L  # along the base -> site ray
            perp = abs(pos[0] * sy - pos[1] * sx) / L
            if 0.0 < t < L and perp < need.corridor_half_m + r_obs:
                return True
        return False

    def reason(self, req: ReasonRequest) -> ReasonReply:
        """The four outputs and the ordered rearrangements. Raises ReasonError naming what is wrong."""
        objs = {o.id: o for o in req.objects}
        needs, moved = self._needs(req.current, objs)
        main_obj = moved[0]
        main_tool = self.tool_for(type(req.current).__name__, self.kind(objs[main_obj].kind))
        next_needs, next_moved = self._needs(req.next, objs) if req.next is not None else ([], [])
        fixed = set(self.station_cell.values()) | set(req.unavailable_cells)
        for oid in req.blocking:
            if oid not in objs:
                raise ReasonError(f"{oid} is named as blocking but is not in the obstacle layout",
                                  code="unknown_object", object_id=oid)
            if oid in moved:
                raise ReasonError(f"{oid} is named as blocking, but {type(req.current).__name__} handles it",
                                  object_id=oid)
        blockers: list[tuple[PlacedObject, float, list[_Need]]] = []
        for o in sorted(req.objects, key=lambda x: x.id):
            if o.id in moved:
                continue
            r = self.radius_m(self.kind(o.kind))
            hit = [n for n in needs if self.blocks(n, self._pos(o), r)]
            if hit or o.id in req.blocking:
                blockers.append((o, r, hit))
        cells = self._assign(blockers, {o.cell for o in req.objects}, fixed, needs, next_needs, next_moved)
        moves: list[Rearrangement] = []
        op = type(req.current).__name__
        for (o, r, hit), (cell, cat) in zip(blockers, cells, strict=True):
            tool = self.tool_for("Move", self.kind(o.kind))
            assert tool is not None
            if not hit:
                why = (f"a plan of {op} failed reaching into {o.id} in {o.cell}" if req.blocking_cause == "plan_failure"
                       else f"the planner finds no clear keyframes for {op} with {o.id} in {o.cell}")
                moves.append(Rearrangement(object_id=o.id, tool=tool, target_cell=cell, category=cat, reason=why,
                                           cause=req.blocking_cause))
                continue
            why = "clearance" if math.dist(hit[0].site, self._pos(o)) < hit[0].radius_m + r else (
                "pour circle" if hit[0].pour_m > 0 else "approach corridor")
            moves.append(Rearrangement(object_id=o.id, tool=tool, target_cell=cell, category=cat,
                                       reason=f"{o.id} in {o.cell} is inside the {why} of {op}"))
        first = moves[0] if moves else None
        return ReasonReply(main_tool=main_tool, rearrange=bool(moves), aux_tool=first.tool if first else None,
                           target_cell=first.target_cell if first else None, rearrangements=tuple(moves))

    def _assign(self, blockers: Sequence[tuple[PlacedObject, float, list[_Need]]], occupied: set[str],
                fixed: set[str], needs: Sequence[_Need], next_needs: Sequence[_Need],
                next_moved: Sequence[str]) -> list[tuple[str, GridCategory]]:
        """A target cell for every blocker, in order: each takes its best-ranked cell (``_ranked``) that
        leaves a cell for every later one (depth-first, remembering the (blocker, occupancy) states that
        failed, so at most 12 cells' subsets per blocker are ever tried). Each move frees the cell it
        leaves. Raises ReasonError naming a blocker with no cell left."""
        stuck: list[str] = []
        failed: set[tuple[int, frozenset[str]]] = set()

        def go(k: int, occ: set[str]) -> list[tuple[str, GridCategory]] | None:
            if k == len(blockers):
                return []
            if (k, frozenset(occ)) in failed:
                return None
            o, r, _ = blockers[k]
            free = [c for c in CELLS if c not in occ and c not in fixed
                    and REACH_M[0] <= math.hypot(*self.layout.grid.centre(c)) <= REACH_M[1]
                    and not any(self.blocks(n, self.layout.grid.centre(c), r) for n in needs)]
            for cell, cat in self._ranked(o, r, free, next_needs, next_moved, needs):
                rest = go(k + 1, (occ - {o.cell}) | {cell})
                if rest is not None:
                    return [(cell, cat), *rest]
            stuck.append(o.id)
            failed.add((k, frozenset(occ)))
            return None

        out = go(0, set(occupied))
        if out is None:
            raise ReasonError(f"no free, reachable cell to move {stuck[0]} to"
                              + (f" (with {', '.join(b[0].id for b in blockers if b[0].id != stuck[0])} moved too)"
                                 if len(blockers) > 1 else ""))
        return out

    def _ranked(self, o: PlacedObject, r: float, free: list[str], next_needs: Sequence[_Need],
                next_moved: Sequence[str], needs: Sequence[_Need]) -> list[tuple[str, GridCategory]]:
        """``free`` in order of preference for ``o``: the next procedure's zone (nearest its site first)
        when it manipulates ``o``; then perimeter cells clear of the next procedure, other perimeter cells
        and the rest, each farthest from the current work first (category ``edge``)."""
        centre = self.layout.grid.centre
        out: list[tuple[str, GridCategory]] = []
        if o.id in next_moved and next_needs:
            # the next procedure handles this object: put it where that procedure works, beside its site
            goal = next_needs[-1].site if next_needs[0].site == self._pos(o) else next_needs[0].site
            zone = [c for c in free if self._adjacent(c, goal) or centre(c) == goal]
            out += [(c, "zone") for c in sorted(zone, key=lambda c: (round(math.dist(centre(c), goal), 9),
                                                                       CELLS.index(c)))]
        work = [n.site for n in needs]
        edge = [c for c in free if self._perimeter(c) and not any(self.blocks(n, centre(c), r) for n in next_needs)]
        per = [c for c in free if self._perimeter(c) and c not in edge]
        rest = [c for c in free if not self._perimeter(c)]
        for pool in (edge, per, rest):
            out += [(c, "edge") for c in sorted(pool, key=lambda c: (-round(min(math.dist(centre(c), s) for s in work), 9),
                                                                     CELLS.index(c))) if (c, "zone") not in out]
        return out

    @staticmethod
    def _perimeter(cell: str) -> bool:
        i = CELLS.index(cell)
        return i // 4 in (0, 2) or i % 4 in (0, 3)

    def _adjacent(self, cell: str, site: Site) -> bool:
        """Whether ``cell`` is one of the 8 neighbours of the cell holding ``site``."""
        home = self.layout.grid.cell_at(*site)
        if home is None:
            return False
        a, b = CELLS.index(cell), CELLS.index(home)
        return a != b and abs(a // 4 - b // 4) <= 1 and abs(a % 4 - b % 4) <= 1
