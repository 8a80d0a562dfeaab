"""A client for OpenAI-compatible chat-completions endpoints, with images.

Talks the ``POST {endpoint}/chat/completions`` protocol that OpenAI, Azure-style
gateways, vLLM, llama.cpp's server, Ollama and LiteLLM all speak: a ``model`` name and
``messages`` whose ``content`` is a list of ``{"type": "text"}`` and
``{"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,…"}}`` parts.
The answer's text is ``choices[0].message.content``; token counts come from
``usage`` (``None`` when the server does not report them, never a guess).

Endpoint, model and key come from configuration (:meth:`VlmConfig.from_env` reads
``COGLANCE_VLM_ENDPOINT``, ``COGLANCE_VLM_MODEL`` and the key from the variable named by
``api_key_env``, ``COGLANCE_VLM_API_KEY`` by default); nothing is built in. The key is
sent as ``Authorization: Bearer …`` and never logged or written to provenance.

Failures: timeouts, connection errors, 408/409/425/429 and 5xx are retried with
exponential backoff and jitter (``Retry-After`` honoured, capped), then raise
:class:`~perception.teacher.errors.VlmTimeout` or
:class:`~perception.teacher.errors.VlmRequestError`. Other 4xx are not retried:
:class:`~perception.teacher.errors.VlmRejected` with the server's own message.
The transport, the sleep function, the clock and the jitter's random generator are
parameters, so tests can run against a real loopback server without waiting.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import os
import random
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import httpx
import numpy as np

from coglance.perception.teacher.errors import (
    TeacherError,
    VlmRejected,
    VlmRequestError,
    VlmTimeout,
)

__all__ = [
    "ENV_API_KEY",
    "ENV_ENDPOINT",
    "ENV_MODEL",
    "ChatClient",
    "ChatReply",
    "EncodedImage",
    "VlmConfig",
    "chat_completions_url",
    "encode_image",
    "image_message",
]

log = logging.getLogger("coglance.teacher.vlm")

ENV_ENDPOINT = "COGLANCE_VLM_ENDPOINT"
ENV_MODEL = "COGLANCE_VLM_MODEL"
ENV_API_KEY = "COGLANCE_VLM_API_KEY"

_RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})


@dataclass(frozen=True, kw_only=True)
class VlmConfig:
    """Where and how to ask the VLM.

    Parameters
    ----------
    endpoint
        Base URL of the API (``https://api.openai.com/v1``, ``http://127.0.0.1:8000/v1``);
        ``/chat/completions`` is appended unless already there.
    model
        Model name as the endpoint knows it.
    api_key
        Bearer token, or ``None`` for servers without authentication.
    timeout_s
        Per-request limit (connect, read, write), seconds.
    max_retries
        Retries after the first attempt for retryable failures.
    backoff_initial_s, backoff_max_s
        Backoff before retry ``k`` is ``min(max, initial · 2^(k-1))`` scaled by a
        jitter factor in [0.5, 1).
    temperature, max_completion_tokens
        Sent only when set (several current models reject non-default values).

    How images are encoded is the loop's business
    (:class:`~perception.teacher.loop.LoopSettings`).
    """

    endpoint: str
    model: str
    api_key: str | None = field(default=None, repr=False)
    timeout_s: float = 120.0
    max_retries: int = 3
    backoff_initial_s: float = 1.0
    backoff_max_s: float = 30.0
    temperature: float | None = None
    max_completion_tokens: int | None = None

    def __post_init__(self) -> None:
        chat_completions_url(self.endpoint)  # validates
        if not self.model.strip():
            raise TeacherError("VLM model name is empty; give the model the endpoint serves")
        if not self.timeout_s > 0:
            raise TeacherError(f"VLM timeout must be > 0 s, got {self.timeout_s}")
        if self.max_retries < 0:
            raise TeacherError(f"VLM max_retries must be >= 0, got {self.max_retries}")
        if self.backoff_initial_s < 0 or self.backoff_max_s < self.backoff_initial_s:
            raise TeacherError("VLM backoff must satisfy 0 <= initial <= max")
        if self.max_completion_tokens is not None and self.max_completion_tokens < 1:
            raise TeacherError(
                f"max_completion_tokens must be >= 1, got {self.max_completion_tokens}"
            )

    @classmethod
    def from_env(
        cls,
        env: Mapping[str, str] | None = None,
        *,
        endpoint: str | None = None,
        model: str | None = None,
        api_key_env: str = ENV_API_KEY,
        **options: Any,
    ) -> VlmConfig:
        """Build a config from explicit values, falling back to environment variables.

        Raises
        ------
        TeacherError
            When no endpoint or model is given either way.
        """
        env = os.environ if env is None else env
        endpoint = endpoint or env.get(ENV_ENDPOINT)
        model = model or env.get(ENV_MODEL)
        if not endpoint:
            raise TeacherError(
                f"no VLM endpoint: pass --endpoint URL or set ${ENV_ENDPOINT} "
                "(e.g. https://api.openai.com/v1)"
            )
        if not model:
            raise TeacherError(f"no VLM model: pass --model NAME or set ${ENV_MODEL}")
        key = env.get(api_key_env) or None
        if key is None:
            log.warning("$%s is not set: requests go out without an API key", api_key_env)
        return cls(endpoint=endpoint, model=model, api_key=key, **options)


def chat_completions_url(endpoint: str) -> str:
    """``endpoint`` + ``/chat/completions`` (unless it already ends so), validated."""
    url = endpoint.strip().rstrip("/")
    if not url.startswith(("http://", "https://")):
        raise TeacherError(
            f"VLM endpoint {endpoint!r} is not an http(s) URL; give the API base URL, "
            "e.g. https://api.openai.com/v1"
        )
    return url if url.endswith("/chat/completions") else url + "/chat/completions"


# ---------------------------------------------------------------------------------
# images


@dataclass(frozen=True, kw_only=True)
class EncodedImage:
    """An image as a data URL, with what provenance records about it instead of bytes."""

    data_url: str = field(repr=False)
    sha256: str
    width_px: int
    height_px: int
    mime: str

    def describe(self) -> dict[str, Any]:
        return {
            "type": "image",
            "mime": self.mime,
            "width_px": self.width_px,
            "height_px": self.height_px,
            "sha256": self.sha256,
        }


def encode_image(
    image_bgr: np.ndarray,
    *,
    fmt: str = "jpeg",
    jpeg_quality: int = 90,
    max_side_px: int | None = None,
) -> EncodedImage:
    """Encode an ``H×W×3`` uint8 BGR image (OpenCV order) as a base64 data URL."""
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
        raise TeacherError(
            f"expected an H×W×3 uint8 image, got shape {image_bgr.shape} {image_bgr.dtype}"
        )
    img = image_bgr
    h, w = img.shape[:2]
    if max_side_px is not None and max(h, w) > max_side_px:
        s = max_side_px / max(h, w)
        img = cv2.resize(
            img, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA
        )
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        mime = "image/jpeg"
    else:
        ok, buf = cv2.imencode(".png", img)
        mime = "image/png"
    if not ok:
        raise TeacherError(f"OpenCV could not encode a {w}×{h} image as {fmt}")
    raw = buf.tobytes()
    return EncodedImage(
        data_url=f"data:{mime};base64,{base64.b64encode(raw).decode('ascii')}",
        sha256=hashlib.sha256(raw).hexdigest(),
        width_px=int(img.shape[1]),
        height_px=int(img.shape[0]),
        mime=mime,
    )


def image_message(text: str, image: EncodedImage | None, *, detail: str | None = None) -> dict:
    """A user message with a text part and (optionally) one image part."""
    content: list[dict[str, Any]] = [{"type": "text", "text": text}]
    if image is not None:
        part: dict[str, Any] = {"url": image.data_url}
        if detail is not None:
            part["detail"] = detail
        content.append({"type": "image_url", "image_url": part})
    return {"role": "user", "content": content}


# ---------------------------------------------------------------------------------
# client


@dataclass(frozen=True, kw_only=True)
class ChatReply:
    """One completed chat request.

    ``latency_s`` covers every attempt and backoff wait; token counts are the server's
    ``usage`` figures, ``None`` when it reported none.
    """

    text: str
    prompt_tokens: int | None
    completion_tokens: int | None
    total_tokens: int | None
    latency_s: float
    attempts: int
    finish_reason: str | None
    model: str | None


class _Retryable(Exception):
    def __init__(self, message: str, *, status: int | None, timeout: bool, wait_s: float | None):
        super().__init__(message)
        self.status = status
        self.timeout = timeout
        self.wait_s = wait_s


class ChatClient:
    """Sends chat-completions requests for one :class:`VlmConfig`.

    Parameters
    ----------
    config
        Endpoint, model, key, limits.
    transport
        An ``httpx`` transport (tests may pass ``httpx.MockTransport``); default: the
        network.
    sleep, clock
        ``time.sleep`` and ``time.monotonic`` unless given.
    rng
        Random generator for the backoff jitter (seeded for reproducibility).
    """

    def __init__(
        self,
        config: VlmConfig,
        *,
        transport: httpx.BaseTransport | None = None,
        sleep: Callable[[float], None] = time.sleep,
        clock: Callable[[], float] = time.monotonic,
        rng: random.Random | None = None,
    ) -> None:
        self.config = config
        self.url = chat_completions_url(config.endpoint)
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if config.api_key:
            headers["Authorization"] = f"Bearer {config.api_key}"
        self._http = httpx.Client(
            headers=headers, timeout=httpx.Timeout(config.timeout_s), transport=transport
        )
        self._sleep = sleep
        self._clock = clock
        self._rng = rng if rng is not None else random.Random(0)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> ChatClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def payload(self, messages: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
        """The JSON body sent for ``messages``."""
        body: dict[str, Any] = {"model": self.config.model, "messages": list(messages)}
        if self.config.temperature is not None:
            body["temperature"] = self.config.temperature
        if self.config.max_completion_tokens is not None:
            body["max_completion_tokens"] = self.config.max_completion_tokens
        return body

    def complete(self, messages: Sequence[Mapping[str, Any]]) -> ChatReply:
        """Send ``messages`` and return the assistant's answer.

        Raises
        ------
        VlmTimeout
            Every attempt timed out.
        VlmRejected
            A non-retryable client error (bad key, unknown model, payload refused).
        VlmRequestError
            Retryable failures persisted through every retry.
        """
        body = self.payload(messages)
        start = self._clock()
        attempts = 1 + self.config.max_retries
        last: _Retryable | None = None
        for attempt in range(1, attempts + 1):
            try:
                reply = self._once(body)
            except _Retryable as exc:
                last = exc
                log.warning(
                    "VLM request to %s failed (attempt %d/%d): %s", self.url, attempt, attempts, exc
                )
                if attempt == attempts:
                    break
                self._sleep(self._backoff(attempt, exc.wait_s))
                continue
            except VlmRejected as exc:
                exc.attempts = attempt
                raise
            latency = self._clock() - start
            log.info(
                "VLM %s answered in %.2f s (%d attempt(s), tokens in/out %s/%s)",
                self.config.model,
                latency,
                attempt,
                reply["prompt_tokens"],
                reply["completion_tokens"],
            )
            return ChatReply(latency_s=latency, attempts=attempt, **reply)
        assert last is not None
        kind = VlmTimeout if last.timeout else VlmRequestError
        raise kind(
            f"VLM endpoint {self.url} failed {attempts} time(s); last: {last}",
            status=last.status,
            attempts=attempts,
        )

    def _backoff(self, attempt: int, wait_s: float | None) -> float:
        c = self.config
        base = min(c.backoff_max_s, c.backoff_initial_s * 2 ** (attempt - 1))
        delay = base * (0.5 + 0.5 * self._rng.random())
        if wait_s is not None:
            delay = max(delay, min(wait_s, c.backoff_max_s))
        return delay

    def _once(self, body: Mapping[str, Any]) -> dict[str, Any]:
        try:
            resp = self._http.post(self.url, json=body)
        except httpx.TimeoutException as exc:
            raise _Retryable(
                f"no answer within {self.config.timeout_s:g} s ({type(exc).__name__})",
                status=None,
                timeout=True,
                wait_s=None,
            ) from exc
        except httpx.TransportError as exc:
            raise _Retryable(
                f"connection failed: {exc}", status=None, timeout=False, wait_s=None
            ) from exc
        if resp.status_code in _RETRY_STATUS:
            raise _Retryable(
                f"HTTP {resp.status_code}: {_server_message(resp)}",
                status=resp.status_code,
                timeout=False,
                wait_s=_retry_after(resp),
            )
        if resp.status_code >= 400:
            hint = ""
            if resp.status_code in (401, 403):
                hint = f"; check the API key (${ENV_API_KEY} or the variable given)"
            elif resp.status_code == 404:
                hint = "; check the endpoint URL and the model name"
            raise VlmRejected(
                f"VLM endpoint {self.url} refused the request: HTTP {resp.status_code}: "
                f"{_server_message(resp)}{hint}",
                status=resp.status_code,
            )
        try:
            data = resp.json()
            choice = data["choices"][0]
            message = choice["message"]
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            raise _Retryable(
                f"HTTP {resp.status_code} with a body that is not a chat completion: "
                f"{resp.text[:200]!r}",
                status=resp.status_code,
                timeout=False,
                wait_s=None,
            ) from exc
        usage = data.get("usage") if isinstance(data.get("usage"), dict) else {}
        return {
            "text": _content_text(message.get("content") if isinstance(message, dict) else None),
            "prompt_tokens": _int_or_none(usage.get("prompt_tokens")),
            "completion_tokens": _int_or_none(usage.get("completion_tokens")),
            "total_tokens": _int_or_none(usage.get("total_tokens")),
            "finish_reason": choice.get("finish_reason") if isinstance(choice, dict) else None,
            "model": data.get("model") if isinstance(data.get("model"), str) else None,
        }


def _content_text(content: Any) -> str:
    """``message.content`` as text: a string, or the text parts of a list (some servers)."""
    if content is None:
        return ""
    if isinstance(content, str):
        return content
    if isinstance(content, list):
        return "".join(
            str(p.get("text", "")) for p in content if isinstance(p, dict) and "text" in p
        )
    return str(content)


def _int_or_none(v: Any) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else None


def _server_message(resp: httpx.Response) -> str:
    try:
        data = resp.json()
    except (ValueError, json.JSONDecodeError):
        return resp.text[:200] or resp.reason_phrase
    if isinstance(data, dict):
        err = data.get("error")
        if isinstance(err, dict) and isinstance(err.get("message"), str):
            return err["message"][:300]
        if isinstance(err, str):
            return err[:300]
    return resp.text[:200]


def _retry_after(resp: httpx.Response) -> float | None:
    raw = resp.headers.get("retry-after")
    if raw is None:
        return None
    try:
        v = float(raw)
    except ValueError:
        return None  # an HTTP date: fall back to our own backoff
    return v if v >= 0 else None
