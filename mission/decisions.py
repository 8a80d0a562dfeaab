"""How a prediction becomes a decision: certified singleton, prediction set, or raw label.

The controller never looks at a softmax directly; it asks a :class:`Certifier`. Three
exist, one per system the paper compares:

* :class:`TwoStageCertifier` — this system: the calibrated two-stage scheme (``uq``).
* :class:`ArgmaxCertifier` — "no UQ": the model's argmax, always acted on.
* :class:`ExactCertifier` — "Expert": the labels are ground truth (probability 1).

All pure: no I/O, no clock.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from coglance.uq import Abstained, Certified, TwoStage
from coglance.uq.two_stage import SCORE_OBJECTNESS_X_MAX_PROB

__all__ = [
    "ArgmaxCertifier",
    "Certifier",
    "Decision",
    "DecisionKind",
    "ExactCertifier",
    "TwoStageCertifier",
]


class DecisionKind(enum.Enum):
    CERTIFIED = "certified"  # stage 1: a singleton with a risk guarantee
    ABSTAINED = "abstained"  # stage 2: a calibrated prediction set
    RAW = "raw"  # no UQ: the argmax, acted on without a guarantee
    EXACT = "exact"  # ground truth


@dataclass(frozen=True, kw_only=True)
class Decision:
    """What the controller acts on for one prediction.

    Parameters
    ----------
    kind
        How it was decided.
    label
        The singleton acted on, or ``None`` when abstained.
    top_label
        The model's argmax (also set when abstained).
    prediction_set
        Stage 2's set when abstained; the singleton otherwise.
    confidence
        ``max softmax``.
    guarantee
        The guarantee carried, as plain data for the event log (α, δ, λ̂ or ε, q̂).
    """

    kind: DecisionKind
    label: str | None
    top_label: str
    prediction_set: tuple[str, ...]
    confidence: float
    guarantee: dict[str, Any]

    @property
    def acted_on(self) -> bool:
        """Whether the decision is a singleton the controller may act on alone."""
        return self.label is not None


class Certifier(Protocol):
    """Turns one softmax row (class order = ``class_names``) into a :class:`Decision`.

    ``objectness`` is the model's score that the object is there at all; a calibration
    whose stage 1 thresholds objectness × max softmax needs it, the others ignore it.
    """

    class_names: tuple[str, ...]

    def decide(
        self, probs: Sequence[float] | np.ndarray, objectness: float | None = None
    ) -> Decision: ...


def _finite_or_none(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


class TwoStageCertifier:
    """The paper's scheme: certified singleton above λ̂, conformal set below."""

    def __init__(self, model: TwoStage) -> None:
        self.model = model
        self.class_names = tuple(model.class_names)

    def decide(
        self, probs: Sequence[float] | np.ndarray, objectness: float | None = None
    ) -> Decision:
        obj = objectness if self.model.score == SCORE_OBJECTNESS_X_MAX_PROB else None
        out = self.model.certify_one(np.asarray(probs, dtype=float), obj)
        if isinstance(out, Certified):
            return Decision(
                kind=DecisionKind.CERTIFIED,
                label=out.label,
                top_label=out.label,
                prediction_set=(out.label,),
                confidence=float(out.confidence),
                guarantee={"alpha": out.alpha, "delta": out.delta, "lambda_hat": out.lambda_hat},
            )
        assert isinstance(out, Abstained)
        return Decision(
            kind=DecisionKind.ABSTAINED,
            label=None,
            top_label=out.top_label,
            prediction_set=tuple(out.set_labels),
            confidence=float(out.confidence),
            guarantee={
                "epsilon": out.epsilon,
                "q_hat": _finite_or_none(out.q_hat),
                "lambda_hat": out.lambda_hat,
            },
        )


class ArgmaxCertifier:
    """No uncertainty quantification: act on the argmax (the paper's "w/o UQ")."""

    def __init__(self, class_names: Sequence[str]) -> None:
        self.class_names = tuple(class_names)

    def decide(
        self, probs: Sequence[float] | np.ndarray, objectness: float | None = None
    ) -> Decision:
        p = np.asarray(probs, dtype=float)
        top = self.class_names[int(np.argmax(p))]
        return Decision(
            kind=DecisionKind.RAW,
            label=top,
            top_label=top,
            prediction_set=(top,),
            confidence=float(p.max()),
            guarantee={},
        )


class ExactCertifier(ArgmaxCertifier):
    """Ground truth given as a one-hot row (the "Expert" baseline)."""

    def decide(
        self, probs: Sequence[float] | np.ndarray, objectness: float | None = None
    ) -> Decision:
        d = super().decide(probs)
        return Decision(
            kind=DecisionKind.EXACT,
            label=d.label,
            top_label=d.top_label,
            prediction_set=d.prediction_set,
            confidence=1.0,
            guarantee={},
        )
