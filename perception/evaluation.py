"""Model-level metrics (numpy): the paper's occlusion table and detection accuracy by view.

Matching, for one image: predictions in descending confidence each take the unmatched
true object with the highest IoU, if that IoU ≥ ``iou_threshold`` (0.5; mask IoU for
occlusions, box IoU for detections), class-agnostic. Because the matching is greedy in
confidence order, the result at a threshold ``t`` is the prefix of the result at any
lower threshold, so one pass serves every threshold.

Occlusion metrics at a confidence threshold (paper, Tables model-level and per-class):

* precision = matched predictions / predictions; recall = matched truths / truths;
  F1 their harmonic mean;
* allocation accuracy = matched pairs whose predicted platform label (argmax) equals
  the true label / matched pairs;
* joint precision/recall/F1 count only matches whose label is also right (what the
  UQ calls *correct*); training keeps the checkpoint with the best joint F1;
* per class ``c``: precision over predictions *labelled* ``c``, recall and allocation
  accuracy over truths *of* class ``c``.

Detection metrics: per class ``c`` precision = matched predictions labelled ``c``
whose truth is ``c`` / predictions labelled ``c``, recall = the same / truths of ``c``;
accuracy = matched pairs with the right label / matched pairs; and all of these per
view (aerial / ground / unknown) when frames say their view. When the data give each
true box its visible fraction (:attr:`perception.data.samples.Sample.visible_fraction`),
``visibility`` holds the per-class recall over the truths at least
:data:`VISIBLE_MIN_FRACTION` visible, overall, per view and per size.

Both reports carry ``by_size``: recall over the truths in each size band, the size of a
truth being the square root of its pixel area (its mask where it has one, else its box)
with the band edges :data:`SIZE_EDGES_PX` — where a model loses its objects.

Score export (for ``coglance calibrate``): one *unit* per prediction at or above the
threshold: its softmax, a true label, and ``correct``. A prediction that won a match
(IoU ≥ 0.5, one-to-one) has its truth's label, and is correct when its argmax is that
label (for occlusions: mask and label jointly, the paper's definition). Every other
prediction — nothing there, a duplicate, a mask that misses its object — is a false
positive: label ``-1`` ("no true class"), never correct. ``uq`` counts those as errors
in stage 1 and leaves them out of the conformal stage. ``nearest_label`` keeps, for
audit, the class of the truth a false positive overlaps most (IoU ≥
:data:`UNIT_MIN_IOU`; else ``-1``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np

from coglance.perception.data.samples import Sample, Task
from coglance.perception.decode import RawPredictions, box_iou, mask_iou
from coglance.perception.types import View

__all__ = [
    "NO_TRUE_CLASS",
    "SIZE_EDGES_PX",
    "THRESHOLD_GRID",
    "UNIT_MIN_IOU",
    "VISIBLE_MIN_FRACTION",
    "DetectionEvaluator",
    "OcclusionEvaluator",
    "make_evaluator",
]

#: A false positive's ``nearest_label`` is recorded when it overlaps a truth this much.
UNIT_MIN_IOU = 0.1
#: Label of a score unit that is no true object (what ``uq`` reads as "no true class").
NO_TRUE_CLASS = -1
#: People at least this visible count for the detector's recall target.
VISIBLE_MIN_FRACTION = 0.3
#: Edges of the size bands (square root of the truth's pixel area) in ``by_size``.
SIZE_EDGES_PX = (10.0, 20.0, 40.0)
#: Confidence thresholds scanned for the best operating point.
THRESHOLD_GRID = np.round(np.arange(0.05, 0.951, 0.025), 3)

_VIEW_NAMES = {View.AERIAL: "aerial", View.GROUND: "ground", None: "unknown"}


def _ratio(a: float, b: float) -> float | None:
    return float(a) / float(b) if b else None


def _f1(p: float | None, r: float | None) -> float | None:
    if p is None or r is None:
        return None
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


@dataclass
class _Store:
    """Per-prediction and per-truth records accumulated over images."""

    score: list[float] = field(default_factory=list)
    pred_label: list[int] = field(default_factory=list)
    probs: list[np.ndarray] = field(default_factory=list)
    matched: list[bool] = field(default_factory=list)
    match_label: list[int] = field(default_factory=list)  # truth label of the match or -1
    match_iou: list[float] = field(default_factory=list)
    best_label: list[int] = field(default_factory=list)  # label of max-IoU truth or -1
    best_iou: list[float] = field(default_factory=list)
    pred_view: list[str] = field(default_factory=list)
    pred_image: list[str] = field(default_factory=list)
    gt_label: list[int] = field(default_factory=list)
    gt_view: list[str] = field(default_factory=list)
    gt_match_score: list[float] = field(default_factory=list)  # score of its match or -1
    gt_match_label: list[int] = field(default_factory=list)  # predicted label of match
    gt_visible: list[float] = field(default_factory=list)  # visible fraction or -1
    gt_size: list[float] = field(default_factory=list)  # sqrt of pixel area
    images: int = 0

    def arrays(self, k: int) -> dict[str, np.ndarray]:
        return {
            "score": np.array(self.score, np.float64),
            "pred_label": np.array(self.pred_label, np.int64),
            "probs": np.array(self.probs, np.float64).reshape(-1, k),
            "matched": np.array(self.matched, bool),
            "match_label": np.array(self.match_label, np.int64),
            "match_iou": np.array(self.match_iou, np.float64),
            "best_label": np.array(self.best_label, np.int64),
            "best_iou": np.array(self.best_iou, np.float64),
            "pred_view": np.array(self.pred_view, dtype=object),
            "pred_image": np.array(self.pred_image, dtype=object),
            "gt_label": np.array(self.gt_label, np.int64),
            "gt_view": np.array(self.gt_view, dtype=object),
            "gt_match_score": np.array(self.gt_match_score, np.float64),
            "gt_match_label": np.array(self.gt_match_label, np.int64),
            "gt_visible": np.array(self.gt_visible, np.float64),
            "gt_size": np.array(self.gt_size, np.float64),
        }


def _greedy_match(iou: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Predictions (rows, best first) × truths → match index per prediction (-1) and IoU."""
    n, m = iou.shape
    taken = np.zeros(m, bool)
    match = np.full(n, -1, np.int64)
    miou = np.zeros(n)
    for i in range(n):
        if m == 0:
            break
        row = np.where(taken, -1.0, iou[i])
        j = int(np.argmax(row))
        if row[j] >= threshold:
            taken[j] = True
            match[i] = j
            miou[i] = row[j]
    return match, miou


