"""Labelling one frame: the single-pass baseline and the contextual self-review loop.

Self-review (paper §Perceptual Uncertainty Detection, Fig. 2 (1a–d))::

    turn 0   frame + initial prompt            → TEXT_PROMPT keywords
             segmenter(keywords)               → candidates a, b, c, …
    turn 1   lettered overlay + review prompt   → KEEP (+ labels), UPDATED/NEW_KEYWORDS
             segmenter(updated + new keywords) → fresh candidates, lettered anew
    turn 2…  overlay + follow-up prompt         → …   until no keywords are left, no
                                                      new mask appears, or max_turns

All turns are one conversation: each request carries every earlier message (images
included), so the VLM reviews its own keywords and verdicts in context. Kept masks
are accepted with the label given in that turn; masks already shown (kept or dropped)
are never shown again (candidates that duplicate them by IoU are discarded).

Single pass (the "no review" baseline): one request returns keywords *and* labels;
every mask the segmenter finds for a keyword gets that keyword's label.

A malformed answer (:class:`~perception.teacher.errors.AnswerFormatError`) is logged
and answered with one corrective re-ask in the same conversation; a second malformed
answer, or a VLM request that fails after its retries, fails the frame with
:class:`FrameLabelError`, which carries everything spent so far (for provenance and
cost accounting). A frame is never labelled from a guess.
"""

from __future__ import annotations

import enum
import functools
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

import numpy as np

from coglance.labels import PlatformLabel
from coglance.perception.teacher.contract import (
    MAX_MASKS,
    mask_letters,
    parse_keyword_answer,
    parse_review_answer,
    parse_single_pass_answer,
)
from coglance.perception.teacher.errors import AnswerFormatError, TeacherError, VlmRequestError
from coglance.perception.teacher.overlay import render_overlay
from coglance.perception.teacher.prompts import PlatformContext, PromptSet
from coglance.perception.teacher.segmenter import Candidate, OpenVocabSegmenter, deduplicate
from coglance.perception.teacher.vlm import ChatReply, EncodedImage, encode_image, image_message

__all__ = [
    "ChatCompleter",
    "FrameLabelError",
    "FrameTrace",
    "LoopSettings",
    "PseudoLabel",
    "SegmenterCall",
    "Stage",
    "VlmCall",
    "label_frame",
]

log = logging.getLogger("coglance.teacher")

T = TypeVar("T")


class ChatCompleter(Protocol):
    """What the loop needs from a VLM client (:class:`~perception.teacher.vlm.ChatClient`)."""

    def complete(self, messages: Sequence[dict[str, Any]]) -> ChatReply: ...


class Stage(enum.Enum):
    SINGLE_PASS = "single_pass"
    INITIAL = "initial"
    REVIEW = "review"


@dataclass(frozen=True, kw_only=True)
class LoopSettings:
    """Knobs of the labelling loop.

    Parameters
    ----------
    review
        Self-review (``True``) or the single-pass baseline.
    max_review_turns
        Most review turns per frame (the paper averages just over two).
    dedup_iou
        Candidates with IoU ≥ this against a shown or better candidate are dropped.
    min_mask_area_frac
        Candidates smaller than this fraction of the image are dropped.
    max_masks_per_turn
        At most this many candidates (best scores first) are lettered in one turn.
    image_format, jpeg_quality
        Encoding of frames and overlays sent to the VLM (``"jpeg"`` or ``"png"``).
    image_max_side_px
        Downsize images sent to the VLM to this longest side (masks stay full size).
    image_detail
        OpenAI's ``detail`` hint (``"low"``, ``"high"``, ``"auto"``), sent only when set.
    """

    review: bool = True
    max_review_turns: int = 3
    dedup_iou: float = 0.85
    min_mask_area_frac: float = 0.0005
    max_masks_per_turn: int = MAX_MASKS
    image_format: str = "jpeg"
    jpeg_quality: int = 90
    image_max_side_px: int | None = None
    image_detail: str | None = None

    def __post_init__(self) -> None:
        if self.max_review_turns < 1:
            raise ValueError(f"max_review_turns must be >= 1, got {self.max_review_turns}")
        if not 0 < self.dedup_iou <= 1:
            raise ValueError(f"dedup_iou must be in (0, 1], got {self.dedup_iou}")
        if not 0 <= self.min_mask_area_frac < 1:
            raise ValueError(f"min_mask_area_frac must be in [0, 1), got {self.min_mask_area_frac}")
        if not 1 <= self.max_masks_per_turn <= MAX_MASKS:
            raise ValueError(f"max_masks_per_turn must be in 1..{MAX_MASKS}")
        if self.image_format not in ("jpeg", "png"):
            raise ValueError(f"image_format must be 'jpeg' or 'png', not {self.image_format!r}")
        if self.image_detail not in (None, "low", "high", "auto"):
            raise ValueError(f"image_detail must be low, high or auto, not {self.image_detail!r}")
        if self.image_max_side_px is not None and self.image_max_side_px < 32:
            raise ValueError(f"image_max_side_px must be >= 32, got {self.image_max_side_px}")


