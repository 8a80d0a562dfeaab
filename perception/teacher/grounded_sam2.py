"""Grounding DINO + SAM 2 through Hugging Face ``transformers``, from local weights only.

The paper's teacher grounds the VLM's keywords with Grounding DINO (boxes for text
phrases) and segments each box with SAM 2. This adapter does the same with the
``transformers`` model classes, loading weights **only** from a directory given by the
user (``local_files_only``); nothing is ever downloaded. The optional dependency is
imported lazily (``pip install 'co-glance[teacher]'``).

Weights directory layout: ``WEIGHTS/`` itself or any of its sub-directories holding a
``transformers`` checkpoint (``config.json`` + ``model.safetensors``); the adapter picks
the one whose ``config.json`` says ``"model_type": "grounding-dino"`` (with its processor
and tokenizer files) and the one that says ``"sam2"``. For example, the Hub repositories
``IDEA-Research/grounding-dino-base`` and ``facebook/sam2.1-hiera-large`` saved with
``huggingface-cli download … --local-dir WEIGHTS/grounding-dino`` (resp. ``WEIGHTS/sam2``)
— done by the user, beforehand, where a network is available.

Per call the keywords are sent to Grounding DINO a few at a time (``keywords_per_call``,
the paper's "one keyword or keyword pair"). Each query box gets the keyword whose
tokens it scores highest on (via the tokenizer's offset mapping, not by decoding
phrases); boxes under ``box_threshold`` or whose keyword score is under
``text_threshold`` are dropped. SAM 2 runs once per image for the embedding and once per
call for the boxes. SAM 2's preprocessing (square resize, ImageNet normalisation, read
from the checkpoint's processor config when present) is done here in OpenCV/torch, so
``torchvision`` is not needed.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coglance.perception.teacher.contract import keywords_to_text_prompt
from coglance.perception.teacher.errors import SegmenterUnavailable, TeacherError
from coglance.perception.teacher.segmenter import Candidate

__all__ = ["GroundedSam2Segmenter", "find_checkpoints"]

log = logging.getLogger("coglance.teacher.segmenter")

_WEIGHT_FILES = (
    "model.safetensors",
    "model.safetensors.index.json",
    "pytorch_model.bin",
    "pytorch_model.bin.index.json",
)
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


def _model_type(d: Path) -> str | None:
    cfg = d / "config.json"
    if not cfg.is_file():
        return None
    try:
        data = json.loads(cfg.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    t = data.get("model_type") if isinstance(data, dict) else None
    return t if isinstance(t, str) else None


def find_checkpoints(weights_dir: Path) -> tuple[Path, Path]:
    """The Grounding DINO and SAM 2 checkpoint directories under ``weights_dir``.

    Raises
    ------
    SegmenterUnavailable
        The directory is missing, or holds no (or more than one) checkpoint of a kind,
        or a checkpoint has a config but no weights file.
    """
    weights_dir = Path(weights_dir)
    if not weights_dir.is_dir():
        raise SegmenterUnavailable(
            f"segmenter weights directory {str(weights_dir)!r} does not exist; put a "
            "Grounding DINO and a SAM 2 transformers checkpoint in it (e.g. "
            "IDEA-Research/grounding-dino-base and facebook/sam2.1-hiera-large); "
            "nothing is downloaded at run time"
        )
    dirs = [weights_dir, *sorted(p for p in weights_dir.iterdir() if p.is_dir())]
    found: dict[str, list[Path]] = {"grounding-dino": [], "sam2": []}
    for d in dirs:
        t = _model_type(d)
        if t in found:
            found[t].append(d)
    out = []
    for kind, human in (("grounding-dino", "Grounding DINO"), ("sam2", "SAM 2")):
        hits = found[kind]
        if not hits:
            raise SegmenterUnavailable(
                f"no {human} checkpoint in {str(weights_dir)!r}: expected a directory whose "
                f'config.json has "model_type": "{kind}" (the directory itself or one '
                "directly inside it)"
            )
        if len(hits) > 1:
            raise SegmenterUnavailable(
                f"several {human} checkpoints in {str(weights_dir)!r} "
                f"({', '.join(str(h) for h in hits)}); keep one"
            )
        d = hits[0]
        if not any((d / f).is_file() for f in _WEIGHT_FILES):
            raise SegmenterUnavailable(
                f"{human} checkpoint {str(d)!r} has config.json but no weights "
                f"({' or '.join(_WEIGHT_FILES)}); the download is incomplete"
            )
        out.append(d)
    return out[0], out[1]


def _sam_preprocess_config(d: Path) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """Square input size, mean and std from a SAM 2 checkpoint's processor config."""
    size, mean, std = 1024, _IMAGENET_MEAN, _IMAGENET_STD
    for name in ("preprocessor_config.json", "processor_config.json"):
        p = d / name
        if not p.is_file():
            continue
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise SegmenterUnavailable(f"cannot read {p}: {exc}") from exc
        if isinstance(data.get("image_processor"), dict):
            data = data["image_processor"]
        s = data.get("size")
        if isinstance(s, dict) and "height" in s:
            if s.get("width", s["height"]) != s["height"]:
                raise SegmenterUnavailable(f"{p}: SAM 2 input size must be square, got {s}")
            size = int(s["height"])
        mean = tuple(data.get("image_mean", mean))
        std = tuple(data.get("image_std", std))
        break
    return size, mean, std


