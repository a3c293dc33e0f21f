"""Messages and routes of the executive service. See schemas/keys.py for the key layout."""

from __future__ import annotations

from schemas.keys import Route

ROUTES: tuple[Route, ...] = ()