@dataclass(frozen=True, kw_only=True)
class VlmCall:
    """One request to the VLM and what came of it."""

    stage: Stage
    turn: int
    corrective: bool
    prompt: str
    image: dict[str, Any] | None
    answer: str
    problem: str | None
    error: str | None
    prompt_tokens: int | None
    completion_tokens: int | None
    latency_s: float
    attempts: int
    finish_reason: str | None

    def as_dict(self) -> dict[str, Any]:
        return {
            "stage": self.stage.value,
            "turn": self.turn,
            "corrective": self.corrective,
            "prompt": self.prompt,
            "image": self.image,
            "answer": self.answer,
            "problem": self.problem,
            "error": self.error,
            "prompt_tokens": self.prompt_tokens,
            "completion_tokens": self.completion_tokens,
            "latency_s": round(self.latency_s, 4),
            "attempts": self.attempts,
            "finish_reason": self.finish_reason,
        }


@dataclass(frozen=True, kw_only=True)
class SegmenterCall:
    """One call of the open-vocabulary segmenter."""

    turn: int
    keywords: tuple[str, ...]
    n_candidates: int
    n_shown: int
    time_s: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "turn": self.turn,
            "keywords": list(self.keywords),
            "n_candidates": self.n_candidates,
            "n_shown": self.n_shown,
            "time_s": round(self.time_s, 4),
        }


@dataclass(frozen=True, kw_only=True, eq=False)
class PseudoLabel:
    """An accepted occlusion mask with its platform label."""

    mask: np.ndarray = field(repr=False)
    label: PlatformLabel
    keyword: str
    score: float
    turn: int
    reason: str


@dataclass(kw_only=True)
class FrameTrace:
    """Everything that happened while labelling one frame (mutable while it runs)."""

    mode: str
    labels: list[PseudoLabel] = field(default_factory=list)
    vlm_calls: list[VlmCall] = field(default_factory=list)
    segmenter_calls: list[SegmenterCall] = field(default_factory=list)
    review_turns: int = 0
    unreviewed_keywords: tuple[str, ...] = ()
    elapsed_s: float = 0.0

    @property
    def corrective_asks(self) -> int:
        return sum(c.corrective for c in self.vlm_calls)

    def tokens(self) -> dict[str, int | None]:
        """Summed token counts; a sum is ``None`` if any call lacked its count."""

        def total(xs: list[int | None]) -> int | None:
            return None if any(x is None for x in xs) else sum(x for x in xs if x is not None)

        p = total([c.prompt_tokens for c in self.vlm_calls])
        c = total([c.completion_tokens for c in self.vlm_calls])
        return {
            "prompt_tokens": p,
            "completion_tokens": c,
            "total_tokens": None if p is None or c is None else p + c,
        }

    def cost(self) -> dict[str, Any]:
        """Per-frame labelling cost: calls, tokens and time."""
        return {
            "vlm_calls": len(self.vlm_calls),
            "corrective_asks": self.corrective_asks,
            "review_turns": self.review_turns,
            "segmenter_calls": len(self.segmenter_calls),
            **self.tokens(),
            "vlm_time_s": round(sum(c.latency_s for c in self.vlm_calls), 4),
            "segmenter_time_s": round(sum(s.time_s for s in self.segmenter_calls), 4),
            "elapsed_s": round(self.elapsed_s, 4),
        }


class FrameLabelError(TeacherError):
    """A frame could not be labelled; ``trace`` holds the calls made before failing."""

    def __init__(self, message: str, *, trace: FrameTrace) -> None:
        super().__init__(message)
        self.trace = trace


