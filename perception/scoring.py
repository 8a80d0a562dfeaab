"""Scoring a model on a labelled dataset split (what ``coglance eval`` runs)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from coglance.errors import PerceptionError
from coglance.perception.data.discover import open_dataset
from coglance.perception.data.samples import Task
from coglance.perception.evaluation import DetectionEvaluator, OcclusionEvaluator, make_evaluator
from coglance.perception.predictors import LoadedModel

__all__ = ["Scored", "score_model", "write_scores_npz"]

# Predictions are decoded down to this confidence once; every threshold above it is
# then exact (greedy NMS and matching are prefix-stable, see perception.evaluation).
_FLOOR = 0.05


@dataclass(frozen=True, kw_only=True, eq=False)
class Scored:
    report: dict[str, Any]
    evaluator: OcclusionEvaluator | DetectionEvaluator
    threshold: float


def score_model(
    model: LoadedModel,
    data: Path,
    *,
    split: str = "test",
    conf_threshold: float | None = None,
    iou_threshold: float = 0.5,
    progress: bool = False,
) -> Scored:
    """Run ``model`` on every image of ``split`` and compute the metrics.

    Parameters
    ----------
    conf_threshold
        Operating threshold; ``None`` = the model's own (from its card).
    """
    threshold = model.conf_threshold if conf_threshold is None else conf_threshold
    if not 0.0 <= threshold <= 1.0:
        raise PerceptionError(f"confidence threshold must be in [0, 1], got {threshold}")
    dataset = open_dataset(data, model.task, split)
    if dataset.class_names != model.class_names:
        raise PerceptionError(
            f"the model's classes {list(model.class_names)} differ from the dataset's "
            f"{list(dataset.class_names)}"
        )
    ev = make_evaluator(model.task, model.class_names, iou_threshold=iou_threshold)
    with_masks = model.task is Task.OCCLUSION
    for item in tqdm(dataset.images, disable=not progress, unit="img", desc=f"eval {split}"):
        s = item.load(with_masks=with_masks)
        raw = model.predict_raw(s.image_bgr, threshold=min(_FLOOR, threshold))
        ev.add_sample(raw, s)
    report = ev.report(threshold)
    best_t, best_v = ev.best_threshold("joint_f1")
    report.update(
        model=str(model.path),
        model_kind=model.kind,
        data=str(data),
        split=split,
        best_joint_f1_threshold=best_t,
        best_joint_f1=best_v,
    )
    return Scored(report=report, evaluator=ev, threshold=threshold)


def write_scores_npz(scored: Scored, path: Path) -> int:
    """Write the calibration units (``probs``, ``labels``, ``correct``, ``class_names`` …).

    Returns
    -------
    int
        Number of units written.
    """
    units = scored.evaluator.score_units(scored.threshold)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **units)  # type: ignore[arg-type]
    return len(units["labels"])
