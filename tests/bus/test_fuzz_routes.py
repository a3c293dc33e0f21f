"""Every rpc and command route fuzzed from its JSON Schema against the real services (bench/fuzz.py):
each payload, valid or malformed, gets a typed reply in time, and no service crashes, hangs or
logs a traceback. CI-sized: 25 payloads a route from a fixed seed; ``bench/fuzz.py`` runs more."""

from __future__ import annotations

from collections.abc import Iterator

import msgspec
import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings

from bench.fuzz import FUZZED_SERVICES, SEED, Fuzzer, fuzz_lab, fuzzable_routes
from bench.fuzz_payloads import Payload, RouteSchema
from schemas.keys import Route

EXAMPLES = 25
SECONDS = 20.0
ROUTES = fuzzable_routes()
FUZZED = [r for r in ROUTES if r.service in FUZZED_SERVICES]


@pytest.fixture(scope="module")
def fuzzer() -> Iterator[Fuzzer]:
    with fuzz_lab(FUZZED) as fz:
        yield fz


def test_only_the_services_without_handlers_of_their_own_are_left_out() -> None:
    # a new service's routes are fuzzed once the fuzz starts it; until then they are listed here
    assert sorted(r.rel for r in ROUTES if r not in FUZZED) == [
        "launcher/rpc/ping", "launcher/rpc/status", "recorder/rpc/ping", "viewer/rpc/ping", "viz/rpc/ping"]


@pytest.mark.parametrize("route", ROUTES, ids=[r.rel for r in ROUTES])
def test_the_payloads_agree_with_the_decoder(route: Route) -> None:
    """Without a bus: msgspec takes exactly the drawn payloads that the JSON Schema takes."""
    rs = RouteSchema(route)
    decoder = msgspec.json.Decoder(route.type)
    seen: dict[bool, int] = {True: 0, False: 0}

    @seed(SEED)
    @settings(max_examples=EXAMPLES, deadline=None, database=None, phases=(Phase.explicit, Phase.generate),
              suppress_health_check=list(HealthCheck))
    @given(rs.payloads())
    def check(p: Payload) -> None:
        seen[p.valid] += 1
        if p.encoding != rs.encoding and p.encoding is not None:
            return  # refused for its encoding (the fuzz over the bus checks that)
        try:
            decoder.decode(p.data if p.data.strip() else b"{}")
            took = True
        except msgspec.DecodeError:
            took = False
        assert took == p.valid, f"{route.rel}: schema says {p.valid}, msgspec says {took}: {p.preview()}"

    check()
    assert seen[True] and seen[False], seen


@pytest.mark.parametrize("route", FUZZED, ids=[r.rel for r in FUZZED])
def test_every_payload_gets_a_typed_answer_and_the_service_lives(fuzzer: Fuzzer, route: Route) -> None:
    tally = fuzzer.run(route, EXAMPLES, SECONDS)
    assert tally.sent >= min(EXAMPLES, 10), tally
    assert tally.valid and tally.sent > tally.valid, tally  # both kinds reached the service
    assert tally.replies + sum(tally.errors.values()) >= tally.sent, tally
    assert not tally.failures, "\n".join(tally.failures)


def test_every_service_stops_cleanly_and_logged_no_traceback(fuzzer: Fuzzer) -> None:
    """Runs last: it stops the lab the other tests fuzzed."""
    codes = fuzzer.lab.close()
    assert codes == dict.fromkeys(codes, 0) and set(codes) == set(FUZZED_SERVICES), codes
    tracebacks = {name: fuzzer.lab.tracebacks(name) for name in codes}
    assert not any(tracebacks.values()), tracebacks