class GroundedSam2Segmenter:
    """Open-vocabulary segmentation with Grounding DINO boxes and SAM 2 masks.

    Parameters
    ----------
    weights_dir
        Directory holding both checkpoints (see the module docstring).
    device
        ``"cpu"``, ``"cuda"``, ``"cuda:1"`` … or ``"auto"`` (CUDA when available).
    box_threshold, text_threshold
        Grounding DINO's box and phrase score thresholds (its usual 0.35 / 0.25).
    keywords_per_call
        Keywords per Grounding DINO prompt.
    max_boxes_per_call
        At most this many boxes (best first) go to SAM 2 per prompt.

    Raises
    ------
    SegmenterUnavailable
        ``transformers``/``torch`` missing, or the weights absent or unreadable.
    """

    name = "grounding-dino+sam2"

    def __init__(
        self,
        weights_dir: Path,
        *,
        device: str = "auto",
        box_threshold: float = 0.35,
        text_threshold: float = 0.25,
        keywords_per_call: int = 2,
        max_boxes_per_call: int = 20,
    ) -> None:
        if keywords_per_call < 1 or max_boxes_per_call < 1:
            raise ValueError("keywords_per_call and max_boxes_per_call must be >= 1")
        dino_dir, sam_dir = find_checkpoints(Path(weights_dir))
        try:
            import torch
            from transformers import AutoModel, AutoModelForZeroShotObjectDetection, AutoProcessor
        except ImportError as exc:
            raise SegmenterUnavailable(
                "the Grounding DINO + SAM 2 segmenter needs the optional teacher dependencies "
                "(transformers, torch): pip install 'co-glance[teacher]'"
            ) from exc
        self._torch = torch
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = device
        try:
            self._dino_proc = AutoProcessor.from_pretrained(dino_dir, local_files_only=True)
            self._dino = AutoModelForZeroShotObjectDetection.from_pretrained(
                dino_dir, local_files_only=True
            )
            self._sam = AutoModel.from_pretrained(sam_dir, local_files_only=True)
        except (OSError, ValueError, KeyError, TypeError, RuntimeError) as exc:
            raise SegmenterUnavailable(
                f"cannot load the segmenter checkpoints from {str(weights_dir)!r}: {exc}"
            ) from exc
        self._dino.to(device).eval()
        self._sam.to(device).eval()
        self._sam_size, mean, std = _sam_preprocess_config(sam_dir)
        self._mean = np.asarray(mean, np.float32)
        self._std = np.asarray(std, np.float32)
        self.box_threshold = box_threshold
        self.text_threshold = text_threshold
        self.keywords_per_call = keywords_per_call
        self.max_boxes_per_call = max_boxes_per_call
        self.checkpoints = {"grounding_dino": str(dino_dir), "sam2": str(sam_dir)}
        log.info("segmenter loaded: %s on %s", self.checkpoints, device)

    # -- Grounding DINO --------------------------------------------------------------

    def _token_keywords(self, text: str, chunk: Sequence[str], n_tokens: int) -> np.ndarray:
        """For each input token, the index of the keyword it belongs to (-1: none)."""
        spans = []
        pos = 0
        for kw in chunk:
            start = text.index(kw, pos)
            spans.append((start, start + len(kw)))
            pos = start + len(kw)
        enc = self._dino_proc.tokenizer(text, return_offsets_mapping=True)
        offsets = enc["offset_mapping"][:n_tokens]
        owner = np.full(n_tokens, -1, np.int64)
        for t, (s, e) in enumerate(offsets):
            if e <= s:
                continue
            for j, (a, b) in enumerate(spans):
                if a <= s < b:
                    owner[t] = j
                    break
        return owner

    def _detect(
        self, rgb: np.ndarray, chunk: Sequence[str]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        torch = self._torch
        h, w = rgb.shape[:2]
        text = keywords_to_text_prompt(chunk)
        inputs = self._dino_proc(images=rgb, text=text, return_tensors="pt")
        n_tokens = int(inputs["input_ids"].shape[1])
        owner = self._token_keywords(text, chunk, n_tokens)
        with torch.no_grad():
            out = self._dino(**{k: v.to(self.device) for k, v in inputs.items()})
        probs = torch.sigmoid(out.logits[0, :, :n_tokens]).float().cpu().numpy()  # (Q, T)
        per_kw = np.full((probs.shape[0], len(chunk)), 0.0, np.float32)
        for j in range(len(chunk)):
            cols = owner == j
            if cols.any():
                per_kw[:, j] = probs[:, cols].max(axis=1)
        best = per_kw.argmax(axis=1) if len(chunk) else np.zeros(0, np.int64)
        kw_score = per_kw[np.arange(per_kw.shape[0]), best]
        score = probs.max(axis=1)
        keep = (score > self.box_threshold) & (kw_score > self.text_threshold)
        idx = np.flatnonzero(keep)
        idx = idx[np.argsort(-score[idx], kind="stable")][: self.max_boxes_per_call]
        cxcywh = out.pred_boxes[0].float().cpu().numpy()[idx]
        boxes = np.stack(
            [
                (cxcywh[:, 0] - cxcywh[:, 2] / 2) * w,
                (cxcywh[:, 1] - cxcywh[:, 3] / 2) * h,
                (cxcywh[:, 0] + cxcywh[:, 2] / 2) * w,
                (cxcywh[:, 1] + cxcywh[:, 3] / 2) * h,
            ],
            axis=1,
        ).reshape(-1, 4)
        boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, w)
        boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, h)
        return boxes, score[idx], best[idx]

    # -- SAM 2 -----------------------------------------------------------------------

    def _embed(self, rgb: np.ndarray) -> Any:
        torch = self._torch
        s = self._sam_size
        x = cv2.resize(rgb, (s, s), interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255.0
        x = (x - self._mean) / self._std
        pix = torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None].to(self.device)
        with torch.no_grad():
            return self._sam.get_image_embeddings(pix)

    def _masks(self, embedding: Any, boxes: np.ndarray, h: int, w: int) -> np.ndarray:
        torch = self._torch
        s = self._sam_size
        scaled = boxes * np.array([s / w, s / h, s / w, s / h], np.float32)
        inp = torch.from_numpy(scaled.astype(np.float32))[None].to(self.device)
        with torch.no_grad():
            out = self._sam(image_embeddings=embedding, input_boxes=inp, multimask_output=False)
            low = out.pred_masks[0, :, 0].float()  # (n_boxes, hm, wm) logits
            full = torch.nn.functional.interpolate(
                low[:, None], size=(h, w), mode="bilinear", align_corners=False
            )[:, 0]
        return (full > 0).cpu().numpy()

    # -- interface -------------------------------------------------------------------

    def segment(self, image_bgr: np.ndarray, keywords: Sequence[str]) -> list[Candidate]:
        """Candidate masks for ``keywords`` on an ``H×W×3`` uint8 BGR frame."""
        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
            raise TeacherError(f"expected an H×W×3 image, got shape {image_bgr.shape}")
        keywords = list(dict.fromkeys(keywords))
        if not keywords:
            return []
        rgb = np.ascontiguousarray(image_bgr[..., ::-1])
        h, w = rgb.shape[:2]
        embedding = None
        out: list[Candidate] = []
        for i in range(0, len(keywords), self.keywords_per_call):
            chunk = keywords[i : i + self.keywords_per_call]
            boxes, scores, which = self._detect(rgb, chunk)
            if len(boxes) == 0:
                continue
            if embedding is None:
                embedding = self._embed(rgb)
            masks = self._masks(embedding, boxes, h, w)
            for m, b, sc, j in zip(masks, boxes, scores, which, strict=True):
                out.append(
                    Candidate(
                        mask=m.astype(bool),
                        score=float(np.clip(sc, 0.0, 1.0)),
                        keyword=chunk[int(j)],
                        box_xyxy_px=(float(b[0]), float(b[1]), float(b[2]), float(b[3])),
                    )
                )
        return out
