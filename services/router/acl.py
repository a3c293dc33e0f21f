"""The router's access control, generated from the key table (``schemas.table``).

Zenoh's own ACL enforces it, on the router, per link, knowing each process by its TLS
certificate's common name (``services.certs``). Nothing is allowed unless a rule says so:

- every identity may subscribe to anything under the root, query liveliness and ping any service;
- a service may publish its own ``state`` and ``event`` keys (as the table lists them), declare
  the queryable of its own ``rpc`` keys and reply there, and declare its own ``alive`` token;
- an rpc or a command may be called by the identities ``CALLERS`` names for it;
- the ``router`` identity (another router linked to this one) is allowed everything: that router
  enforces the same rules on its own clients.

Every message may leave the router to any identity (egress): what reaches a process is decided
where it enters. A route that ``CALLERS_BY_SERVICE`` and ``CALLERS_BY_ROUTE`` leave out is callable
by its own service only.

How the bus's acts map to Zenoh's ACL messages: a publication or a command is ``put``; an rpc call
is ``query`` and its answer ``reply``; serving rpcs is ``declare_queryable``; a subscription is
``declare_subscriber``; the ``alive`` token is ``liveliness_token``, and reading tokens is
``liveliness_query`` (``python -m services ps``) or ``declare_liveliness_subscriber``.
"""

from __future__ import annotations

from typing import Any

from schemas.keys import SERVICES, Route, alive_key
from schemas.table import ROUTES
from services.certs import IDENTITIES

OPERATOR, VIEWER, ROUTER = "operator", "viewer", "router"
EVERYONE: frozenset[str] = frozenset(IDENTITIES)

# Who may call each service's rpcs and put to its commands, besides the service itself: one entry
# per service, and per route where it differs. The sim's arm, gripper, suction, tool changer, pump
# and hotplate take orders from the skills service only; the skills from the executive only.
CALLERS_BY_SERVICE: dict[str, frozenset[str]] = {
    "sim": frozenset({"skills"}),
    "skills": frozenset({"executive"}),
    "planner": frozenset({"executive", "skills"}),
    "perception": frozenset({"executive", "skills"}),
    "llm": frozenset({"executive"}),
    "executive": frozenset({OPERATOR}),
    # the launcher's health watch, which ps shows
    "launcher": frozenset({OPERATOR}),
    # the demo service: it moves nothing, and the README's first commands talk to it
    "heartbeat": EVERYONE,
    "recorder": frozenset(),
}
CALLERS_BY_ROUTE: dict[str, frozenset[str]] = {
    "sim/rpc/capture": frozenset({"perception"}),
    "sim/rpc/manifest": frozenset({"executive", "skills"}),
    "sim/rpc/reset": frozenset({"executive"}),
    "sim/rpc/poses": frozenset({"executive"}),
    "executive/rpc/report": frozenset({OPERATOR}),
}
# every identity may ping any service (the health probes, ``python -m services ps``)
PUBLIC_RPC_NAMES = frozenset({"ping"})
# the recorder's replays go under this prefix, never under the live root
REPLAY_PREFIX = "replay"

_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]


def callers(route: Route) -> frozenset[str]:
    """The identities that may call ``route`` (an rpc or a command), its owner included."""
    if route.kind == "rpc" and route.name in PUBLIC_RPC_NAMES:
        return EVERYONE
    base = CALLERS_BY_ROUTE.get(route.rel, CALLERS_BY_SERVICE.get(route.service, frozenset()))
    return base | {route.service}


def _rule(rule_id: str, messages: list[str], keys: list[str], flow: str = "ingress") -> dict[str, Any]:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": sorted(keys)}


def _own_rules(identity: str, root: str, routes: tuple[Route, ...]) -> list[dict[str, Any]]:
    """What ``identity`` may do as the owner of its keys."""
    mine = [r for r in routes if r.service == identity]
    publishes = [r.key(root) for r in mine if r.kind in ("state", "event")]
    rules = []
    if identity in SERVICES and identity != ROUTER:  # only a service has a token (``python -m services ps``)
        rules.append(_rule(f"{identity}-alive", ["liveliness_token"], [alive_key(identity, root)]))
    if publishes:
        rules.append(_rule(f"{identity}-publish", ["put", "delete"], publishes))
    if any(r.kind == "rpc" for r in mine):
        # the bus declares one queryable over all of a service's rpcs (so an unknown method gets an answer)
        rules.append(_rule(f"{identity}-serve", ["declare_queryable", "reply"], [f"{root}/{identity}/rpc/**"]))
    return rules


def _call_rules(identity: str, root: str, routes: tuple[Route, ...]) -> list[dict[str, Any]]:
    """What ``identity`` may call on other services (and its own)."""
    queries = [r.key(root) for r in routes if r.kind == "rpc" and identity in callers(r)]
    puts = [r.key(root) for r in routes if r.kind == "cmd" and identity in callers(r)]
    rules = [_rule(f"{identity}-query", ["query"], queries + [f"{root}/*/rpc/{n}" for n in PUBLIC_RPC_NAMES])]
    if puts:
        rules.append(_rule(f"{identity}-command", ["put"], puts))
    return rules


def acl_config(root: str = "lab", identities: tuple[str, ...] = IDENTITIES,
               routes: tuple[Route, ...] = ROUTES) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for the bus under ``root``: default deny, one subject per
    identity (by certificate common name), the rules of the module docstring."""
    rules = [
        _rule("read", ["declare_subscriber", "liveliness_query", "declare_liveliness_subscriber"], [f"{root}/**"]),
        _rule("deliver", _ALL_MESSAGES, ["**"], flow="egress"),
        _rule("router-link", _ALL_MESSAGES, ["**"]),
        _rule("replay", ["put"], [f"{REPLAY_PREFIX}/**"]),
    ]
    subjects = [{"id": i, "cert_common_names": [i]} for i in identities]
    policies: list[dict[str, Any]] = [{"id": "everyone", "rules": ["read", "deliver"], "subjects": list(identities)}]
    for ident in identities:
        own = _own_rules(ident, root, routes) + _call_rules(ident, root, routes)
        rules += own
        extra = ["router-link"] if ident == ROUTER else ["replay"] if ident == "recorder" else []
        policies.append({"id": ident, "rules": [r["id"] for r in own] + extra, "subjects": [ident]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
