"""The llm service shell: ``lab/llm/rpc/{generate,validate,reason}`` over the pure core.

    python -m services.llm            # or: python -m services.llm serve

Environment (besides the bus variables of services.runtime.config):
    AUTOCHEM_LLM_BACKEND        generator backend when a request names none (default ``minilm``, the
                                best measured on held-out phrasing; see bench/llm.py)
    AUTOCHEM_LLM_MAX_ROUNDS     the most validator-feedback rounds a request gets (default 3, at most
                                10); a request that asks for more gets this many
    AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES  the longest instruction taken, in UTF-8 bytes (default 4096); a
                                longer one gets a ``too_large`` Error before any parsing
    AUTOCHEM_LLM_ALLOWED_BACKENDS  comma-separated backends a request may name (default: the default
                                backend and ``parser``); any other gets a ``not_allowed`` Error listing
                                these, so that no caller can have the service load a model
    AUTOCHEM_LLM_OPENAI_URL     ``openai`` backend: base URL up to /v1, e.g. http://127.0.0.1:11434/v1
    AUTOCHEM_LLM_OPENAI_MODEL   ``openai`` backend: the model name the server knows
    AUTOCHEM_LLM_OPENAI_API_KEY ``openai`` backend: Bearer token (optional)
    AUTOCHEM_LLM_OPENAI_TIMEOUT_S  per HTTP request (default 60)
    AUTOCHEM_LLM_HF_MODEL       ``hf-lora`` backend: local model folder or GGUF file
    AUTOCHEM_LLM_HF_ADAPTER     ``hf-lora``/``smollm2-lora``: LoRA adapter folder (optional)
    AUTOCHEM_LLM_TAGGER_MODEL   ``tagger``/``tagger+parser``: the trained tagger's folder (default
                                ~/.cache/autochem/tagger; made by ``python -m training.tagger``)

Replies: ``generate`` answers a GenerateReply whose ``error``/``issues`` say why an instruction was
refused (impossible, ambiguous, absent objects), with a ``clarification`` (the question and the likeliest
readings, services/llm/clarify.py) where the user could answer it; a request that cannot be taken at all (an instruction
over the size limit, a backend outside the allow-list, max_rounds out of range) and a backend that cannot
run here get a typed Error instead.
``reason`` answers a ReasonReply, or an Error naming the object or why no tool or cell fits.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass

from schemas.base import Error
from schemas.llm import (
    GENERATE,
    REASON,
    VALIDATE,
    GenerateReply,
    GenerateRequest,
    ReasonReply,
    ReasonRequest,
    ValidateReply,
    ValidateRequest,
    XdlProtocol,
)
from services.llm.backend import BackendUnavailable
from services.llm.describe import describe
from services.llm.generator import BACKENDS, BackendSettings, Generator, GeneratorConfig
from services.llm.reasoner import Reasoner, ReasonError
from services.llm.validator import Validator
from services.runtime import ConfigError, ServiceContext, ServiceError
from services.runtime.log import current_request_id

DEFAULT_BACKEND = "minilm"
"""The measured best on held-out phrasing (bench/llm.py). Without its packages the service runs degraded
and answers ``unavailable`` for it; set AUTOCHEM_LLM_BACKEND=parser there."""
ENVIRONMENT: tuple[tuple[str, str], ...] = (
    ("AUTOCHEM_LLM_BACKEND", "generator backend when a request names none (default minilm)"),
    ("AUTOCHEM_LLM_MAX_ROUNDS", "the most validator-feedback rounds a request gets (default 3, at most 10)"),
    ("AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES", "the longest instruction taken, UTF-8 bytes (default 4096): too_large"),
    ("AUTOCHEM_LLM_ALLOWED_BACKENDS", "backends a request may name (default: the default backend and parser)"),
    ("AUTOCHEM_LLM_OPENAI_URL", "openai backend: base URL up to /v1"),
    ("AUTOCHEM_LLM_OPENAI_MODEL", "openai backend: the model name the server knows"),
    ("AUTOCHEM_LLM_OPENAI_API_KEY", "openai backend: Bearer token (optional)"),
    ("AUTOCHEM_LLM_OPENAI_TIMEOUT_S", "openai backend: per HTTP request, s (default 60)"),
    ("AUTOCHEM_LLM_HF_MODEL", "hf-lora backend: local model folder or GGUF file"),
    ("AUTOCHEM_LLM_HF_ADAPTER", "hf-lora and smollm2-lora backends: LoRA adapter folder (optional)"),
    ("AUTOCHEM_LLM_TAGGER_MODEL", "tagger backends: the trained tagger's folder (default ~/.cache/autochem/tagger)"),
    ("HF_HUB_OFFLINE", "never reach for a model hub (set to 1 by the minilm backend)"),
)
"""The variables of the module docstring, for ``python -m services.llm --help``."""
MAX_ROUNDS_LIMIT = 10
"""CLAIRify's bound on generate/validate rounds."""
MAX_INSTRUCTION_BYTES = 4096
"""A protocol instruction is a few sentences. The parser costs about 0.07 ms of CPU a byte (4 KB 0.3 s,
64 KB 4.4 s), so a 1 MB text would hold an rpc worker for over a minute: longer ones are refused unread."""


