"""Any OpenAI-compatible chat server: vLLM, SGLang, ``transformers serve``, hosted APIs.

Frames travel as base64 JPEG data URLs: one ``image_url`` part per ``ImagePart``, or, for a ``VideoPart``, one
``video_url`` part ``data:video/jpeg;base64,<f1>,<f2>,...`` (vLLM's form for a list of frames). A batch is sent as
concurrent requests (at most ``OpenAIConfig.concurrency`` in flight), which servers with continuous batching run as one
batch. Connection errors, timeouts, 429 and 5xx are retried with exponential backoff and jitter; other 4xx are not.

A 200 reply is read by this module, not by the SDK's models: a body that is not JSON, is cut off, is larger than
``MAX_BODY_BYTES``, is still arriving ``timeout_s`` after the request was sent, or lacks a text at
``choices[0].message.content`` is a malformed reply, retried like a 5xx and then one ``PlugnavError`` naming the
reason, so it costs the calling episode only. A 400 saying the prompt exceeds a limit the server was started with
(images or videos per prompt, the model's context) is a :class:`~plugnav.errors.ServerLimitError` naming the serve
flag that raises it: no episode can pass it, so it stops the run at its first call.

The API key is read from the environment variable named by ``OpenAIConfig.api_key_env`` each time a request is signed
(``"EMPTY"`` when unset, which local servers accept); it is never logged and never kept on this object.
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import logging
import os
import random
import re
import threading
import time
import urllib.parse
import weakref
from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from PIL import Image

from plugnav._optional import require
from plugnav.config import Config, OpenAIConfig, VLMConfig
from plugnav.core import Completion, GenerationSettings, ImagePart, Message, VideoPart
from plugnav.errors import ConfigError, PlugnavError, ServerLimitError

FEATURE = "the OpenAI-compatible VLM backend (vlm.backend = openai)"
SCHEMA_NAME = "nav_decision"  # the json_schema name sent with response_format
DUMMY_API_KEY = "EMPTY"  # what local servers (vLLM, transformers serve) accept when no key is set
STRUCTURED_REJECTED = (400, 422)  # statuses meaning "this server does not take the structured-output field"
RETRYABLE_STATUS = 429  # plus every 5xx
# Encoded frames remembered across calls: a step's current frame is the next step's previous one, so each frame
# is encoded once. Enough for the frames of a batch of 8 slots with a few frames each; ~20 kB of text per frame.
FRAME_CACHE_SIZE = 64
MAX_BODY_BYTES = 10 * 1024 * 1024  # a chat reply is a few kB; a larger body is a broken server or proxy, not read on

logger = logging.getLogger(__name__)


class OpenAIVisionLanguageModel:
    """``core.VisionLanguageModel`` that talks to one or more OpenAI-compatible ``/v1`` endpoints.

    Args:
        vlm: ``model`` (the server's name for it) and ``top_p`` are used.
        openai: everything: ``base_url`` (comma-separated for round-robin per request), ``api_key_env``,
            ``timeout_s``, ``max_retries``, ``retry_backoff_s``, ``concurrency``, ``jpeg_quality`` and
            ``structured_output_style``.

    Raises:
        ConfigError: ``openai.base_url`` names no URL.

    Attributes:
        structured_output_degraded: True once a server rejected the structured-output field and requests went on
            without it (warned once through ``logging``).
    """

    prefers_visual_input = "images"  # every OpenAI-compatible server takes image_url; video_url is vLLM's

    @classmethod
    def from_config(cls, config: Config) -> OpenAIVisionLanguageModel:
        return cls(config.vlm, config.openai)

    def __init__(self, vlm: VLMConfig, openai: OpenAIConfig) -> None:
        sdk = require("openai", feature=FEATURE)
        self._sdk = sdk
        self.vlm = vlm
        self.openai = openai
        self.base_urls = tuple(url.strip().rstrip("/") for url in openai.base_url.split(",") if url.strip())
        if not self.base_urls:
            raise ConfigError("openai.base_url: expected one URL or a comma-separated list; got an empty value")
        for url in self.base_urls:
            parts = urllib.parse.urlsplit(url)
            if parts.scheme not in ("http", "https") or not parts.hostname:
                raise ConfigError(
                    f"openai.base_url: {url!r} is not an http(s) URL; expected e.g. http://127.0.0.1:8000/v1"
                )
        env = openai.api_key_env
        self._clients = [
            sdk.OpenAI(
                base_url=url,
                api_key=lambda: os.environ.get(env) or DUMMY_API_KEY,
                timeout=openai.timeout_s,
                max_retries=0,  # retries are ours: backoff with jitter, and a clear error naming the URL
            )
            for url in self.base_urls
        ]
        self._next_client = itertools.count()
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=openai.concurrency, thread_name_prefix="plugnav-vlm")
        self.structured_output_degraded = False
        self._frames = FrameEncoder(openai.jpeg_quality)

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        """One request per conversation, run concurrently; completions come back in batch order."""
        payloads = self.encode_batch(batch)
        params: dict[str, Any] = {"max_tokens": settings.max_new_tokens, "temperature": settings.temperature}
        if settings.temperature > 0.0:
            params["top_p"] = self.vlm.top_p
            if settings.seed is not None:
                params["seed"] = settings.seed
        schema = dict(settings.json_schema) if settings.json_schema is not None else None
        futures = [self._pool.submit(self._complete, messages, params, schema) for messages in payloads]
        return [future.result() for future in futures]

    def encode_batch(self, batch: Sequence[Sequence[Message]]) -> list[list[dict[str, Any]]]:
        """The chat ``messages`` payload of each conversation, frames as JPEG data URLs (each frame encoded once)."""
        return [[message_payload(m, self._frames) for m in conversation] for conversation in batch]

    def close(self) -> None:
        """Stop the request threads and close the HTTP connections."""
        self._pool.shutdown(wait=True)
        for client in self._clients:
            client.close()

    # --- one request ------------------------------------------------------------------------------------

    def _complete(self, messages: list[dict], params: dict[str, Any], json_schema: dict | None) -> Completion:
        start = time.perf_counter()
        with self._lock:
            index = next(self._next_client) % len(self._clients)
        structured = self._structured_params(json_schema)
        if structured:
            try:
                reply = self._with_retries(index, {**params, **structured}, messages)
            except self._sdk.APIStatusError as exc:
                if exc.status_code not in STRUCTURED_REJECTED or server_limit(exc.status_code, _error_detail(exc)):
                    raise self._status_error(index, exc) from None
                reply = self._with_retries_or_raise(index, params, messages)
                self._degrade(index, exc.status_code)
        else:
            reply = self._with_retries_or_raise(index, params, messages)
        return Completion(
            text=reply.text,
            latency_s=time.perf_counter() - start,
            prompt_tokens=reply.prompt_tokens,
            completion_tokens=reply.completion_tokens,
        )

    def _with_retries_or_raise(self, index: int, params: dict[str, Any], messages: list[dict]) -> ChatReply:
        try:
            return self._with_retries(index, params, messages)
        except self._sdk.APIStatusError as exc:
            raise self._status_error(index, exc) from None

    def _with_retries(self, index: int, params: dict[str, Any], messages: list[dict]) -> ChatReply:
        """The reply; raises ``APIStatusError`` for a non-retryable status, ``PlugnavError`` after the last try."""
        sdk = self._sdk
        tries = 1 + self.openai.max_retries
        reason = ""
        for attempt in range(tries):
            if attempt:
                wait = self.openai.retry_backoff_s * 2 ** (attempt - 1)
                time.sleep(wait + random.uniform(0.0, wait))
            try:
                return self._request(index, params, messages)
            except MalformedReply as exc:
                reason = f"malformed reply: {exc}"
            except sdk.APITimeoutError:
                reason = f"timed out after {self.openai.timeout_s:g} s"
            except sdk.APIConnectionError as exc:
                reason = f"connection failed ({_root_cause(exc)})"
            except sdk.APIStatusError as exc:
                if exc.status_code != RETRYABLE_STATUS and exc.status_code < 500:
                    raise
                reason = f"HTTP {exc.status_code}: {_error_detail(exc)}"
        raise PlugnavError(
            f"openai.base_url {self.base_urls[index]}: chat request failed after {tries} tries; last: {reason}"
        )

    def _request(self, index: int, params: dict[str, Any], messages: list[dict]) -> ChatReply:
        """One request; the body is read here, at most ``MAX_BODY_BYTES`` and within ``timeout_s`` in all."""
        deadline = time.monotonic() + self.openai.timeout_s
        completions = self._clients[index].chat.completions
        with completions.with_streaming_response.create(model=self.vlm.model, messages=messages, **params) as response:
            request = response.http_response.request
            chunks = response.iter_bytes()  # each chunk as it arrives (a chunk size would wait to fill it)
            body = bytearray()
            while True:
                try:
                    chunk = next(chunks, None)
                except Exception as exc:  # the SDK's HTTP library's own error types (httpx, httpx2) while reading
                    if isinstance(exc, TimeoutError) or "Timeout" in type(exc).__name__:
                        raise self._sdk.APITimeoutError(request=request) from exc
                    raise MalformedReply(f"the body was cut off ({_root_cause(exc)})") from exc
                if chunk is None:
                    break
                body += chunk
                if len(body) > MAX_BODY_BYTES:
                    raise MalformedReply(f"the body is larger than {MAX_BODY_BYTES // 2**20} MB")
                if time.monotonic() > deadline:
                    raise self._sdk.APITimeoutError(request=request)
        return parse_chat_body(bytes(body))

    def _status_error(self, index: int, exc: Any) -> PlugnavError:
        limit = server_limit(exc.status_code, _error_detail(exc, limit=400))
        if limit is not None:
            return ServerLimitError(
                f"openai.base_url {self.base_urls[index]}: the server refused a prompt over its {limit.what} "
                f"({_error_detail(exc)}); start it with a larger {limit.flag} (plugnav vlm serve-args prints the "
                "flags this configuration needs) or send less per call"
            )
        return PlugnavError(
            f"openai.base_url {self.base_urls[index]}: the server refused the chat request with HTTP "
            f"{exc.status_code}: {_error_detail(exc)} (model {self.vlm.model!r})"
        )

    def _structured_params(self, json_schema: dict | None) -> dict[str, Any]:
        style = self.openai.structured_output_style
        if json_schema is None or style == "none" or self.structured_output_degraded:
            return {}
        if style == "vllm":
            return {"extra_body": {"structured_outputs": {"json": json_schema}}}
        return {
            "response_format": {
                "type": "json_schema",
                "json_schema": {"name": SCHEMA_NAME, "schema": json_schema, "strict": True},
            }
        }

    def _degrade(self, index: int, status: int) -> None:
        with self._lock:
            if self.structured_output_degraded:
                return
            self.structured_output_degraded = True
        logger.warning(
            "%s rejected structured output (%s, HTTP %d); sending requests without it from now on, "
            "so replies are not constrained to the schema",
            self.base_urls[index],
            self.openai.structured_output_style,
            status,
        )


class MalformedReply(Exception):
    """A 200 reply that carries no usable completion; the message says what is wrong with it."""


@dataclass(frozen=True)
class ChatReply:
    """What one chat completion body gives: the text and the server's token counts (None where absent)."""

    text: str
    prompt_tokens: int | None
    completion_tokens: int | None


def parse_chat_body(body: bytes) -> ChatReply:
    """The first choice's text and the usage counts of a chat completion body.

    Raises:
        MalformedReply: the body is not JSON, or has no string at ``choices[0].message.content`` (a list of text
            parts is joined). Usage counts that are not non-negative integers are read as unknown.
    """
    try:
        data = json.loads(body)
    except (ValueError, RecursionError):  # UnicodeDecodeError is a ValueError
        head = " ".join(body[:60].decode("utf-8", "replace").split())
        raise MalformedReply(f"the body is not JSON ({len(body)} bytes: {head!r})") from None
    if not isinstance(data, dict):
        raise MalformedReply(f"the body is a JSON {_json_type(data)}, not an object")
    choices = data.get("choices")
    if not isinstance(choices, list) or not choices:
        raise MalformedReply("no choices" if choices in (None, []) else f"choices is a JSON {_json_type(choices)}")
    choice = choices[0]
    message = choice.get("message") if isinstance(choice, dict) else None
    if not isinstance(message, dict):
        what = "null or absent" if message is None else f"a JSON {_json_type(message)}"
        raise MalformedReply(f"choices[0].message is {what}")
    content = message.get("content")
    if isinstance(content, list) and all(isinstance(p, dict) and isinstance(p.get("text"), str) for p in content):
        content = "".join(p["text"] for p in content)
    if not isinstance(content, str):
        what = "null or absent" if content is None else f"a JSON {_json_type(content)}"
        raise MalformedReply(f"choices[0].message.content is {what}")
    usage = data.get("usage")
    usage = usage if isinstance(usage, dict) else {}
    return ChatReply(content, _count(usage.get("prompt_tokens")), _count(usage.get("completion_tokens")))


def _count(value: object) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else None


def _json_type(value: object) -> str:
    names = {dict: "object", list: "array", str: "string", bool: "boolean", int: "number", float: "number"}
    return "null" if value is None else names.get(type(value), type(value).__name__)


@dataclass(frozen=True)
class ServerLimit:
    """A limit a server was started with, read from its refusal, and the ``vllm serve`` flag that raises it."""

    what: str  # "images per prompt", "videos per prompt", "context length"
    flag: str  # "--limit-mm-per-prompt", "--max-model-len"


# vLLM's wordings: "At most 2 image(s) may be provided in one prompt." and "This model's maximum context length is
# 4096 tokens. However, you requested ..." / "The decoder prompt (length 5000) is longer than the maximum model
# length of 4096." / "... longer than the maximum model length ...".
_LIMIT_PATTERNS = (
    (re.compile(r"at most \d+ (image|video|audio)\(s\) may be provided", re.IGNORECASE), "--limit-mm-per-prompt"),
    (
        re.compile(r"maximum context length|maximum model length|prompt is too long|too many tokens", re.IGNORECASE),
        "--max-model-len",
    ),
)


def server_limit(status: int, detail: str) -> ServerLimit | None:
    """The server limit a refusal (HTTP ``status``, message ``detail``) names, or None for any other refusal."""
    if status != 400:
        return None
    for pattern, flag in _LIMIT_PATTERNS:
        found = pattern.search(detail)
        if found is not None:
            if flag == "--max-model-len":
                return ServerLimit("context length", flag)
            return ServerLimit(f"{found.group(1).lower()}s per prompt", flag)
    return None


class FrameEncoder:
    """Base64 JPEG text of frames, remembered for the last ``capacity`` distinct frame arrays.

    Frames are keyed by array identity, checked through a weak reference, so a recycled ``id`` never
    returns another frame's text; frames are treated as immutable once observed (the agent keeps them).
    """

    def __init__(self, quality: int, capacity: int = FRAME_CACHE_SIZE) -> None:
        self.quality = quality
        self.capacity = capacity
        self._cache: OrderedDict[int, tuple[weakref.ref, str]] = OrderedDict()

    def base64(self, frame: np.ndarray) -> str:
        key = id(frame)
        hit = self._cache.get(key)
        if hit is not None and hit[0]() is frame:
            self._cache.move_to_end(key)
            return hit[1]
        text = encode_jpeg_base64(frame, self.quality)
        try:
            self._cache[key] = (weakref.ref(frame), text)
        except TypeError:  # an object without weak references: encode it each time
            return text
        self._cache.move_to_end(key)
        while len(self._cache) > self.capacity:
            self._cache.popitem(last=False)
        return text


def message_payload(message: Message, frames: FrameEncoder) -> dict[str, Any]:
    """One chat message as the OpenAI API takes it: plain text, or parts with ``image_url``/``video_url``."""
    if all(isinstance(part, str) for part in message.content):
        # Plain string content: every server takes it, some reject part lists in system messages.
        return {"role": message.role, "content": "".join(message.content)}  # type: ignore[arg-type]
    parts: list[dict[str, Any]] = []
    for part in message.content:
        if isinstance(part, str):
            parts.append({"type": "text", "text": part})
        elif isinstance(part, ImagePart):
            url = "data:image/jpeg;base64," + frames.base64(part.image)
            parts.append({"type": "image_url", "image_url": {"url": url}})
        elif isinstance(part, VideoPart):
            data = ",".join(frames.base64(frame) for frame in part.frames)
            parts.append({"type": "video_url", "video_url": {"url": "data:video/jpeg;base64," + data}})
        else:
            raise TypeError(f"message content part must be str, ImagePart or VideoPart; got {type(part).__name__}")
    return {"role": message.role, "content": parts}


def encode_jpeg_base64(frame: np.ndarray, quality: int) -> str:
    """Base64 text of ``frame`` ((H, W, 3) uint8) as a JPEG of the given quality (1-95)."""
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(frame)).save(buffer, format="JPEG", quality=quality)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _error_detail(exc: Any, limit: int = 200) -> str:
    """The server's error message on one line, shortened."""
    body = getattr(exc, "body", None)
    detail = (body.get("message") or body.get("detail")) if isinstance(body, dict) else None
    text = " ".join(str(detail or exc.message or "").split())
    return text[:limit] or "no message"


def _root_cause(exc: BaseException) -> str:
    while exc.__cause__ is not None:
        exc = exc.__cause__
    return " ".join(str(exc).split())[:200] or type(exc).__name__
