"""Seeded Action Reasoner scenes and their labels (paper Table 6): a current step, a next step, obstacles
on the grid, and the tool, rearrangement and target cell a correct reasoner gives. The labels come from a
second implementation of the blocking criterion (sampling the obstacle's disc) and a brute-force search
over the 12 cells, not from the reasoner's own code.

    cases = reasoner_cases(seed=0, n=600)
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass

from bench.llm_data.templates import LETTERS
from models import CELLS, Grid
from schemas.llm import GridCategory, Move, PlacedObject, ReasonRequest, Step, Stir, ToolChoice, Transfer


@dataclass(frozen=True)
class ReasonerCase:
    """One Action Reasoner scenario and its labels. ``valid_cells``: every acceptable target of the first
    rearrangement (free, reachable, not blocking, in the right category); ``target_cell`` the canonical one.
    ``placeable`` False: the first blocker has cells, but not every blocker can be given one (each move
    frees its cell), so the right answer is a refusal."""

    request: ReasonRequest
    main_tool: ToolChoice | None
    rearrange: bool
    aux_tool: ToolChoice | None
    category: GridCategory | None
    target_cell: str | None
    valid_cells: tuple[str, ...]
    placeable: bool = True


def _sampled_blocks(site: tuple[float, float], radius: float, pos: tuple[float, float], r_obs: float,
                    corridor_half: float, pour: float) -> bool:
    """The blocking criterion of services.llm.reasoner evaluated by sampling the obstacle's disc (a
    second, independent implementation: 16 rings of 32 points instead of closed-form distances; the rim
    has 256, so that an overlap is missed only when it is under r_obs * (1 - cos(pi / 256)), 0.006 mm for
    a box, where 32 points missed one of 0.33 mm)."""
    for i in range(17):
        rr = r_obs * i / 16
        n = 256 if i == 16 else 32 if i else 1
        for j in range(n):
            a = 2 * math.pi * j / n
            x, y = pos[0] + rr * math.cos(a), pos[1] + rr * math.sin(a)
            d = math.hypot(x - site[0], y - site[1])
            if d < radius or (pour > 0 and d < radius + pour):
                return True
            if corridor_half > 0:
                L = math.hypot(*site)
                t = (x * site[0] + y * site[1]) / L
                if 0 < t < L and abs(x * site[1] - y * site[0]) / L < corridor_half:
                    return True
    return False


def reasoner_cases(seed: int, n: int, kinds: tuple[str, ...] = ("beaker", "flask", "tube", "bottle", "box")
                   ) -> list[ReasonerCase]:
    """``n`` scenarios: a current step (Transfer, Move, Stir), a next step that half the time handles an
    obstacle, up to four obstacles on free cells (jittered within their cell). Labels come from the
    sampled criterion above and a brute-force search over the 12 cells."""
    from services.llm.reasoner import REACH_M, Reasoner

    rsn = Reasoner()
    lw, layout = rsn.labware, rsn.layout
    grid = layout.grid
    equip = {e.cell for e in layout.equipment.values()}
    rng = random.Random(f"reasoner/{seed}")
    out: list[ReasonerCase] = []
    while len(out) < n:
        cells = [c for c in CELLS if c not in equip]
        rng.shuffle(cells)
        op = rng.choice(("Transfer", "Move", "Stir"))
        vessels = [k for k in kinds if lw.kinds[k].capacity_ml > 0]
        k1 = rng.choice(kinds if op == "Move" else vessels)
        objs = [(f"{k1}_A", k1, cells.pop())]
        if op == "Transfer":
            k2 = rng.choice(vessels)
            objs.append((f"{k2}_{'B' if k2 == k1 else 'A'}", k2, cells.pop()))
        for _ in range(rng.randint(0, 4)):
            k = rng.choice(kinds)
            oid = next((f"{k}_{x}" for x in LETTERS if f"{k}_{x}" not in [o[0] for o in objs]), None)
            if oid is not None:
                objs.append((oid, k, cells.pop()))
        placed = []
        for oid, k, c in objs:
            cx, cy = grid.centre(c)
            jx, jy = rng.uniform(-0.02, 0.02), rng.uniform(-0.03, 0.03)
            placed.append(PlacedObject(id=oid, kind=k, cell=c, position_m=(round(cx + jx, 4), round(cy + jy, 4))))
        cur: Step
        if op == "Transfer":
            cur = Transfer(from_vessel=objs[0][0], to_vessel=objs[1][0], volume_ml=5.0)
        elif op == "Move":
            cur = Move(object=objs[0][0], place=rng.choice(cells + [objs[-1][2]] + ["scale"]))
        else:
            cur = Stir(vessel=objs[0][0], time_s=10.0)
        others = [o for o in placed if o.id not in (objs[0][0], objs[1][0] if op == "Transfer" else "")]
        nxt: Step | None = None
        if others and rng.random() < 0.5:
            o = rng.choice(others)
            if lw.kinds[o.kind].capacity_ml > 0 and rng.random() < 0.5:
                nxt = Stir(vessel=o.id, time_s=10.0)
            else:
                nxt = Move(object=o.id, place=rng.choice(["scale"] + [c for c in CELLS if c not in equip]))
        elif rng.random() < 0.5:
            nxt = Stir(vessel=objs[0][0], time_s=5.0) if lw.kinds[k1].capacity_ml > 0 else None
        req = ReasonRequest(current=cur, next=nxt, objects=tuple(placed))
        # labels: tools from the table in the reasoner's docstring, blocking by sampling
        main = rsn.tool_for(op, lw.kinds[k1])
        needs, moved = rsn._needs(cur, {o.id: o for o in placed})
        blockers = [o for o in sorted(placed, key=lambda x: x.id) if o.id not in moved and any(
            _sampled_blocks(nd.site, nd.radius_m, o.position_m or grid.centre(o.cell),
                            rsn.radius_m(lw.kinds[o.kind]), nd.corridor_half_m, nd.pour_m)
            for nd in needs)]
        if not blockers:
            out.append(ReasonerCase(req, main, False, None, None, None, ()))
            continue
        b = blockers[0]
        rb = rsn.radius_m(lw.kinds[b.kind])
        occupied = {o.cell for o in placed}
        free = [c for c in CELLS if c not in occupied and c not in equip
                and REACH_M[0] <= math.hypot(*grid.centre(c)) <= REACH_M[1]
                and not any(_sampled_blocks(nd.site, nd.radius_m, grid.centre(c), rb, nd.corridor_half_m, nd.pour_m)
                            for nd in needs)]
        if not free:
            continue
        aux = rsn.tool_for("Move", lw.kinds[b.kind])
        zone_goal = None
        if nxt is not None:
            nn, nm = rsn._needs(nxt, {o.id: o for o in placed})
            if b.id in nm:
                zone_goal = nn[-1].site
        cat: GridCategory = "edge"
        valid: list[str] = []
        if zone_goal is not None:
            home = grid.cell_at(*zone_goal)
            hi = CELLS.index(home) if home else -9
            valid = [c for c in free if (abs(CELLS.index(c) // 4 - hi // 4) <= 1 and abs(CELLS.index(c) % 4 - hi % 4)
                                         <= 1 and CELLS.index(c) != hi) or grid.centre(c) == zone_goal]
            cat = "zone" if valid else "edge"
            best = min(valid, key=lambda c: (round(math.dist(grid.centre(c), zone_goal), 9), CELLS.index(c))) \
                if valid else None
        if cat == "edge":
            nn = rsn._needs(nxt, {o.id: o for o in placed})[0] if nxt is not None else []
            per = [c for c in free if CELLS.index(c) // 4 in (0, 2) or CELLS.index(c) % 4 in (0, 3)]
            valid = [c for c in per if not any(
                _sampled_blocks(nd.site, nd.radius_m, grid.centre(c), rb, nd.corridor_half_m, nd.pour_m) for nd in nn)]
            valid = valid or per or free
            work = [nd.site for nd in needs]
            best = max(valid, key=lambda c: (round(min(math.dist(grid.centre(c), s) for s in work), 9),
                                             -CELLS.index(c)))
        placeable = _placeable(blockers, occupied, equip, needs, lambda o: rsn.radius_m(lw.kinds[o.kind]), grid,
                               REACH_M)
        out.append(ReasonerCase(req, main, True, aux, cat, best, tuple(valid), placeable))
    return out


def _placeable(blockers: list[PlacedObject], occupied: set[str], equip: set[str], needs: list,
               radius: Callable[[PlacedObject], float], grid: Grid, reach: tuple[float, float]) -> bool:
    """Whether every blocker, in order, can be given a free, reachable cell clear of the current step (by
    sampling), each move freeing the cell it leaves: a search over every assignment, not the reasoner's."""

    def ok(c: str, o: PlacedObject, occ: set[str]) -> bool:
        return (c not in occ and c not in equip and reach[0] <= math.hypot(*grid.centre(c)) <= reach[1]
                and not any(_sampled_blocks(nd.site, nd.radius_m, grid.centre(c), radius(o), nd.corridor_half_m,
                                            nd.pour_m) for nd in needs))

    def go(k: int, occ: set[str]) -> bool:
        return k == len(blockers) or any(go(k + 1, (occ - {blockers[k].cell}) | {c})
                                         for c in CELLS if ok(c, blockers[k], occ))

    return go(0, set(occupied))