def _truth_sizes(gt_boxes: np.ndarray, gt_masks: Any, n: int) -> np.ndarray:
    """Square root of each truth's pixel area: its mask where given, else its box."""
    if n == 0:
        return np.zeros(0)
    if gt_masks is not None and len(gt_masks) == n:
        area = np.asarray(gt_masks, bool).reshape(n, -1).sum(1).astype(np.float64)
    else:
        b = np.asarray(gt_boxes, np.float64).reshape(n, 4)
        area = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    return np.sqrt(area)


def _size_bands() -> list[tuple[str, float, float]]:
    """``("<10", 0, 10), ("10-20", 10, 20), …, (">=40", 40, inf)`` from the edges."""
    e = SIZE_EDGES_PX
    bands = [(f"<{e[0]:g}", 0.0, e[0])]
    bands += [(f"{lo:g}-{hi:g}", lo, hi) for lo, hi in pairwise(e)]
    bands.append((f">={e[-1]:g}", e[-1], float("inf")))
    return bands


class _Evaluator:
    """Shared accumulation; subclasses say how to compute IoU."""

    def __init__(self, class_names: Sequence[str], *, iou_threshold: float = 0.5) -> None:
        self.class_names = tuple(class_names)
        self.iou_threshold = iou_threshold
        self._s = _Store()

    def _iou(self, pred: RawPredictions, gt_boxes: np.ndarray, gt_masks: Any) -> np.ndarray:
        raise NotImplementedError

    def add(
        self,
        pred: RawPredictions,
        *,
        gt_class_ids: np.ndarray,
        gt_boxes: np.ndarray,
        gt_masks: np.ndarray | None = None,
        view: View | None = None,
        image: str = "",
        gt_visible: np.ndarray | None = None,
    ) -> None:
        """Record one image: its predictions (any threshold floor) and its truths.

        ``gt_visible`` is each truth's visible fraction (``-1`` or ``None``: unknown).
        """
        s = self._s
        s.images += 1
        order = np.argsort(-pred.scores, kind="stable")
        scores = pred.scores[order]
        probs = pred.probs[order]
        reordered = RawPredictions(
            boxes=pred.boxes[order],
            scores=scores,
            probs=probs,
            masks=None if pred.masks is None else pred.masks[order],
        )
        gt = np.asarray(gt_class_ids, np.int64)
        iou = (
            self._iou(reordered, gt_boxes, gt_masks)
            if len(order) and len(gt)
            else np.zeros((len(order), len(gt)))
        )
        match, miou = _greedy_match(iou, self.iou_threshold)
        vname = _VIEW_NAMES[view]
        labels = probs.argmax(1) if len(order) else np.zeros(0, np.int64)
        for i in range(len(order)):
            s.score.append(float(scores[i]))
            s.pred_label.append(int(labels[i]))
            s.probs.append(probs[i])
            s.matched.append(bool(match[i] >= 0))
            s.match_label.append(int(gt[match[i]]) if match[i] >= 0 else -1)
            s.match_iou.append(float(miou[i]))
            if len(gt):
                j = int(np.argmax(iou[i]))
                s.best_label.append(int(gt[j]))
                s.best_iou.append(float(iou[i, j]))
            else:
                s.best_label.append(-1)
                s.best_iou.append(0.0)
            s.pred_view.append(vname)
            s.pred_image.append(image)
        gt_score = np.full(len(gt), -1.0)
        gt_plabel = np.full(len(gt), -1, np.int64)
        for i in range(len(order)):
            if match[i] >= 0:
                gt_score[match[i]] = scores[i]
                gt_plabel[match[i]] = labels[i]
        s.gt_label.extend(int(v) for v in gt)
        s.gt_view.extend([vname] * len(gt))
        s.gt_match_score.extend(float(v) for v in gt_score)
        s.gt_match_label.extend(int(v) for v in gt_plabel)
        vis = np.full(len(gt), -1.0) if gt_visible is None else np.asarray(gt_visible, float)
        s.gt_visible.extend(float(v) for v in vis)
        s.gt_size.extend(float(v) for v in _truth_sizes(gt_boxes, gt_masks, len(gt)))

    def add_sample(self, pred: RawPredictions, sample: Sample) -> None:
        """Record one image given as a loaded dataset :class:`Sample`."""
        self.add(
            pred,
            gt_class_ids=sample.class_ids,
            gt_boxes=sample.boxes_px,
            gt_masks=sample.masks,
            view=sample.meta.view if sample.meta else None,
            image=sample.name,
            gt_visible=sample.visible_fraction,
        )

    @property
    def num_images(self) -> int:
        return self._s.images

    # -- summaries --------------------------------------------------------------------
    def _counts(self, a: dict[str, np.ndarray], t: float, pview=None, gview=None) -> dict:
        sel = a["score"] >= t
        if pview is not None:
            sel &= a["pred_view"] == pview
        gsel = np.ones(len(a["gt_label"]), bool) if gview is None else a["gt_view"] == gview
        matched = sel & a["matched"]
        correct = matched & (a["pred_label"] == a["match_label"])
        gt_found = gsel & (a["gt_match_score"] >= t)
        gt_right = gt_found & (a["gt_match_label"] == a["gt_label"])
        return {
            "n_pred": int(sel.sum()),
            "n_true": int(gsel.sum()),
            "tp": int(matched.sum()),
            "tp_correct": int(correct.sum()),
            "gt_found": int(gt_found.sum()),
            "gt_right": int(gt_right.sum()),
            "mean_iou": float(a["match_iou"][matched].mean()) if matched.any() else None,
        }

    def _summary(self, c: dict) -> dict[str, Any]:
        p = _ratio(c["tp"], c["n_pred"])
        r = _ratio(c["gt_found"], c["n_true"])
        jp = _ratio(c["tp_correct"], c["n_pred"])
        jr = _ratio(c["gt_right"], c["n_true"])
        return {
            "precision": p,
            "recall": r,
            "f1": _f1(p, r),
            "label_accuracy": _ratio(c["tp_correct"], c["tp"]),
            "joint_precision": jp,
            "joint_recall": jr,
            "joint_f1": _f1(jp, jr),
            "mean_matched_iou": c["mean_iou"],
            "n_predictions": c["n_pred"],
            "n_true": c["n_true"],
            "n_matched": c["tp"],
        }

    def _by_size(self, a: dict[str, np.ndarray], t: float, sel: np.ndarray | None = None) -> dict:
        """Recall (any label, and with the right label) per size band of the truths."""
        base = np.ones(len(a["gt_label"]), bool) if sel is None else sel
        out = {}
        for name, lo, hi in _size_bands():
            band = base & (a["gt_size"] >= lo) & (a["gt_size"] < hi)
            found = band & (a["gt_match_score"] >= t)
            right = found & (a["gt_match_label"] == a["gt_label"])
            out[name] = {
                "n_true": int(band.sum()),
                "recall": _ratio(int(found.sum()), int(band.sum())),
                "recall_right_label": _ratio(int(right.sum()), int(band.sum())),
            }
        return out

    def _class_counts(self, a: dict[str, np.ndarray], t: float, k: int) -> dict[str, int]:
        sel = a["score"] >= t
        pred_k = sel & (a["pred_label"] == k)
        gt_k = a["gt_label"] == k
        found = gt_k & (a["gt_match_score"] >= t)
        return {
            "n_true": int(gt_k.sum()),
            "n_predicted": int(pred_k.sum()),
            "pred_matched": int((pred_k & a["matched"]).sum()),
            "pred_matched_right": int((pred_k & a["matched"] & (a["match_label"] == k)).sum()),
            "true_found": int(found.sum()),
            "true_found_right": int((found & (a["gt_match_label"] == k)).sum()),
        }

    def best_threshold(self, key: str = "joint_f1") -> tuple[float, float]:
        """The grid threshold maximising ``key`` (ties: the lowest), and that value."""
        a = self._s.arrays(len(self.class_names))
        best_t, best_v = float(THRESHOLD_GRID[0]), -1.0
        for t in THRESHOLD_GRID:
            v = self._summary(self._counts(a, float(t)))[key] or 0.0
            if v > best_v + 1e-12:
                best_t, best_v = float(t), v
        return best_t, max(best_v, 0.0)

    def score_units(self, threshold: float) -> dict[str, np.ndarray]:
        """Arrays for the calibration ``.npz`` (see the module docstring)."""
        a = self._s.arrays(len(self.class_names))
        sel = a["score"] >= threshold
        label = np.where(a["matched"], a["match_label"], NO_TRUE_CLASS)[sel]
        correct = (a["matched"] & (a["pred_label"] == a["match_label"]))[sel]
        near = np.where(a["best_iou"] >= UNIT_MIN_IOU, a["best_label"], NO_TRUE_CLASS)
        view_code = {"aerial": 0, "ground": 1, "unknown": -1}
        return {
            "probs": a["probs"][sel],
            "labels": label.astype(np.int64),
            "correct": correct.astype(bool),
            "class_names": np.array(self.class_names),
            "confidence": a["score"][sel],
            "iou": np.where(a["matched"], a["match_iou"], a["best_iou"])[sel],
            "nearest_label": np.where(a["matched"], a["match_label"], near)[sel].astype(np.int64),
            "view": np.array([view_code[v] for v in a["pred_view"][sel]], np.int8),
            "image": np.array([str(v) for v in a["pred_image"][sel]]),
        }

    def _false_positives(self, threshold: float) -> int:
        a = self._s.arrays(len(self.class_names))
        return int(((a["score"] >= threshold) & ~a["matched"]).sum())


