"""The typed bus: publish, subscribe, serve an rpc and call one, over one Zenoh session.

Every payload is decoded once, here, into the route's message type; domain code never sees bytes.
Zenoh callbacks only enqueue: decoding, handlers and every Zenoh call run on the bus's own worker
threads, so no callback blocks and none calls back into Zenoh.

    with Bus.open(BusConfig.from_env("sim", os.environ)) as bus:
        bus.serve(SIM_RESET, on_reset)                 # handler(request) -> reply, or raise ServiceError
        bus.subscribe(SIM_WRIST_VEL, on_wrist)         # handler(message)
        clock = bus.publisher(SIM_CLOCK); clock.put(SimClock(...))
        reply = bus.call(PLANNER_PLAN, request, timeout_s=60)   # raises RpcError with a typed Error
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from schemas.base import Error, Message
from schemas.keys import Route, alive_key, audit_route, error_route
from services.runtime.abort import POLL_S, current_abort
from services.runtime.audit import audit_record
from services.runtime.codec import Codec, DecodeFailure, decode_error, encode, encoding_for
from services.runtime.config import BusConfig, zenoh_config
from services.runtime.limits import BusLimits, DropLog, Guard
from services.runtime.log import request_context

M = TypeVar("M", bound=Message)
log = logging.getLogger("autochem.bus")

_STOP = object()


class BusUnavailable(RuntimeError):
    """The router did not answer within the connect timeout."""


class BusClosed(RuntimeError):
    """A publish after the bus (or its publisher) was closed, e.g. from a thread racing shutdown."""


class ServiceError(Exception):
    """Raised by an rpc handler to reply with a typed Error instead of a result."""

    def __init__(self, error: Error) -> None:
        super().__init__(error.message)
        self.error = error


class RpcError(Exception):
    """An rpc call ended in a typed Error: the service replied with one, nobody answered, or time ran out."""

    def __init__(self, error: Error) -> None:
        super().__init__(f"[{error.code}] {error.message}")
        self.error = error


def new_request_id() -> str:
    return uuid.uuid4().hex[:12]


def _caller(info: zenoh.SourceInfo | None) -> str:
    """The Zenoh session id a query or sample declares as its source, "" when it declares none."""
    return str(info.source_id.zid) if info is not None else ""


def _rid(attachment: zenoh.ZBytes | None) -> str:
    if attachment is None:
        return ""
    try:
        return attachment.to_bytes().decode("utf-8")[:64]
    except UnicodeDecodeError:
        return ""


class Publisher(Generic[M]):
    """A declared publisher for one route; ``put`` checks the message type before it sends."""

    def __init__(self, bus: Bus, route: Route) -> None:
        self.route = route
        self.key = bus.key(route)
        cc = zenoh.CongestionControl.DROP if route.lossy else zenoh.CongestionControl.BLOCK
        enc = "application/octet-stream" if route.binary else encoding_for(route.type)
        self._pub = bus.session.declare_publisher(
            self.key, encoding=enc, congestion_control=cc, reliability=zenoh.Reliability.RELIABLE
        )
        # A Zenoh publisher must not be used from two threads at once, nor undeclared while a put is
        # in flight (the binding aborts the process): every use goes through this lock.
        self._lock = threading.Lock()
        self._closed = False
        self._source = self._pub.id
        self._sn = 0

    def _send(self, payload: bytes, **kw: Any) -> None:
        with self._lock:
            if self._closed:
                raise BusClosed(f"{self.key}: the publisher is closed")
            self._sn = (self._sn + 1) & 0xFFFFFFFF
            self._pub.put(payload, source_info=zenoh.SourceInfo(self._source, self._sn), **kw)

    def put(self, msg: M, *, request_id: str = "") -> None:
        if self.route.binary:
            raise TypeError(f"{self.key} is a binary route: use put_binary(header, data)")
        self._check(msg)
        self._send(encode(msg), attachment=request_id.encode() if request_id else None)

    def put_binary(self, header: M, data: bytes, *, encoding: str) -> None:
        """Send raw ``data`` (e.g. an image) with the typed ``header`` as the attachment."""
        if not self.route.binary:
            raise TypeError(f"{self.key} carries JSON: use put(msg)")
        self._check(header)
        self._send(data, encoding=encoding, attachment=encode(header))

    def _check(self, msg: Message) -> None:
        if type(msg) is not self.route.type:
            raise TypeError(f"{self.key} carries {self.route.type.__name__}, not {type(msg).__name__}")

    def undeclare(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._pub.undeclare()


class _Worker:
    """A thread that drains one queue in order; a handler that raises is logged, never fatal."""

    def __init__(self, name: str, fn: Callable[[Any], None], q: queue.SimpleQueue[Any] | None = None) -> None:
        self.q: queue.SimpleQueue[Any] = q if q is not None else queue.SimpleQueue()
        self._fn = fn
        self._t = threading.Thread(target=self._run, name=name, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while True:
            item = self.q.get()
            if item is _STOP:
                return
            try:
                self._fn(item)
            except Exception:
                log.exception("handler failed on %s", threading.current_thread().name)

    def join(self, timeout_s: float) -> None:
        self._t.join(timeout_s)



class Bus:
    """A service's typed view of a Zenoh session. Use as a context manager; ``close`` always runs."""

    def __init__(self, session: zenoh.Session, cfg: BusConfig, *, owns_session: bool, rpc_workers: int = 4,
                 limits: BusLimits | None = None) -> None:
        self.session = session
        self.cfg = cfg
        self.service = cfg.service
        self._owns = owns_session
        self._closed = False
        self._lock = threading.Lock()
        self._decls: list[Any] = []
        self._workers: list[_Worker] = []
        self._publishers: dict[str, Publisher[Any]] = {}
        self._handlers: dict[str, tuple[Route, Codec[Any], Callable[[Any], Message]]] = {}
        self._rpc_queue: queue.SimpleQueue[Any] | None = None
        self._n_rpc_workers = rpc_workers
        self._token: Any = None
        self.limits = limits if limits is not None else BusLimits()
        self.guard = Guard(self.limits, log)
        self._dedicated: list[zenoh.KeyExpr] = []
        self._dedicated_q: queue.SimpleQueue[Any] | None = None
        self._call_sn = 0

    @classmethod
    def open(cls, cfg: BusConfig, *, limits: BusLimits | None = None) -> Bus:
        """Open a session, retrying until the router answers or ``cfg.connect_timeout_s`` passes.

        Raises BusUnavailable naming the endpoint.
        """
        deadline = time.monotonic() + cfg.connect_timeout_s
        delay, last_note, attempts = 0.05, 0.0, 0
        while True:
            attempts += 1
            try:
                session = zenoh.open(zenoh_config(cfg))
                if attempts > 1:
                    log.info("connected to %s after %d attempts", cfg.endpoint, attempts)
                return cls(session, cfg, owns_session=True, limits=limits)
            except zenoh.ZError as exc:
                now = time.monotonic()
                if now >= deadline:
                    raise BusUnavailable(
                        f"no Zenoh router answered at {cfg.endpoint} within {cfg.connect_timeout_s:g} s "
                        f"({attempts} attempts; last error: {str(exc).split(' at ')[0]})"
                    ) from None
                if now - last_note > 2.0:
                    log.info("waiting for the router at %s ...", cfg.endpoint)
                    last_note = now
                time.sleep(min(delay, max(deadline - now, 0.0)))
                delay = min(delay * 2, 0.5)

    @classmethod
    def on_session(cls, session: zenoh.Session, cfg: BusConfig, *, limits: BusLimits | None = None) -> Bus:
        """A bus that shares an existing session (in-process tests); closing it leaves the session open."""
        return cls(session, cfg, owns_session=False, limits=limits)

    def key(self, route: Route) -> str:
        return route.key(self.cfg.root)

    @property
    def drops(self) -> DropLog:
        """The payloads this bus dropped, per (route, reason), over its limits."""
        return self.guard.drops

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- publish -------------------------------------------------------------------------------

    def publisher(self, route: Route) -> Publisher[Any]:
        """The (cached) publisher for ``route``; only the owning service publishes state/event."""
        if route.kind == "rpc":
            raise ValueError(f"{route.rel} is an rpc: use call()")
        if route.kind in ("state", "event") and route.service != self.service:
            raise ValueError(f"{self.service} may not publish {route.rel}: it belongs to {route.service}")
        with self._lock:
            pub = self._publishers.get(route.rel)
            if pub is None:
                pub = self._publishers[route.rel] = Publisher(self, route)
            return pub

    def publish(self, route: Route, msg: Message, *, request_id: str = "") -> None:
        self.publisher(route).put(msg, request_id=request_id)

    def report_error(self, error: Error) -> None:
        """Publish ``error`` on this service's ``event/error`` key (for payloads that have no reply)."""
        if not error.service:
            error = Error(**{**_fields(error), "service": self.service})
        try:
            self.publish(error_route(self.service), error)
        except zenoh.ZError:
            log.exception("could not publish an error event")

    # -- subscribe -----------------------------------------------------------------------------

    def subscribe(self, route: Route, handler: Callable[[Any], None], *, key: str | None = None) -> None:
        """Call ``handler(msg)`` for every message on ``route`` (in arrival order, on a worker thread).

        For a binary route the handler gets ``(header, data: bytes)``. ``key`` overrides the key
        expression (a replay prefix, a wildcard over several services). A payload that does not
        decode is reported on this service's ``event/error`` key and logged, and the subscription
        goes on.
        """
        if route.kind == "rpc":
            raise ValueError(f"{route.rel} is an rpc: use serve() or call()")
        key = key or self.key(route)
        codec: Codec[Any] = Codec(route.type, key)

        def deliver(item: tuple[str, bytes, str | None, bytes | None, str]) -> None:
            k, payload, enc, att, caller = item
            ok, error = self.guard.payload(route, k, len(payload) + len(att or b""), caller)
            if error is not None:
                self.report_error(error)
            if not ok:
                return
            try:
                if route.binary:
                    header = codec.decode(att or b"", None)
                    handler((header, payload))
                else:
                    handler(codec.decode(payload, enc))
            except DecodeFailure as f:
                log.warning("dropped a bad payload on %s: %s", k, f.error.message)
                self.report_error(f.error)

        worker = _Worker(f"{self.service}:sub:{route.rel}", deliver)
        self._workers.append(worker)

        def on_sample(s: zenoh.Sample) -> None:
            att = s.attachment.to_bytes() if s.attachment is not None else None
            worker.q.put((str(s.key_expr), s.payload.to_bytes(), str(s.encoding), att, _caller(s.source_info)))

        self._decls.append(self.session.declare_subscriber(key, on_sample))

    # -- rpc: serve ----------------------------------------------------------------------------

    def serve(self, route: Route, handler: Callable[[Any], Message], *, dedicated: bool = False) -> None:
        """Answer ``route`` with ``handler(request) -> reply``; raise ServiceError to reply an Error.

        All of a service's rpcs share one queryable on ``<root>/<svc>/rpc/**``, so a method nobody
        serves still gets a typed ``unknown_method`` Error instead of silence. ``dedicated``: answer
        this route on a thread of its own that never waits behind the handler pool (the built-in
        ping, so that a busy service still answers its healthcheck); its calls are not audited.
        """
        if route.kind != "rpc" or route.reply is None:
            raise ValueError(f"{route.rel} is not an rpc route")
        if route.service != self.service:
            raise ValueError(f"{self.service} may not serve {route.rel}: it belongs to {route.service}")
        with self._lock:
            self._handlers[self.key(route)] = (route, Codec(route.type, self.key(route)), handler)
            if dedicated:
                self._dedicated.append(zenoh.KeyExpr(self.key(route)))
            if self._rpc_queue is None:
                self._start_rpc()

    def _start_rpc(self) -> None:
        q: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._rpc_queue = q
        for i in range(self._n_rpc_workers):  # all rpc workers drain one queue
            self._workers.append(_Worker(f"{self.service}:rpc{i}", self._answer, q))
        dq: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._dedicated_q = dq
        self._workers.append(_Worker(f"{self.service}:rpc-dedicated", lambda query: self._answer(query, audit=False), dq))
        self._decls.append(
            self.session.declare_queryable(f"{self.cfg.root}/{self.service}/rpc/**", self._on_query)
        )

    def _on_query(self, query: zenoh.Query) -> None:
        """The Zenoh callback: only picks the queue (a dedicated route's, or the pool's)."""
        ke = query.key_expr
        dedicated = any(ke.includes(d) for d in self._dedicated)
        (self._dedicated_q if dedicated else self._rpc_queue).put(query)  # type: ignore[union-attr]

    def _answer(self, query: zenoh.Query, audit: bool = True) -> None:
        with query:
            key = str(query.key_expr)
            rid = _rid(query.attachment)
            caller = _caller(query.source_info)
            payload = query.payload.to_bytes() if query.payload is not None else b""
            with request_context(rid):
                entry = self._handlers.get(key) or self._match_wildcard(query.key_expr)
                t0 = time.monotonic()
                if entry is None:
                    served = ", ".join(sorted(k.rsplit("/", 1)[-1] for k in self._handlers))
                    outcome, reply_bytes = self._reply_err(query, Error(
                        code="unknown_method", service=self.service, request_id=rid,
                        message=f"{key}: {self.service} serves no such rpc; it serves: {served}"))
                    rel = key.removeprefix(self.cfg.root + "/")
                else:
                    outcome, reply_bytes = self._outcome(query, entry, payload, rid, caller)
                    rel = entry[0].rel
                if audit:
                    self._audit(rel, caller, rid, payload, outcome, reply_bytes, time.monotonic() - t0)

    def _outcome(self, query: zenoh.Query, entry: tuple[Route, Codec[Any], Callable[[Any], Message]],
                 payload: bytes, rid: str, caller: str) -> tuple[str, bytes]:
        """Check the limits, run the handler, send the reply. Returns (``ok`` or the error code, reply bytes)."""
        route, codec, handler = entry
        refused = self.guard.request(route, len(payload), caller)
        if refused is not None:
            return self._reply_err(query, _with(refused, service=self.service, request_id=rid))
        enc = str(query.encoding) if query.encoding is not None else None
        try:
            request = codec.decode(payload, enc)
            reply = handler(request)
        except DecodeFailure as f:
            log.warning("rejected a bad request: %s", f.error.message)
            return self._reply_err(query, _with(f.error, service=self.service, request_id=rid))
        except ServiceError as e:
            return self._reply_err(query, _with(e.error, service=self.service, request_id=rid))
        except Exception as exc:  # a bug in a handler: reply, log, keep serving
            log.exception("rpc %s failed", route.rel)
            return self._reply_err(query, Error(code="internal", service=self.service, request_id=rid,
                                                message=f"{route.rel}: {type(exc).__name__}: {exc}"))
        if type(reply) is not route.reply:
            return self._reply_err(query, Error(code="internal", service=self.service, request_id=rid,
                                                message=f"{route.rel}: handler returned {type(reply).__name__}, "
                                                f"expected {route.reply.__name__ if route.reply else '?'}"))
        data = encode(reply)
        refused = self.guard.reply(route, len(data))
        if refused is not None:
            log.warning("%s", refused.message)
            return self._reply_err(query, _with(refused, service=self.service, request_id=rid))
        query.reply(self.key(route), data, encoding=encoding_for(route.reply),
                    attachment=rid.encode() if rid else None)
        return "ok", data

    def _audit(self, rel: str, caller: str, rid: str, request: bytes, outcome: str, reply: bytes,
               duration_s: float) -> None:
        """Publish the RpcAudit copy of one call on this service's ``event/audit`` key."""
        try:
            self.publish(audit_route(self.service), audit_record(rel, caller, rid, request, outcome, reply,
                                                                 duration_s), request_id=rid)
        except (zenoh.ZError, BusClosed):
            log.exception("could not publish the audit record of %s", rel)

    def _match_wildcard(self, ke: zenoh.KeyExpr) -> tuple[Route, Codec[Any], Callable[[Any], Message]] | None:
        """A wildcard query (``lab/*/rpc/ping``) is answered by the one served route it includes."""
        matches = [v for k, v in self._handlers.items() if ke.includes(zenoh.KeyExpr(k))]
        return matches[0] if len(matches) == 1 else None

    def _reply_err(self, query: zenoh.Query, error: Error) -> tuple[str, bytes]:
        """Reply ``error``; returns (its code, its bytes) for the audit record."""
        data = encode(error)
        query.reply_err(data, encoding=encoding_for(Error))
        return error.code, data

    # -- rpc: call -----------------------------------------------------------------------------

    def call(self, route: Route, request: Message, *, timeout_s: float = 5.0, request_id: str = "") -> Any:
        """Send ``request`` and return the typed reply.

        Raises RpcError whose ``error.code`` is the service's own code, ``unavailable`` when no
        service answered (not running, or it went away before it answered: Zenoh ends the query
        within one lease), ``timeout`` when it did not answer in time, ``validation`` when the reply
        does not decode, or ``cancelled`` when this thread's abort event is set (``abort.abortable``).
        """
        if route.kind != "rpc" or route.reply is None:
            raise ValueError(f"{route.rel} is not an rpc route")
        if type(request) is not route.type:
            raise TypeError(f"{route.rel} takes {route.type.__name__}, not {type(request).__name__}")
        key = self.key(route)
        rid = request_id or new_request_id()
        with self._lock:
            self._call_sn = (self._call_sn + 1) & 0xFFFFFFFF
            sn = self._call_sn
        replies: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.session.get(key, payload=encode(request), encoding=encoding_for(route.type),
                         attachment=rid.encode(), timeout=timeout_s,
                         source_info=zenoh.SourceInfo(self.session.id, sn),
                         handler=zenoh.handlers.Callback(replies.put, lambda: replies.put(_STOP)))
        r = self._first_reply(replies, timeout_s, rid, key)
        if r is _STOP:
            raise RpcError(Error(code="unavailable", request_id=rid,
                                 message=f"{key}: no {route.service} service answered (is it running?)"))
        if r.ok is not None:
            try:
                return Codec(route.reply, key).decode(r.ok.payload.to_bytes(), str(r.ok.encoding))
            except DecodeFailure as f:
                raise RpcError(f.error) from None
        err = decode_error(r.err.payload.to_bytes() if r.err is not None else b"", key)
        if err.code == "timeout" and not err.service:  # Zenoh's own "Timeout", not a service's Error
            err = Error(code="timeout", request_id=rid, message=f"{key}: {route.service} did not answer "
                        f"within {timeout_s:g} s")
        raise RpcError(err)

    @staticmethod
    def _first_reply(replies: queue.SimpleQueue[Any], timeout_s: float, rid: str, key: str) -> Any:
        """The first reply, or _STOP when the query ended with none (nobody answered, or the one who
        would have went away). Raises RpcError ``cancelled`` once this thread's abort event is set."""
        abort = current_abort()
        deadline = time.monotonic() + timeout_s + 5.0  # Zenoh ends the query at timeout_s; this is a backstop
        while True:
            if abort is not None and abort.is_set():
                raise RpcError(Error(code="cancelled", request_id=rid, message=f"{key}: the call was abandoned"))
            left = deadline - time.monotonic()
            if left <= 0:
                raise RpcError(Error(code="timeout", request_id=rid, message=f"{key}: no answer and no end of "
                                     f"the query within {timeout_s:g} s"))
            try:
                return replies.get(timeout=min(POLL_S, left) if abort is not None else left)
            except queue.Empty:
                continue

    # -- liveliness and shutdown ---------------------------------------------------------------

    def declare_alive(self) -> None:
        """Declare the ``<root>/<svc>/alive`` liveliness token (removed when the session closes)."""
        if self._token is None:
            self._token = self.session.liveliness().declare_token(alive_key(self.service, self.cfg.root))

    def watch_liveliness(self, callback: Callable[[Any], None]) -> None:
        """Call ``callback(sample)`` for every ``<root>/*/alive`` token present now (history) and for each
        appearance (PUT) and loss (DELETE) after; on Zenoh's thread, so it must be quick."""
        self._decls.append(self.session.liveliness().declare_subscriber(f"{self.cfg.root}/*/alive", callback,
                                                                        history=True))

    def connected(self) -> bool:
        """Whether this process reaches a router now (always True for an in-process peer, which needs none)."""
        if self.cfg.mode != "client":
            return True
        try:
            return any(True for _ in self.session.info.routers_zid())
        except zenoh.ZError:
            return False

    def alive_services(self, timeout_s: float = 1.0) -> list[str]:
        """Names of the services whose liveliness token is present now."""
        names = []
        for r in self.session.liveliness().get(f"{self.cfg.root}/*/alive", timeout=timeout_s):
            if r.ok is not None:
                names.append(str(r.ok.key_expr).split("/")[-2])
        return sorted(names)

    def close(self) -> None:
        """Undeclare everything and close the session (a session left open hangs interpreter exit)."""
        if self._closed:
            return
        self._closed = True
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except zenoh.ZError:
                pass
        for p in self._publishers.values():
            try:
                p.undeclare()
            except zenoh.ZError:
                pass
        if self._token is not None:
            try:
                self._token.undeclare()
            except zenoh.ZError:
                pass
        for w in self._workers:  # one stop per worker; rpc workers share a queue and take one each
            w.q.put(_STOP)
        deadline = time.monotonic() + 2.0
        for w in self._workers:
            w.join(max(deadline - time.monotonic(), 0.0))
        if self._owns:
            self.session.close()


def _fields(msg: Message) -> dict[str, Any]:
    return {f: getattr(msg, f) for f in msg.__struct_fields__}


def _with(error: Error, **changes: Any) -> Error:
    return Error(**{**_fields(error), **{k: v for k, v in changes.items() if not getattr(error, k)}})
