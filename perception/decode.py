"""Turning network outputs into predictions (numpy/OpenCV; shared by every backend).

:func:`decode_centrenet` reads our own networks' outputs (objectness heatmap, class
softmax, box distances, mask coefficients and prototypes); the Ultralytics backend
(:mod:`perception.yolo_backend`) produces the same :class:`RawPredictions`. Both end in
:func:`to_occlusions` / :func:`to_detections`, the public objects of
:mod:`perception.types`.

Greedy NMS and greedy matching keep a useful property: adding lower-scored candidates
never changes what happens to higher-scored ones, so decoding once at a low threshold
and then thresholding gives exactly what decoding at the higher threshold would.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from coglance.perception.letterbox import Letterbox
from coglance.perception.types import Detection, OcclusionPrediction, PixelBox

__all__ = [
    "RawPredictions",
    "box_iou",
    "decode_centrenet",
    "find_peaks",
    "mask_iou",
    "nms",
    "to_detections",
    "to_occlusions",
]


@dataclass(frozen=True, kw_only=True, eq=False)
class RawPredictions:
    """Predictions of one frame as arrays, highest score first.

    Attributes
    ----------
    boxes
        ``(n, 4)`` float64 frame pixels (continuous coordinates).
    scores
        ``(n,)`` objectness confidence in ``[0, 1]``.
    probs
        ``(n, K)`` class probabilities (rows sum to 1).
    masks
        ``(n, H, W)`` bool frame-size masks, or ``None`` for a detector.
    """

    boxes: np.ndarray
    scores: np.ndarray
    probs: np.ndarray
    masks: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.scores)

    def above(self, threshold: float) -> RawPredictions:
        keep = self.scores >= threshold
        return RawPredictions(
            boxes=self.boxes[keep],
            scores=self.scores[keep],
            probs=self.probs[keep],
            masks=None if self.masks is None else self.masks[keep],
        )


def find_peaks(heat: np.ndarray, threshold: float, max_det: int) -> tuple[np.ndarray, ...]:
    """Local maxima (3×3) of a heatmap at or above ``threshold``, best ``max_det`` first.

    Returns
    -------
    rows, cols, scores
        ``(n,)`` each.
    """
    h = np.ascontiguousarray(heat, np.float32)
    dil = cv2.dilate(h, np.ones((3, 3), np.uint8))
    peak = (h >= dil) & (h >= threshold)
    rows, cols = np.nonzero(peak)
    scores = h[rows, cols]
    order = np.argsort(-scores, kind="stable")[:max_det]
    return rows[order], cols[order], scores[order].astype(np.float64)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(n, 4)`` × ``(m, 4)`` → ``(n, m)`` IoU."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    ix0 = np.maximum(a[:, None, 0], b[None, :, 0])
    iy0 = np.maximum(a[:, None, 1], b[None, :, 1])
    ix1 = np.minimum(a[:, None, 2], b[None, :, 2])
    iy1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def mask_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(n, …)`` × ``(m, …)`` bool masks of one size → ``(n, m)`` IoU."""
    fa = np.asarray(a, bool).reshape(len(a), -1).astype(np.float32)
    fb = np.asarray(b, bool).reshape(len(b), -1).astype(np.float32)
    inter = fa @ fb.T
    union = fa.sum(1)[:, None] + fb.sum(1)[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0).astype(np.float64)


