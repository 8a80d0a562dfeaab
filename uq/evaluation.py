"""Empirical check of a calibrated two-stage scheme on held-out samples.

What the paper's "empirical validation" tables report: how many test samples were
certified and how often they were right, how often the abstentions' conformal sets
contain the truth and how large they are, and per true class the retained fraction
and the accuracy of what was retained.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from coglance.uq.inputs import (
    NO_CLASS,
    check_correct,
    check_labels,
    check_no_class_incorrect,
    check_probs,
)
from coglance.uq.two_stage import TwoStage

__all__ = ["ClassBreakdown", "Evaluation", "evaluate"]


def _mean(x: npt.NDArray[np.bool_] | npt.NDArray[np.float64]) -> float | None:
    return float(np.mean(x)) if x.size else None


@dataclass(frozen=True, kw_only=True)
class ClassBreakdown:
    """One true class of the test split.

    ``retained_fraction``: certified share of the class's samples; ``accuracy``: share
    of those certified samples that are correct; ``coverage``: share of the class's
    abstained samples whose set contains the label. ``None`` where there is nothing to
    count.
    """

    name: str
    n: int
    n_certified: int
    retained_fraction: float | None
    accuracy: float | None
    coverage: float | None


@dataclass(frozen=True, kw_only=True)
class Evaluation:
    """Test-split figures of a :class:`~uq.two_stage.TwoStage` (``None``: nothing to count).

    Attributes
    ----------
    n, n_certified, n_abstained
        Samples, and how stage 1 split them.
    certified_accuracy, certified_error
        Among certified samples (``correct`` flags, default ``argmax == label``).
    mean_confidence_certified
        Mean ``P̂`` of certified samples.
    coverage, mean_set_size, n_empty_sets
        Among abstained samples: label in its conformal set (over the samples that have
        a true class), mean set size and empty sets (over all abstained samples).
    per_class
        One :class:`ClassBreakdown` per true class, in class order.
    n_no_class, n_no_class_certified
        Samples labelled ``-1`` (no true class), and how many of them were certified
        (each one a certified error).
    """

    n: int
    n_certified: int
    n_abstained: int
    certified_accuracy: float | None
    certified_error: float | None
    mean_confidence_certified: float | None
    coverage: float | None
    mean_set_size: float | None
    n_empty_sets: int
    per_class: tuple[ClassBreakdown, ...]
    n_no_class: int = 0
    n_no_class_certified: int = 0

    @property
    def certified_fraction(self) -> float:
        return self.n_certified / self.n if self.n else 0.0


def evaluate(
    model: TwoStage,
    probs: npt.ArrayLike,
    labels: npt.ArrayLike,
    correct: npt.ArrayLike | None = None,
    objectness: npt.ArrayLike | None = None,
) -> Evaluation:
    """Certify ``probs`` with ``model`` and score the outcome against ``labels``.

    Parameters
    ----------
    probs
        Softmax outputs, shape ``(m, K)``.
    labels
        True classes, shape ``(m,)``; ``-1`` = no true class (counted as an error when
        certified, left out of coverage).
    correct
        Stage-1 correctness flags, shape ``(m,)`` (default ``argmax == label``).
    objectness
        Shape ``(m,)``: needed when the model's stage 1 thresholds objectness × max
        softmax (``model.score``).
    """
    p = check_probs(probs, n_classes=model.n_classes)
    m = p.shape[0]
    y = check_labels(labels, m, model.n_classes, allow_no_class=True)
    batch = model.certify_batch(p, objectness)
    if correct is None:
        ok = batch.top == y
    else:
        ok = check_correct(correct, m)
        check_no_class_incorrect(y, ok)
    cert = batch.certified
    real = y != NO_CLASS
    abst = ~cert
    covered = batch.sets[np.arange(m), np.where(real, y, 0)] & real
    sizes = batch.sets.sum(axis=1)
    per_class = []
    for c, name in enumerate(model.class_names):
        of_c = y == c
        n_c = int(of_c.sum())
        per_class.append(
            ClassBreakdown(
                name=name,
                n=n_c,
                n_certified=int((of_c & cert).sum()),
                retained_fraction=_mean(cert[of_c]),
                accuracy=_mean(ok[of_c & cert]),
                coverage=_mean(covered[of_c & abst]),
            )
        )
    acc = _mean(ok[cert])
    return Evaluation(
        n=m,
        n_certified=int(cert.sum()),
        n_abstained=int(abst.sum()),
        certified_accuracy=acc,
        certified_error=_mean(~ok[cert]),
        mean_confidence_certified=_mean(batch.confidence[cert]),
        coverage=_mean(covered[abst & real]),
        mean_set_size=_mean(sizes[abst]),
        n_empty_sets=int((sizes[abst] == 0).sum()),
        per_class=tuple(per_class),
        n_no_class=int((~real).sum()),
        n_no_class_certified=int((~real & cert).sum()),
    )
