"""Open-vocabulary segmentation: keywords + image → candidate masks with scores.

The teacher only needs this small interface; :mod:`perception.teacher.grounded_sam2`
implements it with Grounding DINO + SAM 2, and tests use scripted doubles. A
segmenter must return each candidate with one of the keywords it was given (the loop
maps keywords to platform labels and explanations by that string).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "Candidate",
    "OpenVocabSegmenter",
    "deduplicate",
    "mask_iou",
]


@dataclass(frozen=True, kw_only=True, eq=False)
class Candidate:
    """One candidate occlusion mask.

    Parameters
    ----------
    mask
        ``H×W`` bool array, image pixels.
    score
        Detector confidence in [0, 1].
    keyword
        The keyword (as given to the segmenter) this mask was found for.
    box_xyxy_px
        The detector's box (x0, y0, x1, y1) in pixels, if it has one.
    """

    mask: np.ndarray = field(repr=False)
    score: float
    keyword: str
    box_xyxy_px: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.mask.ndim != 2 or self.mask.dtype != np.bool_:
            raise ValueError(
                f"mask must be an H×W bool array, got {self.mask.shape} {self.mask.dtype}"
            )
        if not 0.0 <= self.score <= 1.0:
            raise ValueError(f"score must be in [0, 1], got {self.score}")

    @property
    def area_px(self) -> int:
        return int(self.mask.sum())


@runtime_checkable
class OpenVocabSegmenter(Protocol):
    """Turns detector keywords into candidate masks on one image."""

    #: Short name recorded in provenance (e.g. ``"grounding-dino+sam2"``).
    name: str

    def segment(self, image_bgr: np.ndarray, keywords: Sequence[str]) -> list[Candidate]:
        """Candidates for ``keywords`` on an ``H×W×3`` uint8 BGR image.

        Every returned mask has the image's ``H×W``; every ``keyword`` is one of
        ``keywords``. An empty list means nothing was found.
        """
        ...


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks of the same shape (0 when both empty)."""
    inter = np.logical_and(a, b).sum()
    union = np.logical_or(a, b).sum()
    return float(inter / union) if union else 0.0


def deduplicate(
    candidates: Sequence[Candidate],
    *,
    seen: Sequence[np.ndarray] = (),
    iou_threshold: float = 0.85,
    min_area_px: int = 1,
) -> list[Candidate]:
    """Drop tiny candidates and near-duplicates, best score first.

    A candidate is dropped when its area is below ``min_area_px`` or its IoU with a
    mask in ``seen`` (already shown or accepted) or with a better-scoring kept
    candidate reaches ``iou_threshold``. The result is sorted by descending score
    (ties keep the input order).
    """
    order = sorted(range(len(candidates)), key=lambda i: -candidates[i].score)
    kept: list[Candidate] = []
    for i in order:
        c = candidates[i]
        if c.area_px < min_area_px:
            continue
        if any(mask_iou(c.mask, m) >= iou_threshold for m in seen):
            continue
        if any(mask_iou(c.mask, k.mask) >= iou_threshold for k in kept):
            continue
        kept.append(c)
    return kept