class _Conversation:
    """One multi-turn chat about one frame, with the corrective re-ask built in."""

    def __init__(
        self,
        client: ChatCompleter,
        prompts: PromptSet,
        trace: FrameTrace,
        *,
        detail: str | None,
    ) -> None:
        self.client = client
        self.prompts = prompts
        self.trace = trace
        self.detail = detail
        self.messages: list[dict[str, Any]] = []

    def _record(
        self,
        prompt: str,
        image: EncodedImage | None,
        reply: ChatReply | None,
        *,
        stage: Stage,
        turn: int,
        corrective: bool,
        problem: str | None,
        error: str | None,
        attempts: int,
    ) -> None:
        self.trace.vlm_calls.append(
            VlmCall(
                stage=stage,
                turn=turn,
                corrective=corrective,
                prompt=prompt,
                image=None if image is None else image.describe(),
                answer="" if reply is None else reply.text,
                problem=problem,
                error=error,
                prompt_tokens=None if reply is None else reply.prompt_tokens,
                completion_tokens=None if reply is None else reply.completion_tokens,
                latency_s=0.0 if reply is None else reply.latency_s,
                attempts=attempts,
                finish_reason=None if reply is None else reply.finish_reason,
            )
        )

    def _send(
        self, text: str, image: EncodedImage | None, *, stage: Stage, turn: int, corrective: bool
    ) -> ChatReply:
        self.messages.append(image_message(text, image, detail=self.detail))
        try:
            reply = self.client.complete(self.messages)
        except VlmRequestError as exc:
            self._record(
                text,
                image,
                None,
                stage=stage,
                turn=turn,
                corrective=corrective,
                problem="request failed",
                error=str(exc),
                attempts=exc.attempts,
            )
            raise
        self.messages.append({"role": "assistant", "content": reply.text})
        return reply

    def ask(
        self,
        text: str,
        image: EncodedImage | None,
        *,
        stage: Stage,
        turn: int,
        parse: Callable[[str], T],
        variables: Sequence[str],
    ) -> T:
        """Ask, parse, and on a malformed answer re-ask once with the parser's message."""
        prompt, img, corrective = text, image, False
        while True:
            reply = self._send(prompt, img, stage=stage, turn=turn, corrective=corrective)
            problem = error = None
            try:
                result = parse(reply.text)
            except AnswerFormatError as exc:
                problem, error = exc.problem.value, str(exc)
                log.warning(
                    "malformed %s answer (turn %d%s): %s",
                    stage.value,
                    turn,
                    ", after correction" if corrective else "",
                    exc,
                )
            self._record(
                prompt,
                img,
                reply,
                stage=stage,
                turn=turn,
                corrective=corrective,
                problem=problem,
                error=error,
                attempts=reply.attempts,
            )
            if error is None:
                return result
            if corrective:
                raise FrameLabelError(
                    f"the VLM's {stage.value} answer (turn {turn}) was malformed twice; last: "
                    f"{error}",
                    trace=self.trace,
                )
            prompt = self.prompts.correction_prompt(error=error, variables=variables)
            img, corrective = None, True