def _names(raw: str) -> tuple[str, ...]:
    return tuple(dict.fromkeys(x.strip() for x in raw.split(",") if x.strip()))


@dataclass(frozen=True)
class LlmConfig:
    """The service's typed config (the variables of the module docstring)."""

    # the generator backend of a request that names none, a key of BACKENDS (DEFAULT_BACKEND: why)
    backend: str = DEFAULT_BACKEND
    # the most generate/validate rounds a request gets, at most MAX_ROUNDS_LIMIT: a request's own
    # ``max_rounds`` (1..MAX_ROUNDS_LIMIT, default 3) is capped by it, so the operator bounds the work
    max_rounds: int = 3
    # what the optional backends need (endpoint, model and adapter paths), from the environment
    settings: BackendSettings = BackendSettings()
    # the longest instruction taken, in UTF-8 bytes (MAX_INSTRUCTION_BYTES: why)
    max_instruction_bytes: int = MAX_INSTRUCTION_BYTES
    # the backends a request may name; () means ``backend`` and ``parser`` (which loads no model)
    allowed_backends: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"AUTOCHEM_LLM_BACKEND={self.backend!r} is not a backend; "
                              f"choices: {', '.join(sorted(BACKENDS))}")
        if not 1 <= self.max_rounds <= MAX_ROUNDS_LIMIT:
            raise ConfigError(f"AUTOCHEM_LLM_MAX_ROUNDS must be 1..{MAX_ROUNDS_LIMIT}, got {self.max_rounds}")
        if self.max_instruction_bytes < 1:
            raise ConfigError(f"AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES must be >= 1, got {self.max_instruction_bytes}")
        if unknown := [b for b in self.allowed_backends if b not in BACKENDS]:
            raise ConfigError(f"AUTOCHEM_LLM_ALLOWED_BACKENDS names {', '.join(unknown)}, not backends; "
                              f"choices: {', '.join(sorted(BACKENDS))}")
        if self.allowed_backends and self.backend not in self.allowed_backends:
            raise ConfigError(f"AUTOCHEM_LLM_ALLOWED_BACKENDS ({', '.join(self.allowed_backends)}) must include "
                              f"the default backend {self.backend}")

    @property
    def allowed(self) -> tuple[str, ...]:
        """The backends a request may name, sorted."""
        return tuple(sorted(set(self.allowed_backends or (self.backend, "parser"))))

    @classmethod
    def from_env(cls, env: Mapping[str, str]) -> LlmConfig:
        """Parse the variables of the module docstring. Raises ConfigError naming the variable."""
        def num(name: str, default: str, tp: type[int] | type[float]) -> float:
            raw = env.get(name, default)
            try:
                return tp(raw)
            except ValueError:
                raise ConfigError(f"{name}={raw!r} is not {'an integer' if tp is int else 'a number'}") from None

        timeout = num("AUTOCHEM_LLM_OPENAI_TIMEOUT_S", "60", float)
        if timeout <= 0:
            raise ConfigError(f"AUTOCHEM_LLM_OPENAI_TIMEOUT_S must be > 0, got {timeout}")
        return cls(
            backend=env.get("AUTOCHEM_LLM_BACKEND", DEFAULT_BACKEND),
            max_rounds=int(num("AUTOCHEM_LLM_MAX_ROUNDS", "3", int)),
            max_instruction_bytes=int(num("AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES", str(MAX_INSTRUCTION_BYTES), int)),
            allowed_backends=_names(env.get("AUTOCHEM_LLM_ALLOWED_BACKENDS", "")),
            settings=BackendSettings(
                openai_url=env.get("AUTOCHEM_LLM_OPENAI_URL", ""),
                openai_model=env.get("AUTOCHEM_LLM_OPENAI_MODEL", ""),
                openai_api_key=env.get("AUTOCHEM_LLM_OPENAI_API_KEY", ""),
                openai_timeout_s=timeout,
                hf_model=env.get("AUTOCHEM_LLM_HF_MODEL", ""),
                hf_adapter=env.get("AUTOCHEM_LLM_HF_ADAPTER", ""),
                tagger_model=env.get("AUTOCHEM_LLM_TAGGER_MODEL", ""),
            ),
        )