class OcclusionEvaluator(_Evaluator):
    """Mask-IoU matching; the paper's P/R/F1 @ 0.5, allocation accuracy, per-class table."""

    def _iou(self, pred: RawPredictions, gt_boxes: np.ndarray, gt_masks: Any) -> np.ndarray:
        if pred.masks is None or gt_masks is None:
            raise ValueError("occlusion evaluation needs predicted and true masks")
        return mask_iou(pred.masks, gt_masks)

    def report(self, threshold: float) -> dict[str, Any]:
        a = self._s.arrays(len(self.class_names))
        summary = self._summary(self._counts(a, threshold))
        summary["allocation_accuracy"] = summary.pop("label_accuracy")
        per_class = {}
        for k, name in enumerate(self.class_names):
            c = self._class_counts(a, threshold, k)
            p = _ratio(c["pred_matched"], c["n_predicted"])
            r = _ratio(c["true_found"], c["n_true"])
            per_class[name] = {
                "precision": p,
                "recall": r,
                "f1": _f1(p, r),
                "allocation_accuracy": _ratio(c["true_found_right"], c["true_found"]),
                "n_true": c["n_true"],
                "n_predicted": c["n_predicted"],
            }
        return {
            "task": "occlusion",
            "iou_threshold": self.iou_threshold,
            "conf_threshold": threshold,
            "images": self.num_images,
            **summary,
            "per_class": per_class,
            "by_size": self._by_size(a, threshold),
            "score_units_no_true_class": self._false_positives(threshold),
        }