def _unique(seq: Sequence[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(seq))


_KEYWORD_VARS = ("TEXT_PROMPT", "EXPLANATIONS")
_SINGLE_VARS = ("TEXT_PROMPT", "EXPLANATIONS", "REQUIRED_PLATFORM")
_REVIEW_VARS = ("REVIEW", "KEEP", "REQUIRED_PLATFORM", "UPDATED_KEYWORDS", "NEW_KEYWORDS")


def label_frame(
    image_bgr: np.ndarray,
    *,
    client: ChatCompleter,
    segmenter: OpenVocabSegmenter,
    prompts: PromptSet,
    context: PlatformContext,
    settings: LoopSettings | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> FrameTrace:
    """Pseudo-label one frame.

    Parameters
    ----------
    image_bgr
        ``H×W×3`` uint8 frame (OpenCV order).
    client
        The VLM (anything with ``complete(messages) -> ChatReply``).
    segmenter
        Keywords → candidate masks.
    prompts, context
        The prompt set and the platform facts it is filled with.
    settings
        Loop knobs; ``settings.review`` picks self-review or single pass.
    clock
        Monotonic seconds, for the time accounting.

    Returns
    -------
    FrameTrace
        The accepted pseudo-labels and the record of every call.

    Raises
    ------
    FrameLabelError
        Malformed twice in one turn, or a VLM request failed (``__cause__``); the
        exception's ``trace`` has the calls made so far.
    """
    settings = settings or LoopSettings()
    trace = FrameTrace(mode="review" if settings.review else "single_pass")
    t0 = clock()
    job = _FrameJob(
        image_bgr,
        conv=_Conversation(client, prompts, trace, detail=settings.image_detail),
        segmenter=segmenter,
        prompts=prompts,
        context=context,
        settings=settings,
        clock=clock,
    )
    try:
        if settings.review:
            job.review_loop()
        else:
            job.single_pass()
    except VlmRequestError as exc:
        trace.elapsed_s = clock() - t0
        raise FrameLabelError(f"VLM request failed: {exc}", trace=trace) from exc
    except FrameLabelError:
        trace.elapsed_s = clock() - t0
        raise
    trace.elapsed_s = clock() - t0
    return trace


class _FrameJob:
    """The two labelling procedures over one frame, sharing its conversation and trace."""

    def __init__(
        self,
        image: np.ndarray,
        *,
        conv: _Conversation,
        segmenter: OpenVocabSegmenter,
        prompts: PromptSet,
        context: PlatformContext,
        settings: LoopSettings,
        clock: Callable[[], float],
    ) -> None:
        self.image = image
        self.conv = conv
        self.trace = conv.trace
        self.segmenter = segmenter
        self.prompts = prompts
        self.context = context
        self.settings = settings
        self.clock = clock

    def encode(self, img: np.ndarray) -> EncodedImage:
        s = self.settings
        return encode_image(
            img, fmt=s.image_format, jpeg_quality=s.jpeg_quality, max_side_px=s.image_max_side_px
        )

    def segment(
        self, keywords: Sequence[str], *, turn: int, seen: Sequence[np.ndarray]
    ) -> list[Candidate]:
        """Candidates for ``keywords``, checked, deduplicated against ``seen``, capped."""
        seg, image, settings = self.segmenter, self.image, self.settings
        t0 = self.clock()
        raw = seg.segment(image, keywords)
        dt = self.clock() - t0
        h, w = image.shape[:2]
        allowed = set(keywords)
        for c in raw:
            if c.keyword not in allowed:
                raise TeacherError(
                    f"segmenter {seg.name!r} returned keyword {c.keyword!r}, which it was not "
                    f"given ({', '.join(keywords)})"
                )
            if c.mask.shape != (h, w):
                raise TeacherError(
                    f"segmenter {seg.name!r} returned a {c.mask.shape} mask for a {h}×{w} image"
                )
        shown = deduplicate(
            raw,
            seen=seen,
            iou_threshold=settings.dedup_iou,
            min_area_px=max(1, int(np.ceil(settings.min_mask_area_frac * h * w))),
        )[: settings.max_masks_per_turn]
        self.trace.segmenter_calls.append(
            SegmenterCall(
                turn=turn,
                keywords=tuple(keywords),
                n_candidates=len(raw),
                n_shown=len(shown),
                time_s=dt,
            )
        )
        log.debug("segmenter: %s → %d candidates, %d shown", keywords, len(raw), len(shown))
        return shown

    def single_pass(self) -> None:
        ans = self.conv.ask(
            self.prompts.single_pass_prompt(self.context),
            self.encode(self.image),
            stage=Stage.SINGLE_PASS,
            turn=0,
            parse=parse_single_pass_answer,
            variables=_SINGLE_VARS,
        )
        if not ans.keywords:
            return
        by_kw: dict[str, tuple[PlatformLabel, str]] = {}
        for kw, label, why in zip(ans.keywords, ans.platforms, ans.explanations, strict=True):
            by_kw.setdefault(kw, (label, why))  # a repeated keyword keeps its first label
        for c in self.segment(_unique(ans.keywords), turn=0, seen=()):
            label, why = by_kw[c.keyword]
            self.trace.labels.append(
                PseudoLabel(
                    mask=c.mask, label=label, keyword=c.keyword, score=c.score, turn=0, reason=why
                )
            )

    def review_loop(self) -> None:
        trace, settings = self.trace, self.settings
        first = self.conv.ask(
            self.prompts.initial_prompt(self.context),
            self.encode(self.image),
            stage=Stage.INITIAL,
            turn=0,
            parse=parse_keyword_answer,
            variables=_KEYWORD_VARS,
        )
        pending = _unique(first.keywords)
        shown_masks: list[np.ndarray] = []
        turn = 0
        while pending and turn < settings.max_review_turns:
            cands = self.segment(pending, turn=turn + 1, seen=shown_masks)
            if not cands and turn > 0:
                log.info("keywords %s gave no new mask; review ends after turn %d", pending, turn)
                pending = ()
                break
            turn += 1
            shown_masks.extend(c.mask for c in cands)
            n = len(cands)
            if turn == 1:
                text = self.prompts.review_prompt(self.context, n_masks=n, keywords=pending)
            else:
                text = self.prompts.review_followup_prompt(n_masks=n, keywords=pending)
            ans = self.conv.ask(
                text,
                self.encode(render_overlay(self.image, [c.mask for c in cands])),
                stage=Stage.REVIEW,
                turn=turn,
                parse=functools.partial(parse_review_answer, n_masks=n),
                variables=_REVIEW_VARS,
            )
            letters = mask_letters(n)
            for letter, label in ans.kept.items():
                i = letters.index(letter)
                c = cands[i]
                trace.labels.append(
                    PseudoLabel(
                        mask=c.mask,
                        label=label,
                        keyword=c.keyword,
                        score=c.score,
                        turn=turn,
                        reason=ans.reviews[i],
                    )
                )
            pending = _unique(ans.updated_keywords + ans.new_keywords)
        trace.review_turns = turn
        if pending:
            log.info(
                "review stopped at the turn limit (%d) with keywords %s unreviewed",
                settings.max_review_turns,
                pending,
            )
            trace.unreviewed_keywords = pending