class LlmCore:
    """The three rpcs as plain methods (typed request -> typed reply, or ServiceError).

    Generators are built on first use, one per backend name, and reused; a backend that cannot be
    built here is remembered with its reason, so each request for it gets the same typed Error. A
    backend instance is not assumed thread-safe: each has its own lock (the bus runs four rpc workers).
    """

    def __init__(self, config: LlmConfig) -> None:
        self.config = config
        self.validator = Validator()
        self.reasoner = Reasoner()
        self._lock = threading.Lock()
        self._gens: dict[str, tuple[Generator, threading.Lock] | BackendUnavailable] = {}

    def generator(self, name: str) -> tuple[Generator, threading.Lock]:
        """The generator for backend ``name``. Raises ServiceError (not_allowed, unavailable)."""
        if name not in self.config.allowed:
            raise ServiceError(Error(code="not_allowed", field="backend",
                                     message=f"backend {name!r} is not allowed here; allowed: "
                                             f"{', '.join(self.config.allowed)} (AUTOCHEM_LLM_ALLOWED_BACKENDS)"))
        with self._lock:
            got = self._gens.get(name)
            if got is None:
                try:
                    gen = Generator(GeneratorConfig(backend=name, max_rounds=self.config.max_rounds,
                                                    settings=self.config.settings), validator=self.validator)
                    got = (gen, threading.Lock())
                except BackendUnavailable as exc:
                    got = exc
                self._gens[name] = got
        if isinstance(got, BackendUnavailable):
            raise ServiceError(Error(code="unavailable", field="backend", message=f"backend {name}: {got}"))
        return got

    def generate(self, req: GenerateRequest, request_id: str = "") -> GenerateReply:
        if err := size_error(req.text, self.config.max_instruction_bytes):
            raise ServiceError(err)
        if not 1 <= req.max_rounds <= MAX_ROUNDS_LIMIT:
            raise ServiceError(Error(code="invalid_request", field="max_rounds",
                                     message=f"max_rounds must be 1..{MAX_ROUNDS_LIMIT}, got {req.max_rounds}"))
        gen, lock = self.generator(req.backend or self.config.backend)
        with lock:
            try:
                return gen.generate(req.text, req.inventory, max_rounds=min(req.max_rounds, self.config.max_rounds),
                                    request_id=request_id)
            except BackendUnavailable as exc:  # a remote backend that went away after start-up
                raise ServiceError(Error(code="unavailable", message=f"backend {gen.backend.name}: {exc}")) from None

    def validate(self, req: ValidateRequest) -> ValidateReply:
        res = self.validator.validate_text(req.xdl, req.inventory)
        parsed = res.layer != "syntax" and bool(res.steps)
        return ValidateReply(ok=res.ok, issues=tuple(res.issues),
                             protocol=XdlProtocol(xdl=req.xdl, steps=tuple(res.steps), summary=describe(res.steps))
                             if parsed else None)

    def reason(self, req: ReasonRequest) -> ReasonReply:
        try:
            return self.reasoner.reason(req)
        except ReasonError as exc:
            raise ServiceError(Error(code=exc.code, object_id=exc.object_id, message=str(exc))) from None


def size_error(text: str, limit: int) -> Error | None:
    """A ``too_large`` Error when ``text`` is over ``limit`` UTF-8 bytes, else None. Encoding is linear and
    cheap; it is the only work a too-long instruction costs."""
    size = len(text.encode("utf-8"))
    if size <= limit:
        return None
    return Error(code="too_large", field="text", service="llm",
                 message=f"the instruction is {size} bytes (UTF-8); the most taken is {limit} "
                         "(AUTOCHEM_LLM_MAX_INSTRUCTION_BYTES)")


def _rid() -> str:
    rid = current_request_id()
    return "" if rid == "-" else rid


def setup(ctx: ServiceContext) -> None:
    """Parse the config, build the default backend now (so a missing package shows at start-up, as a
    ``degraded`` status and a log line, not at the first request), and serve the three rpcs."""
    cfg = LlmConfig.from_env(ctx.env)
    core = LlmCore(cfg)
    try:
        core.generator(cfg.backend)
    except ServiceError as exc:
        ctx.status = "degraded"
        ctx.log.error("default backend unavailable: %s", exc.error.message)
    ctx.log.info("default backend %s, allowed %s, max_rounds %d, instructions up to %d bytes", cfg.backend,
                 ",".join(cfg.allowed), cfg.max_rounds, cfg.max_instruction_bytes)
    ctx.bus.serve(GENERATE, lambda req: core.generate(req, _rid()))
    ctx.bus.serve(VALIDATE, core.validate)
    ctx.bus.serve(REASON, core.reason)
