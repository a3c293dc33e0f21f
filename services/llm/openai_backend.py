"""Backend ``openai``: an OpenAI-compatible chat endpoint (Ollama, vLLM, llama.cpp server) held to the JSON
intermediate form by a per-request JSON schema whose object fields are the inventory's ids.

Standard library only (``urllib``). One POST ``{url}/chat/completions`` per round:

    {"model": ..., "temperature": 0, "messages": [system, user],
     "response_format": {"type": "json_schema", "json_schema": {"name": "xdl_steps", "strict": true,
                                                                 "schema": steps_schema(inventory)}}}

Failures are typed GenerationErrors: ``unavailable`` (connection refused, HTTP error status), ``timeout``,
``validation`` (the reply is not a chat completion, or its content is not the form).
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from collections.abc import Sequence
from typing import Any

from schemas.llm import InventoryItem, Step, ValidationIssue
from services.llm.backend import BackendUnavailable, GenerationError
from services.llm.jsonform import SYSTEM, decode_steps, prompt, steps_schema

MAX_REPLY_BYTES = 1 << 20
"""A chat completion for a few steps is a few kB; more means the server is not what we think it is."""


class OpenAIBackend:
    """``url``: base URL up to ``/v1``; ``model``: the server's model name. Raises BackendUnavailable when
    either is missing."""

    name = "openai"

    def __init__(self, url: str, model: str, *, api_key: str = "", timeout_s: float = 60.0) -> None:
        if not url:
            raise BackendUnavailable("backend openai needs an endpoint: set AUTOCHEM_LLM_OPENAI_URL "
                                     "(e.g. http://127.0.0.1:11434/v1) and AUTOCHEM_LLM_OPENAI_MODEL")
        if not url.startswith(("http://", "https://")):
            raise BackendUnavailable(f"AUTOCHEM_LLM_OPENAI_URL={url!r} is not an http(s) URL")
        if not model:
            raise BackendUnavailable("backend openai needs a model name: set AUTOCHEM_LLM_OPENAI_MODEL")
        self.url = url.rstrip("/") + "/chat/completions"
        self.model = model
        self.api_key = api_key
        self.timeout_s = timeout_s

    def request_body(self, text: str, inventory: Sequence[InventoryItem],
                     feedback: Sequence[ValidationIssue] = ()) -> dict[str, Any]:
        """The JSON body of one chat-completion request."""
        return {
            "model": self.model,
            "temperature": 0,
            "messages": [{"role": "system", "content": SYSTEM},
                         {"role": "user", "content": prompt(text, inventory, feedback)}],
            "response_format": {"type": "json_schema", "json_schema": {
                "name": "xdl_steps", "strict": True, "schema": steps_schema(inventory)}},
        }

    def generate(self, text: str, inventory: Sequence[InventoryItem],
                 feedback: Sequence[ValidationIssue] = ()) -> list[Step]:
        body = json.dumps(self.request_body(text, inventory, feedback)).encode()
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        req = urllib.request.Request(self.url, data=body, headers=headers, method="POST")
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                raw = resp.read(MAX_REPLY_BYTES + 1)
        except urllib.error.HTTPError as exc:
            detail = exc.read(500).decode("utf-8", "replace").strip()
            raise GenerationError("unavailable", f"{self.url} answered HTTP {exc.code}: {detail or exc.reason}"
                                  ) from None
        except TimeoutError:
            raise GenerationError("timeout", f"{self.url} did not answer within {self.timeout_s:g} s") from None
        except urllib.error.URLError as exc:
            if isinstance(exc.reason, TimeoutError):
                raise GenerationError("timeout", f"{self.url} did not answer within {self.timeout_s:g} s") from None
            raise GenerationError("unavailable", f"cannot reach {self.url}: {exc.reason}") from None
        if len(raw) > MAX_REPLY_BYTES:
            raise GenerationError("validation", f"{self.url} sent more than {MAX_REPLY_BYTES} bytes")
        return decode_steps(_content(raw, self.url))


def _content(raw: bytes, url: str) -> str:
    """``choices[0].message.content`` of a chat completion. Raises GenerationError naming what is missing."""
    try:
        doc = json.loads(raw)
    except ValueError:
        raise GenerationError("validation", f"{url} did not answer JSON: {raw[:80]!r}") from None
    try:
        content = doc["choices"][0]["message"]["content"]
    except (KeyError, IndexError, TypeError):
        raise GenerationError("validation", f"{url} answered no choices[0].message.content: {raw[:120]!r}") from None
    if not isinstance(content, str):
        raise GenerationError("validation", f"{url}: choices[0].message.content is {type(content).__name__}, "
                              "not a string")
    return content
