"""The audit copy of one rpc (``RpcAudit``), as the serving bus publishes it on ``<svc>/event/audit``.

A queryable cannot be observed from outside, so the server itself reports each call; the recorder
then keeps it like any other event (docs/operations.md, "Audit trail").
"""

from __future__ import annotations

import hashlib

from schemas.base import AUDIT_TEXT_MAX, Header, RpcAudit


def audit_record(rel: str, caller: str, request_id: str, request: bytes, outcome: str, reply: bytes,
                 duration_s: float) -> RpcAudit:
    """The RpcAudit of one call to ``rel`` (the key relative to the root; for an unknown method, the
    key that was asked): ``request``/``reply`` are the payload bytes as sent (the reply may be an
    Error); ``outcome`` is ``ok`` or the Error's code; duration_s: handler time, s."""
    req_text, req_cut = _text(request)
    rep_text, rep_cut = _text(reply)
    return RpcAudit(header=Header(request_id=request_id), route=rel, caller=caller, request_id=request_id,
                    request=req_text, request_bytes=len(request), request_sha256=hashlib.sha256(request).hexdigest(),
                    reply=rep_text, reply_bytes=len(reply), reply_sha256=hashlib.sha256(reply).hexdigest(),
                    outcome=outcome, duration_s=round(duration_s, 6), truncated=req_cut or rep_cut)


def _text(data: bytes) -> tuple[str, bool]:
    """The UTF-8 text of ``data`` (invalid bytes replaced), cut at AUDIT_TEXT_MAX characters; (text, cut)."""
    text = data[: AUDIT_TEXT_MAX * 4].decode("utf-8", "replace")  # a character is at most 4 bytes
    cut = len(text) > AUDIT_TEXT_MAX or len(data) > AUDIT_TEXT_MAX * 4
    return text[:AUDIT_TEXT_MAX], cut
