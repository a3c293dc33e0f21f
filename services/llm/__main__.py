"""The llm service's command line.

    python -m services.llm                 # the bus service (also: python -m services.llm serve)

Batch mode, no bus, for evaluation:

    echo '{"text": "stir beaker_A for 20 s", "inventory": [{"id": "beaker_A", "kind": "beaker", "volume_ml": 5}]}' \
        | python -m services.llm generate --batch

Each input line is ``{"text": ..., "inventory": [{"id": ..., "kind": ..., "volume_ml"?: ..., "reagent"?: ...}]}``;
each output line is ``{"xdl": ...}`` or ``{"error": ..., "code": ...}``, in input order. A line that does not
decode, or whose text is over AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES, gets an ``{"error": ...}`` line naming the
problem; the run goes on.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import msgspec

from schemas.llm import InventoryItem
from services.llm.backend import BackendUnavailable
from services.llm.generator import BACKENDS, Generator, GeneratorConfig
from services.llm.service import ENVIRONMENT, MAX_INSTRUCTION_BYTES, LlmConfig, setup, size_error
from services.runtime import ConfigError, run_service
from services.runtime.usage import service_parser

SUMMARY = "instruction -> validated XDL, the validator and the Action Reasoner, on the bus (serve, the default) " \
    "or in batch mode (generate --batch, no bus)"


class BatchLine(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One stdin line of ``generate --batch`` (a command-line format, not a bus message)."""

    text: str
    inventory: tuple[InventoryItem, ...]


def _batch(gen: Generator, lines: Sequence[str] | None = None, max_bytes: int = MAX_INSTRUCTION_BYTES) -> int:
    decoder = msgspec.json.Decoder(BatchLine)
    enc = msgspec.json.Encoder()
    out = sys.stdout
    source = lines if lines is not None else sys.stdin
    for n, line in enumerate(source, start=1):
        if not line.strip():
            continue
        try:
            req = decoder.decode(line)
        except msgspec.DecodeError as e:
            out.write(enc.encode({"error": f"line {n}: {e}", "code": "validation"}).decode() + "\n")
            continue
        if err := size_error(req.text, max_bytes):
            out.write(enc.encode({"error": f"line {n}: {err.message}", "code": err.code}).decode() + "\n")
            continue
        reply = gen.generate(req.text, req.inventory)
        if reply.protocol is not None:
            out.write(enc.encode({"xdl": reply.protocol.xdl}).decode() + "\n")
        else:
            assert reply.error is not None
            out.write(enc.encode({"error": reply.error.message, "code": reply.error.code}).decode() + "\n")
        out.flush()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    import os

    ap = service_parser("python -m services.llm", SUMMARY, ENVIRONMENT)
    sub = ap.add_subparsers(dest="cmd")
    sub.add_parser("serve", help="run the bus service (the default)")
    g = sub.add_parser("generate", help="instruction -> validated XDL")
    g.add_argument("--batch", action="store_true", required=True, help="NDJSON on stdin, NDJSON on stdout")
    g.add_argument("--backend", default=None, choices=sorted(BACKENDS),
                   help="default: AUTOCHEM_LLM_BACKEND, else the service default")
    g.add_argument("--max-rounds", type=int, default=3)
    args = ap.parse_args(argv)
    if args.cmd in (None, "serve"):
        return run_service("llm", setup, argv=[])
    try:
        cfg = LlmConfig.from_env(os.environ)
        gen = Generator(GeneratorConfig(backend=args.backend or cfg.backend, max_rounds=args.max_rounds,
                                        settings=cfg.settings))
    except (ConfigError, BackendUnavailable, ValueError) as exc:
        print(f"python -m services.llm: {exc}", file=sys.stderr)
        return 2
    return _batch(gen, max_bytes=cfg.max_instruction_bytes)


if __name__ == "__main__":
    raise SystemExit(main())
