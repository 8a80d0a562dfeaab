"""Fitting a simulated teacher's noise settings to a measured teacher quality.

The figures a noise model yields depend on the world it is applied to (how many
occlusions touch, how many negatives are in view, how large masks are), so the
settings are *fitted* on frames of this world and *checked* on others: each round
runs :func:`~perception.teacher.simulated.simulate_frame` on the fitting frames,
scores the result with :class:`~perception.teacher.quality.QualityMeter` (the
``coglance eval`` metric code) and moves the free parameters toward the targets:

* recall of class ``c`` ← ``miss_prob[c]``: ``1 − miss`` is scaled by target/measured;
* allocation accuracy of ``c`` ← the confusion diagonal ``d_c`` (+ target − measured;
  the off-diagonal rest is shared as :data:`~perception.teacher.simulated.CONFUSION_SPLIT`);
* precision of ``c`` ← the expected number of spurious masks labelled ``c``: the
  number of predictions labelled ``c`` that would give the target precision with the
  measured matches, minus those there are, is added to the spurious ones (damped);
  the total is split ``negative_share`` to flagged negatives (``negative_prob``,
  capped at 0.9) and the rest to background blobs (``background_rate``).

The overall figures (what the paper's model-level table shows) come first: every
per-class target of a metric is offset by a common amount, updated each round by the
overall error, so the overall precision, recall and allocation accuracy converge to
their targets while the per-class ones keep the paper's shape as far as this world's
class mix allows. ``misalign_prob``, ``merge_prob``, ``persistence`` and ``jitter_px``
are not fitted: they are the assumptions of a setting, given by its starting point.
Steps are full for the first third of the rounds and then shrink (gain ``1/(1 + j/3)``
after ``j`` more rounds), so the fitting frames' sampling noise settles.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coglance.labels import PLATFORM_LABELS
from coglance.perception.teacher.quality import CLASS_NAMES, QualityMeter, QualityTargets
from coglance.perception.teacher.simulated import (
    NoiseSettings,
    Origin,
    TruthFrame,
    confusion_from_diagonal,
    simulate_frame,
)

__all__ = ["FitResult", "fit_noise", "measure_noise"]

_MAX_MISS = 0.95
_MAX_NEGATIVE_PROB = 0.9
_DAMPING = 0.7


@dataclass(frozen=True, kw_only=True)
class FitResult:
    """Fitted settings, what they achieved on the fitting frames, and each round."""

    settings: NoiseSettings
    report: dict[str, Any]
    rounds: list[dict[str, Any]] = field(default_factory=list)


def measure_noise(
    frames: Sequence[TruthFrame], settings: NoiseSettings, *, seed: int
) -> tuple[dict[str, Any], dict[str, float]]:
    """Run the teacher on ``frames`` and score it.

    Returns
    -------
    tuple
        The quality report and the spurious (negative + background) masks per label.
    """
    meter = QualityMeter()
    spurious = dict.fromkeys(CLASS_NAMES, 0.0)
    for f in frames:
        out = simulate_frame(f, settings, seed=seed)
        for lab in out.labels:
            if lab.origin in (Origin.NEGATIVE, Origin.BACKGROUND):
                spurious[lab.label.value] += 1
        ids = np.array([PLATFORM_LABELS.index(o.label) for o in f.occlusions], np.int64)  # type: ignore[arg-type]
        truth = (
            np.stack([o.mask for o in f.occlusions])
            if f.occlusions
            else np.zeros((0, f.height_px, f.width_px), bool)
        )
        meter.add(
            truth_masks=truth,
            truth_class_ids=ids,
            masks=[lab.mask for lab in out.labels],
            labels=[lab.label for lab in out.labels],
            name=f.name,
        )
    return meter.report(), spurious


def _summary(r: dict[str, Any]) -> dict[str, Any]:
    keys = ("precision", "recall", "f1", "allocation_accuracy")
    out = {k: None if r[k] is None else round(r[k], 4) for k in keys}
    out["per_class"] = {
        c: {k: None if v[k] is None else round(v[k], 4) for k in keys if k != "f1"}
        for c, v in r["per_class"].items()
    }
    return out


def fit_noise(
    frames: Sequence[TruthFrame],
    targets: QualityTargets,
    start: NoiseSettings,
    *,
    seed: int,
    rounds: int = 12,
    negative_share: float = 0.5,
    on_round: Callable[[int, dict[str, Any]], None] | None = None,
) -> FitResult:
    """Fit ``start``'s free parameters so the teacher reaches ``targets`` on ``frames``.

    Parameters
    ----------
    frames
        Fitting frames (keep the frames the result is reported on apart).
    targets
        Overall and per-class precision, recall, allocation accuracy to reach.
    start
        Starting point; its non-fitted fields are kept (see the module docstring).
    seed
        Teacher seed used in every round.
    rounds
        Measure-and-update rounds; the last settings are measured once more.
    negative_share
        Share of the spurious masks that are flagged negatives (the rest background).
    on_round
        Called with the round number and its summary.
    """
    n_frames = max(1, len(frames))
    n_negatives = sum(
        1
        for f in frames
        for o in f.negatives
        if o.mask.sum() >= max(1.0, start.min_mask_frac * f.height_px * f.width_px)
    )
    settings = start
    offset = {"precision": 0.0, "recall": 0.0, "allocation_accuracy": 0.0}
    overall = {
        "precision": targets.precision,
        "recall": targets.recall,
        "allocation_accuracy": targets.allocation,
    }
    history: list[dict[str, Any]] = []
    for k in range(rounds):
        report, spurious = measure_noise(frames, settings, seed=seed)
        summary = _summary(report)
        history.append({"round": k, "measured": summary, "settings": settings.to_dict()})
        if on_round is not None:
            on_round(k, summary)
        # Full steps for the first third of the rounds, then shrinking ones, so the
        # sampling noise of the fitting frames does not keep the settings oscillating.
        gain = 1.0 if k < rounds // 3 else 1.0 / (1.0 + (k - rounds // 3) / 3.0)
        for m, t in overall.items():
            if report[m] is not None:
                offset[m] += gain * (t - report[m])
        miss = list(settings.miss_prob)
        diag = [settings.confusion[c][c] for c in range(len(PLATFORM_LABELS))]
        want_spurious = dict(spurious)
        for c, name in enumerate(CLASS_NAMES):
            tp, tr, ta = targets.per_class[name]
            row = report["per_class"][name]
            t_r = float(np.clip(tr + offset["recall"], 0.02, 0.98))
            t_a = float(np.clip(ta + offset["allocation_accuracy"], 0.02, 0.99))
            t_p = float(np.clip(tp + offset["precision"], 0.02, 0.98))
            if row["recall"]:
                keep = (1.0 - miss[c]) * (t_r / row["recall"]) ** gain
                miss[c] = float(np.clip(1.0 - keep, 0.0, _MAX_MISS))
            if row["allocation_accuracy"] is not None:
                step = gain * (t_a - row["allocation_accuracy"])
                diag[c] = float(np.clip(diag[c] + step, 0.02, 0.99))
            if row["precision"] is not None and row["n_predicted"]:
                matched = row["precision"] * row["n_predicted"]
                delta = matched / t_p - row["n_predicted"]
                want_spurious[name] = max(0.0, spurious[name] + gain * _DAMPING * delta)
            elif not row["n_predicted"]:
                want_spurious[name] = spurious[name]
        total = sum(want_spurious.values())
        labels = (
            tuple(want_spurious[c] / total for c in CLASS_NAMES)
            if total > 0
            else settings.spurious_labels
        )
        neg_expected = negative_share * total
        neg_prob = min(_MAX_NEGATIVE_PROB, neg_expected / n_negatives) if n_negatives else 0.0
        background = max(0.0, total - neg_prob * n_negatives) / n_frames
        settings = settings.with_(
            miss_prob=tuple(miss),
            confusion=confusion_from_diagonal(diag),
            spurious_labels=labels,
            negative_prob=neg_prob,
            background_rate=background,
        )
    report, _ = measure_noise(frames, settings, seed=seed)
    history.append({"round": rounds, "measured": _summary(report), "settings": settings.to_dict()})
    return FitResult(settings=settings, report=report, rounds=history)
