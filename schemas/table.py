"""The assembled key table: every route of every service, checked for clashes at import.

Each service's routes live beside its message types (``schemas/<svc>.py``); this module joins
them into ``TABLE`` so that there is exactly one place to look a key up.
"""

from __future__ import annotations

from schemas import executive, launcher, llm, perception, planner, sim, skills, viz
from schemas.base import Message
from schemas.keys import BASE_ROUTES, Route

ROUTES: tuple[Route, ...] = (
    BASE_ROUTES
    + sim.ROUTES
    + perception.ROUTES
    + planner.ROUTES
    + llm.ROUTES
    + skills.ROUTES
    + executive.ROUTES
    + viz.ROUTES
    + launcher.ROUTES
)


def _index(routes: tuple[Route, ...]) -> dict[str, Route]:
    table: dict[str, Route] = {}
    for r in routes:
        if r.rel in table:
            raise ValueError(f"key {r.rel} is declared twice")
        table[r.rel] = r
    return table


TABLE: dict[str, Route] = _index(ROUTES)


def route_for(rel_key: str) -> Route:
    """The route of a key relative to the root. Raises KeyError naming the key."""
    try:
        return TABLE[rel_key]
    except KeyError:
        raise KeyError(f"no route for key {rel_key!r}") from None


def message_types() -> list[type[Message]]:
    """Every message type named in the table (requests, replies, telemetry), in table order."""
    seen: dict[str, type[Message]] = {}
    for r in ROUTES:
        for t in (r.type, r.reply):
            if t is not None:
                seen.setdefault(t.schema_name(), t)
    return list(seen.values())
