"""Scene-bootstrap intervals for the model-level metrics.

Matching is per image, so the counts behind precision, recall and allocation accuracy
add up over images. Each frame is scored alone (its counts are read off a one-frame
:class:`~perception.evaluation.OcclusionEvaluator` report), frames are grouped by
scene — frames of one scene share objects and, for the simulated teacher, persistent
errors, so they are not independent —, and scenes are resampled with replacement.
The interval is the percentile interval of each metric over the resamples.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from coglance.perception.teacher.quality import CLASS_NAMES

__all__ = ["COUNT_FIELDS", "frame_counts", "metrics_from_counts", "scene_bootstrap"]

#: Order of the count vector: overall, then per class.
COUNT_FIELDS: tuple[str, ...] = (
    "n_pred",
    "tp",
    "tp_right",
    "n_true",
    "found",
    *(f"{c}:{k}" for c in CLASS_NAMES for k in ("n_pred", "tp", "n_true", "found", "right")),
)


def _times(ratio: float | None, n: int) -> int:
    return 0 if ratio is None or n == 0 else round(ratio * n)


def frame_counts(report: Mapping[str, Any]) -> np.ndarray:
    """The additive counts of a one-frame occlusion report, as in :data:`COUNT_FIELDS`."""
    tp = int(report["n_matched"])
    n_true = int(report["n_true"])
    v = [
        int(report["n_predictions"]),
        tp,
        _times(report["allocation_accuracy"], tp),
        n_true,
        _times(report["recall"], n_true),
    ]
    for c in CLASS_NAMES:
        row = report["per_class"][c]
        n_pred, n_c = int(row["n_predicted"]), int(row["n_true"])
        found = _times(row["recall"], n_c)
        v += [
            n_pred,
            _times(row["precision"], n_pred),
            n_c,
            found,
            _times(row["allocation_accuracy"], found),
        ]
    return np.array(v, np.int64)


def _ratio(a: float, b: float) -> float | None:
    return float(a) / float(b) if b else None


def _f1(p: float | None, r: float | None) -> float | None:
    if p is None or r is None:
        return None
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def metrics_from_counts(c: np.ndarray) -> dict[str, Any]:
    """Precision, recall, F1, allocation accuracy (overall and per class) from counts."""
    f = dict(zip(COUNT_FIELDS, (float(x) for x in c), strict=True))
    p, r = _ratio(f["tp"], f["n_pred"]), _ratio(f["found"], f["n_true"])
    out: dict[str, Any] = {
        "precision": p,
        "recall": r,
        "f1": _f1(p, r),
        "allocation_accuracy": _ratio(f["tp_right"], f["tp"]),
        "per_class": {},
    }
    for k in CLASS_NAMES:
        pc = _ratio(f[f"{k}:tp"], f[f"{k}:n_pred"])
        rc = _ratio(f[f"{k}:found"], f[f"{k}:n_true"])
        out["per_class"][k] = {
            "precision": pc,
            "recall": rc,
            "f1": _f1(pc, rc),
            "allocation_accuracy": _ratio(f[f"{k}:right"], f[f"{k}:found"]),
        }
    return out


def scene_bootstrap(
    scenes: Sequence[str],
    counts: Sequence[np.ndarray],
    *,
    resamples: int = 1000,
    level: float = 0.9,
    seed: int = 0,
) -> dict[str, Any]:
    """Percentile intervals of every metric, resampling scenes with replacement.

    Parameters
    ----------
    scenes
        Scene of each frame.
    counts
        :func:`frame_counts` of each frame.
    level
        Coverage of the two-sided interval (0.9 → 5th to 95th percentile).

    Returns
    -------
    dict
        Same shape as :func:`metrics_from_counts`, each value ``[low, high]`` or
        ``None``; plus ``scenes`` and ``resamples``.
    """
    names = sorted(set(scenes))
    index = {s: i for i, s in enumerate(names)}
    per_scene = np.zeros((len(names), len(COUNT_FIELDS)), np.int64)
    for s, c in zip(scenes, counts, strict=True):
        per_scene[index[s]] += c
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(resamples):
        pick = rng.integers(0, len(names), len(names))
        draws.append(metrics_from_counts(per_scene[pick].sum(0)))
    lo, hi = (1 - level) / 2 * 100, (1 + level) / 2 * 100

    def interval(values: list[float | None]) -> list[float] | None:
        vals = [v for v in values if v is not None]
        if len(vals) < resamples // 2:
            return None
        return [round(float(np.percentile(vals, lo)), 4), round(float(np.percentile(vals, hi)), 4)]

    keys = ("precision", "recall", "f1", "allocation_accuracy")
    out: dict[str, Any] = {k: interval([d[k] for d in draws]) for k in keys}
    out["per_class"] = {
        c: {k: interval([d["per_class"][c][k] for d in draws]) for k in keys} for c in CLASS_NAMES
    }
    out.update(scenes=len(names), resamples=resamples, level=level)
    return out