class DetectionEvaluator(_Evaluator):
    """Box-IoU matching; per-class precision/recall and accuracy by view."""

    def _iou(self, pred: RawPredictions, gt_boxes: np.ndarray, gt_masks: Any) -> np.ndarray:
        return box_iou(pred.boxes, gt_boxes)

    def report(self, threshold: float) -> dict[str, Any]:
        a = self._s.arrays(len(self.class_names))
        summary = self._summary(self._counts(a, threshold))
        summary["accuracy"] = summary.pop("label_accuracy")
        per_class = {}
        for k, name in enumerate(self.class_names):
            c = self._class_counts(a, threshold, k)
            p = _ratio(c["pred_matched_right"], c["n_predicted"])
            r = _ratio(c["true_found_right"], c["n_true"])
            per_class[name] = {
                "precision": p,
                "recall": r,
                "f1": _f1(p, r),
                "n_true": c["n_true"],
                "n_predicted": c["n_predicted"],
            }
        by_view: dict[str, Any] = {}
        for v in ("aerial", "ground", "unknown"):
            c = self._counts(a, threshold, pview=v, gview=v)
            if c["n_true"] == 0 and c["n_pred"] == 0:
                continue
            sv = self._summary(c)
            sv["accuracy"] = sv.pop("label_accuracy")
            by_view[v] = sv
        return {
            "task": "detector",
            "iou_threshold": self.iou_threshold,
            "conf_threshold": threshold,
            "images": self.num_images,
            **summary,
            "per_class": per_class,
            "by_view": by_view,
            "by_size": self._by_size(a, threshold),
            "visibility": self._visibility(a, threshold),
            "score_units_no_true_class": self._false_positives(threshold),
        }

    def _visibility(self, a: dict[str, np.ndarray], t: float) -> dict[str, Any] | None:
        """Recall per class over truths at least :data:`VISIBLE_MIN_FRACTION` visible."""
        vis = a["gt_visible"]
        known = vis >= 0
        if not known.any():
            return None

        def table(sel: np.ndarray) -> dict[str, Any]:
            out = {}
            for k, name in enumerate(self.class_names):
                of_k = sel & (a["gt_label"] == k) & (vis >= VISIBLE_MIN_FRACTION)
                found = of_k & (a["gt_match_score"] >= t)
                right = found & (a["gt_match_label"] == k)
                out[name] = {
                    "n_true": int(of_k.sum()),
                    "recall": _ratio(int(right.sum()), int(of_k.sum())),
                    "recall_any_label": _ratio(int(found.sum()), int(of_k.sum())),
                }
            return out

        by_view = {
            v: table(known & (a["gt_view"] == v))
            for v in ("aerial", "ground", "unknown")
            if (known & (a["gt_view"] == v)).any()
        }
        visible = known & (vis >= VISIBLE_MIN_FRACTION)
        by_size = {
            name: self._by_size(a, t, visible & (a["gt_label"] == k))
            for k, name in enumerate(self.class_names)
        }
        by_view_size = {
            v: {
                name: self._by_size(a, t, visible & (a["gt_label"] == k) & (a["gt_view"] == v))
                for k, name in enumerate(self.class_names)
            }
            for v in by_view
        }
        return {
            "min_fraction": VISIBLE_MIN_FRACTION,
            "n_unknown": int((~known).sum()),
            "per_class": table(known),
            "by_view": by_view,
            "by_size": by_size,
            "by_view_size": by_view_size,
        }


def make_evaluator(
    task: Task, class_names: Sequence[str], *, iou_threshold: float = 0.5
) -> OcclusionEvaluator | DetectionEvaluator:
    """The evaluator for a task."""
    cls = OcclusionEvaluator if task is Task.OCCLUSION else DetectionEvaluator
    return cls(class_names, iou_threshold=iou_threshold)