def nms(iou: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy NMS over candidates already sorted best-first, given their IoU matrix."""
    n = len(iou)
    suppressed = np.zeros(n, bool)
    keep = []
    for i in range(n):
        if suppressed[i]:
            continue
        keep.append(i)
        suppressed |= iou[i] > iou_threshold
    return np.array(keep, np.int64)


def decode_centrenet(
    outputs: Mapping[str, np.ndarray],
    *,
    letterbox: Letterbox,
    stride: int,
    proto_stride: int,
    threshold: float,
    max_det: int = 100,
    nms_iou: float = 0.6,
) -> RawPredictions:
    """Decode one image's outputs of a :class:`~perception.models.centernet.CentreNet`.

    Parameters
    ----------
    outputs
        ``heat (1,1,h,w)``, ``cls (1,K,h,w)``, ``box (1,4,h,w)`` and, for the
        occlusion model, ``coef (1,M,h,w)``, ``protos (1,M,Hp,Wp)`` (batch index 0).
    letterbox
        How the frame was fitted into the input.
    threshold
        Minimum objectness.
    """
    heat = outputs["heat"][0, 0]
    rows, cols, scores = find_peaks(heat, threshold, max_det)
    probs = outputs["cls"][0][:, rows, cols].T.astype(np.float64)
    probs /= np.maximum(probs.sum(1, keepdims=True), 1e-12)
    ltrb = outputs["box"][0][:, rows, cols].T.astype(np.float64)
    cx = cols * stride + stride / 2.0
    cy = rows * stride + stride / 2.0
    boxes_in = np.column_stack([cx - ltrb[:, 0], cy - ltrb[:, 1], cx + ltrb[:, 2], cy + ltrb[:, 3]])
    if "protos" not in outputs:
        keep = nms(box_iou(boxes_in, boxes_in), nms_iou)
        return RawPredictions(
            boxes=letterbox.boxes_to_frame(boxes_in[keep]),
            scores=scores[keep],
            probs=probs[keep],
        )
    protos = outputs["protos"][0]
    if not len(rows):
        return RawPredictions(
            boxes=np.zeros((0, 4)),
            scores=np.zeros(0),
            probs=probs,
            masks=np.zeros((0, letterbox.src_h, letterbox.src_w), bool),
        )
    m, hp, wp = protos.shape
    coef = outputs["coef"][0][:, rows, cols].T  # (n, M)
    logits = (coef @ protos.reshape(m, -1)).reshape(-1, hp, wp)
    # Crop to the box (grown by one prototype pixel, as in training) at proto scale.
    grown = boxes_in + np.array([-1, -1, 1, 1]) * proto_stride
    xs = (np.arange(wp) + 0.5) * proto_stride
    ys = (np.arange(hp) + 0.5) * proto_stride
    inside = (
        (xs[None, None, :] >= grown[:, 0, None, None])
        & (xs[None, None, :] <= grown[:, 2, None, None])
        & (ys[None, :, None] >= grown[:, 1, None, None])
        & (ys[None, :, None] <= grown[:, 3, None, None])
    )
    logits = np.where(inside, logits, -50.0)
    small = logits > 0
    nonempty = small.reshape(len(small), -1).any(1)
    order = np.flatnonzero(nonempty)
    keep = order[nms(mask_iou(small[order], small[order]), nms_iou)] if len(order) else order
    frame_grown = letterbox.boxes_to_frame(grown[keep])
    masks = np.zeros((len(keep), letterbox.src_h, letterbox.src_w), bool)
    boxes = np.zeros((len(keep), 4))
    ok = np.zeros(len(keep), bool)
    for j, i in enumerate(keep):
        tight = letterbox.proto_to_frame_mask(logits[i], proto_stride, frame_grown[j], masks[j])
        if tight is not None:
            boxes[j] = tight
            ok[j] = True
    return RawPredictions(
        boxes=boxes[ok], scores=scores[keep][ok], probs=probs[keep][ok], masks=masks[ok]
    )


def _pixel_box(b: np.ndarray) -> PixelBox:
    return PixelBox(x0_px=b[0], y0_px=b[1], x1_px=b[2], y1_px=b[3])


def to_occlusions(raw: RawPredictions) -> list[OcclusionPrediction]:
    """Public occlusion predictions (no footprints yet: see :mod:`perception.georef`)."""
    assert raw.masks is not None
    return [
        OcclusionPrediction(
            mask=raw.masks[i],
            box=_pixel_box(raw.boxes[i]),
            probs=raw.probs[i],
            confidence=float(np.clip(raw.scores[i], 0.0, 1.0)),
        )
        for i in range(len(raw))
    ]


def to_detections(raw: RawPredictions, class_names: Sequence[str]) -> list[Detection]:
    """Public detections (no ground points yet: see :mod:`perception.georef`)."""
    names = tuple(class_names)
    return [
        Detection(
            box=_pixel_box(raw.boxes[i]),
            probs=raw.probs[i],
            class_names=names,
            confidence=float(np.clip(raw.scores[i], 0.0, 1.0)),
        )
        for i in range(len(raw))
    ]
