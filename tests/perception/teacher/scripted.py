"""Test doubles for the teacher: a scripted chat-completions server and segmenter.

``ScriptedVlmServer`` is a real HTTP server on a free loopback port that speaks the
OpenAI chat-completions protocol and answers from a queue of scripted replies (text,
HTTP status, delay, usage), recording every request. ``ScriptedSegmenter`` maps
keywords to fixed masks on the synthetic scene drawn by :func:`scene_image`.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coglance.perception.teacher.contract import (
    KeywordAnswer,
    ReviewAnswer,
    SinglePassAnswer,
    format_keyword_answer,
    format_review_answer,
    format_single_pass_answer,
)
from coglance.perception.teacher.segmenter import Candidate

__all__ = [
    "SCENE_HW",
    "Reply",
    "ScriptedSegmenter",
    "ScriptedVlmServer",
    "initial",
    "make_segmenter",
    "review",
    "scene_image",
    "scene_masks",
    "single",
]

# ---------------------------------------------------------------------------------
# the synthetic scene: a canopy, a wall, a shadow and a patch of tall grass

SCENE_HW = (120, 160)
_BOXES = {  # name: (x0, y0, x1, y1)
    "canopy": (10, 10, 60, 50),
    "wall": (80, 20, 150, 35),
    "shadow": (90, 70, 130, 100),
    "grass": (15, 70, 60, 110),
}


def scene_masks() -> dict[str, np.ndarray]:
    """Ground-truth masks of the scene objects, plus a misaligned wall mask."""
    h, w = SCENE_HW
    out = {}
    for name, (x0, y0, x1, y1) in _BOXES.items():
        m = np.zeros((h, w), bool)
        m[y0:y1, x0:x1] = True
        out[name] = m
    bad = np.zeros((h, w), bool)
    bad[40:60, 70:140] = True  # drifted below the wall, onto open ground
    out["wall_misaligned"] = bad
    return out


def scene_image(seed: int = 0) -> np.ndarray:
    """A 160×120 BGR frame with the scene's objects painted in."""
    rng = np.random.default_rng(seed)
    h, w = SCENE_HW
    img = np.full((h, w, 3), (90, 140, 120), np.uint8)
    img = np.clip(img + rng.integers(-10, 10, img.shape), 0, 255).astype(np.uint8)
    colours = {
        "canopy": (40, 120, 30),
        "wall": (170, 170, 170),
        "shadow": (40, 50, 45),
        "grass": (60, 170, 90),
    }
    for name, (x0, y0, x1, y1) in _BOXES.items():
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colours[name], -1)
    return img


# ---------------------------------------------------------------------------------
# segmenter double


@dataclass
class ScriptedSegmenter:
    """Keyword → fixed candidates; records the keywords of every call."""

    table: dict[str, list[tuple[str, float]]]
    name: str = "scripted"
    calls: list[tuple[str, ...]] = field(default_factory=list)

    def segment(self, image_bgr: np.ndarray, keywords: Sequence[str]) -> list[Candidate]:
        assert image_bgr.shape[:2] == SCENE_HW
        self.calls.append(tuple(keywords))
        masks = scene_masks()
        return [
            Candidate(mask=masks[obj].copy(), score=score, keyword=kw)
            for kw in keywords
            for obj, score in self.table.get(kw, [])
        ]


DEFAULT_TABLE = {
    "tree canopy": [("canopy", 0.9)],
    "concrete wall": [("wall_misaligned", 0.6)],
    "brick wall": [("wall", 0.8)],
    "dark patch": [("shadow", 0.5)],
    "tall grass": [("grass", 0.7)],
}


def make_segmenter(*, weights_dir: Path | None, device: str) -> ScriptedSegmenter:
    """Factory for ``--segmenter tests.perception.teacher.scripted:make_segmenter``."""
    return ScriptedSegmenter(dict(DEFAULT_TABLE))


# ---------------------------------------------------------------------------------
# answers


def initial(*keywords: str) -> str:
    return format_keyword_answer(
        KeywordAnswer(keywords=keywords, explanations=tuple(f"{k} hides space" for k in keywords))
    )


def single(*pairs: tuple[str, str]) -> str:
    from coglance.labels import PlatformLabel

    return format_single_pass_answer(
        SinglePassAnswer(
            keywords=tuple(k for k, _ in pairs),
            explanations=tuple(f"{k} hides space" for k, _ in pairs),
            platforms=tuple(PlatformLabel(lab) for _, lab in pairs),
        )
    )


