"""Key filters (``--include``/``--exclude``) and key rewriting for replay (``--prefix``/``--remap``).

Filters are Zenoh key expressions (``lab/sim/**``, ``lab/*/state/health``) matched with Zenoh's
own ``KeyExpr.includes``, so a filter means on the command line what it means on the bus.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import zenoh

from recorder.errors import EXIT_USAGE, RecorderError

_WILD = ("*", "$*")


def key_expr(text: str, what: str) -> zenoh.KeyExpr:
    """Parse a key expression; a malformed one raises RecorderError naming ``what`` (e.g. ``--include``)."""
    try:
        return zenoh.KeyExpr(text)
    except zenoh.ZError as exc:
        reason = str(exc).split(" at ")[0]
        raise RecorderError(f"{what} {text!r} is not a valid Zenoh key expression: {reason}", EXIT_USAGE) from None


def plain_key(text: str, what: str) -> str:
    """A key without wildcards (a replay prefix or a remap side). Raises RecorderError."""
    text = text.strip()
    if not text:
        raise RecorderError(f"{what} is empty", EXIT_USAGE)
    key_expr(text, what)
    if any(w in text for w in _WILD):
        raise RecorderError(f"{what} {text!r} must be a plain key, without wildcards", EXIT_USAGE)
    return text


def under(key: str, prefix: str) -> bool:
    """True when ``key`` is ``prefix`` or lies below it, chunk-wise (``lab/a`` is under ``lab``, ``labx`` is not)."""
    return key == prefix or key.startswith(prefix + "/")


@dataclass
class KeyFilter:
    """Keep a key when some include matches it and no exclude does. An empty include list keeps all."""

    include: Sequence[str] = ()
    exclude: Sequence[str] = ()
    _inc: list[zenoh.KeyExpr] = field(init=False, repr=False)
    _exc: list[zenoh.KeyExpr] = field(init=False, repr=False)
    _cache: dict[str, bool] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        self._inc = [key_expr(k, "--include") for k in self.include]
        self._exc = [key_expr(k, "--exclude") for k in self.exclude]

    def __call__(self, key: str) -> bool:
        hit = self._cache.get(key)
        if hit is None:
            ke = zenoh.KeyExpr(key)
            hit = (not self._inc or any(i.includes(ke) for i in self._inc)) and not any(
                e.includes(ke) for e in self._exc
            )
            self._cache[key] = hit
        return hit


@dataclass(frozen=True)
class Remapper:
    """Rewrites recorded keys for replay.

    ``prefix='replay'`` maps ``lab/sim/state/clock`` to ``replay/lab/sim/state/clock``;
    ``remaps=[('lab', 'replay')]`` maps it to ``replay/sim/state/clock`` (chunk-wise prefix
    replacement, first matching rule wins, unmatched keys are kept as they are).
    """

    prefix: str = ""
    remaps: tuple[tuple[str, str], ...] = ()

    @classmethod
    def parse(cls, prefix: str | None, remaps: Sequence[str]) -> Remapper:
        """From ``--prefix P`` and ``--remap FROM=TO`` (repeatable). Raises RecorderError on bad input."""
        rules: list[tuple[str, str]] = []
        for r in remaps:
            frm, sep, to = r.partition("=")
            if not sep:
                raise RecorderError(f"--remap {r!r}: expected FROM=TO, e.g. --remap lab=replay", EXIT_USAGE)
            rules.append((plain_key(frm, f"--remap {r!r}: FROM"), plain_key(to, f"--remap {r!r}: TO")))
        p = plain_key(prefix.strip("/"), "--prefix") if prefix is not None else ""
        return cls(prefix=p, remaps=tuple(rules))

    def __call__(self, key: str) -> str:
        for frm, to in self.remaps:
            if under(key, frm):
                key = to + key[len(frm):]
                break
        return f"{self.prefix}/{key}" if self.prefix else key
