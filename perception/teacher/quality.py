"""Teacher quality: pseudo-labels scored against the truth with the evaluation code.

A teacher's pseudo-labels are treated as the predictions of a model that is always
sure: every mask has confidence 1 and a one-hot class vector, and
:class:`perception.evaluation.OcclusionEvaluator` — the code behind ``coglance eval``
— matches them one-to-one to the true masks at IoU ≥ 0.5 and reports precision,
recall, F1, allocation accuracy and the per-class table. This is how the paper
reports its VLM rows, and how the simulated teacher's settings are fitted and checked.

The paper's figures for its VLM teacher on its 34 held-out frames (199 masks) are
:data:`PAPER_NO_REVIEW` and :data:`PAPER_SELF_REVIEW` (Tables model-level and per-class),
and its distilled model's :data:`PAPER_DISTILLED`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coglance.labels import PLATFORM_LABELS, PlatformLabel
from coglance.perception.data.discover import open_dataset
from coglance.perception.data.samples import Sample, Task
from coglance.perception.decode import RawPredictions
from coglance.perception.evaluation import OcclusionEvaluator

__all__ = [
    "CLASS_NAMES",
    "PAPER_DISTILLED",
    "PAPER_NO_REVIEW",
    "PAPER_SELF_REVIEW",
    "QualityMeter",
    "QualityTargets",
    "as_predictions",
    "score_dataset",
]

CLASS_NAMES = tuple(p.value for p in PLATFORM_LABELS)


@dataclass(frozen=True, kw_only=True)
class QualityTargets:
    """Precision, recall and allocation accuracy, overall and per class.

    ``per_class`` maps a class name to ``(precision, recall, allocation)``; the F1
    values (what the paper printed, for the tables) are informative only.
    """

    name: str
    precision: float
    recall: float
    allocation: float
    per_class: Mapping[str, tuple[float, float, float]]
    f1: float | None = None
    per_class_f1: Mapping[str, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "precision": self.precision,
            "recall": self.recall,
            "f1": self.f1,
            "allocation_accuracy": self.allocation,
            "per_class": {
                c: {
                    "precision": p,
                    "recall": r,
                    "f1": None if self.per_class_f1 is None else self.per_class_f1[c],
                    "allocation_accuracy": a,
                }
                for c, (p, r, a) in self.per_class.items()
            },
        }


PAPER_NO_REVIEW = QualityTargets(
    name="paper VLM (no review)",
    precision=0.458,
    recall=0.543,
    f1=0.497,
    allocation=0.694,
    per_class={"ground": (0.509, 0.617, 0.310), "either": (0.406, 0.532, 0.897),
               "both": (0.583, 0.488, 0.667)},
    per_class_f1={"ground": 0.558, "either": 0.460, "both": 0.532},
)  # fmt: skip
PAPER_SELF_REVIEW = QualityTargets(
    name="paper VLM (self-review)",
    precision=0.489,
    recall=0.668,
    f1=0.565,
    allocation=0.850,
    per_class={"ground": (0.738, 0.660, 0.903), "either": (0.424, 0.670, 0.932),
               "both": (0.500, 0.674, 0.586)},
    per_class_f1={"ground": 0.697, "either": 0.520, "both": 0.574},
)  # fmt: skip
PAPER_DISTILLED = QualityTargets(
    name="paper Co-GLANCE (distilled)",
    precision=0.680,
    recall=0.693,
    f1=0.687,
    allocation=0.797,
    per_class={"ground": (0.620, 0.660, 0.774), "either": (0.704, 0.697, 0.921),
               "both": (0.689, 0.721, 0.516)},
    per_class_f1={"ground": 0.639, "either": 0.700, "both": 0.705},
)  # fmt: skip


def as_predictions(masks: Sequence[np.ndarray], labels: Sequence[PlatformLabel]) -> RawPredictions:
    """Pseudo-labels as predictions: confidence 1, one-hot class vector, box of the mask."""
    n = len(masks)
    k = len(PLATFORM_LABELS)
    probs = np.zeros((n, k))
    boxes = np.zeros((n, 4))
    for i, (m, lab) in enumerate(zip(masks, labels, strict=True)):
        probs[i, PLATFORM_LABELS.index(lab)] = 1.0
        rows, cols = np.nonzero(m)
        if len(rows):
            boxes[i] = (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
    stacked = np.array(masks, bool) if n else None
    return RawPredictions(boxes=boxes, scores=np.ones(n), probs=probs, masks=stacked)


class QualityMeter:
    """Accumulates frames of (truth, pseudo-labels) and reports the paper's metrics."""

    def __init__(self, *, iou_threshold: float = 0.5) -> None:
        self._ev = OcclusionEvaluator(CLASS_NAMES, iou_threshold=iou_threshold)

    def add(
        self,
        *,
        truth_masks: np.ndarray,
        truth_class_ids: np.ndarray,
        masks: Sequence[np.ndarray],
        labels: Sequence[PlatformLabel],
        name: str = "",
    ) -> None:
        """One frame: ``(n, H, W)`` true masks with class ids, and the pseudo-labels."""
        h, w = truth_masks.shape[1:] if truth_masks.ndim == 3 else (0, 0)
        pred = as_predictions(masks, labels)
        if pred.masks is None:
            pred = RawPredictions(
                boxes=pred.boxes, scores=pred.scores, probs=pred.probs, masks=np.zeros((0, h, w))
            )
        self._ev.add(
            pred,
            gt_class_ids=truth_class_ids,
            gt_boxes=np.zeros((len(truth_class_ids), 4)),
            gt_masks=truth_masks,
            image=name,
        )

    def add_sample(self, truth: Sample, pseudo: Sample | None) -> None:
        """One frame given as two loaded samples (``pseudo=None``: the teacher gave nothing)."""
        assert truth.masks is not None
        masks = [] if pseudo is None or pseudo.masks is None else list(pseudo.masks)
        labels = [] if pseudo is None else [PLATFORM_LABELS[int(c)] for c in pseudo.class_ids]
        self.add(
            truth_masks=truth.masks,
            truth_class_ids=truth.class_ids,
            masks=masks,
            labels=labels,
            name=truth.name,
        )

    @property
    def frames(self) -> int:
        return self._ev.num_images

    def report(self) -> dict[str, Any]:
        """:meth:`OcclusionEvaluator.report` with every pseudo-label counted."""
        r = self._ev.report(0.0)
        r["task"] = "teacher"
        return r


def score_dataset(pseudo: Path, truth: Path, split: str) -> dict[str, Any]:
    """Score the pseudo-labels of ``split`` in dataset ``pseudo`` against dataset ``truth``.

    Frames of the truth split missing from the pseudo-label dataset (a real teacher's
    failed frames) count as frames where the teacher found nothing; the report says
    how many there were (``frames_without_pseudo_labels``).
    """
    truth_set = open_dataset(truth, Task.OCCLUSION, split)
    pseudo_set = open_dataset(pseudo, Task.OCCLUSION, split)
    by_name = {im.name: im for im in pseudo_set.images}
    meter = QualityMeter()
    missing = 0
    for im in truth_set.images:
        t = im.load(with_masks=True)
        p = by_name.get(im.name)
        if p is None:
            missing += 1
        meter.add_sample(t, None if p is None else p.load(with_masks=True))
    report = meter.report()
    report.update(
        pseudo=str(pseudo), truth=str(truth), split=split, frames_without_pseudo_labels=missing
    )
    return report