def review(
    verdicts: Sequence[str],
    kept_labels: Sequence[str] = (),
    updated: Sequence[str] = (),
    new: Sequence[str] = (),
) -> str:
    """A well-formed review answer: ``verdicts[i]`` for mask i, labels for the kept ones."""
    from coglance.labels import PlatformLabel

    letters = "abcdefghijklmnopqrstuvwxyz"
    keep = tuple(letters[i] for i, v in enumerate(verdicts) if v == "keep")
    assert len(keep) == len(kept_labels)
    return format_review_answer(
        ReviewAnswer(
            reviews=tuple(f"{v} - because of mask {letters[i]}" for i, v in enumerate(verdicts)),
            keep=keep,
            platforms=tuple(PlatformLabel(lab) for lab in kept_labels),
            updated_keywords=tuple(updated),
            new_keywords=tuple(new),
        )
    )


# ---------------------------------------------------------------------------------
# scripted chat-completions server


@dataclass
class Reply:
    """One scripted answer: text (or an error status), a delay, and the usage to report."""

    text: str = ""
    status: int = 200
    delay_s: float = 0.0
    usage: bool = True
    retry_after: str | None = None
    raw_body: str | None = None


@dataclass
class Request:
    path: str
    headers: dict[str, str]
    body: dict[str, Any]


class ScriptedVlmServer:
    """A chat-completions server on ``127.0.0.1:<free port>`` answering from a queue.

    Token usage reported per answer: ``prompt_tokens`` = 100 per message + 1 per 4
    characters of text in the request; ``completion_tokens`` = 1 per 4 characters of
    the answer (at least 1). ``reported`` collects what was reported, per request.
    """

    def __init__(self, replies: Sequence[Reply | str] = ()) -> None:
        self.replies: list[Reply] = [r if isinstance(r, Reply) else Reply(r) for r in replies]
        self.requests: list[Request] = []
        self.reported: list[tuple[int, int]] = []
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:  # quiet
                pass

            def do_POST(self) -> None:
                n = int(self.headers.get("Content-Length", "0"))
                body = json.loads(self.rfile.read(n) or b"{}")
                with server._lock:
                    server.requests.append(
                        Request(path=self.path, headers=dict(self.headers), body=body)
                    )
                    reply = server.replies.pop(0) if server.replies else Reply(status=599)
                if reply.delay_s:
                    time.sleep(reply.delay_s)
                if self.path != "/v1/chat/completions":
                    self._send(404, {"error": {"message": f"no route {self.path}"}})
                    return
                if reply.status != 200:
                    headers = {"Retry-After": reply.retry_after} if reply.retry_after else {}
                    self._send(reply.status, {"error": {"message": "scripted failure"}}, headers)
                    return
                if reply.raw_body is not None:
                    self._send_raw(200, reply.raw_body.encode())
                    return
                p = 100 * len(body["messages"]) + _text_len(body["messages"]) // 4
                c = max(1, len(reply.text) // 4)
                out: dict[str, Any] = {
                    "id": "chatcmpl-scripted",
                    "object": "chat.completion",
                    "model": body.get("model"),
                    "choices": [
                        {
                            "index": 0,
                            "message": {"role": "assistant", "content": reply.text},
                            "finish_reason": "stop",
                        }
                    ],
                }
                if reply.usage:
                    out["usage"] = {
                        "prompt_tokens": p,
                        "completion_tokens": c,
                        "total_tokens": p + c,
                    }
                    with server._lock:
                        server.reported.append((p, c))
                self._send(200, out)

            def _send(self, status: int, data: Any, headers: dict[str, str] | None = None) -> None:
                self._send_raw(status, json.dumps(data).encode(), headers)

            def _send_raw(
                self, status: int, raw: bytes, headers: dict[str, str] | None = None
            ) -> None:
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(raw)))
                    for k, v in (headers or {}).items():
                        self.send_header(k, v)
                    self.end_headers()
                    self.wfile.write(raw)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    @property
    def base_url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    def __enter__(self) -> ScriptedVlmServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)


def _text_len(messages: Sequence[dict[str, Any]]) -> int:
    n = 0
    for m in messages:
        c = m["content"]
        if isinstance(c, str):
            n += len(c)
        else:
            n += sum(len(p.get("text", "")) for p in c if p.get("type") == "text")
    return n
