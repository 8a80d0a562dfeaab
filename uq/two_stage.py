"""The two-stage scheme: certify a prediction, or abstain with a calibrated set.

One calibration set calibrates both stages (paper §UQ): stage 1 (:mod:`uq.risk`)
chooses ``λ̂`` on all samples; stage 2 (:mod:`uq.conformal`) is calibrated on the
samples with ``P̂ < λ̂``. At run time a softmax vector with ``max ≥ λ̂`` becomes a
:class:`Certified` singleton (wrong with probability ≤ α, with probability ≥ 1 - δ over
calibration); anything else becomes an :class:`Abstained` with its conformal set
(containing the truth with probability ≥ 1 - ε).

Samples may carry the label ``-1`` (:data:`uq.inputs.NO_CLASS`, "no true class"): a
prediction of something that is not there, such as a false-positive mask. It is an
error in stage 1 (never correct) and is left out of stage 2, whose sets are about the
class of real objects; :attr:`TwoStage.n_no_class_abstained` counts those left out.

Caveat, as in the paper: stage 2's coverage holds for a fixed ``λ``; here ``λ̂`` is
chosen on the same samples, so its guarantee is approximate (tested empirically in
``tests/uq/test_validity.py``).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np
import numpy.typing as npt

from coglance.errors import CalibrationError
from coglance.uq.conformal import ConformalCalibration, calibrate_conformal
from coglance.uq.inputs import (
    NO_CLASS,
    check_class_names,
    check_confidences,
    check_correct,
    check_labels,
    check_level,
    check_no_class_incorrect,
    check_probs,
)
from coglance.uq.risk import DEFAULT_MIN_SUPPORT, GridSpec, RiskCalibration, calibrate_risk

__all__ = [
    "HASH_SCHEME",
    "SCORES",
    "SCORE_MAX_PROB",
    "SCORE_OBJECTNESS_X_MAX_PROB",
    "Abstained",
    "Certification",
    "CertificationBatch",
    "Certified",
    "TwoStage",
    "calibrate",
    "data_sha256",
    "library_versions",
    "stage1_scores",
]

#: How :func:`data_sha256` serialises the calibration data (recorded in artifacts).
HASH_SCHEME = "sha256(probs float64-le C-order | labels int64-le | correct uint8)"

#: What stage 1 can threshold (see :attr:`TwoStage.score`).
SCORE_MAX_PROB = "max_prob"
SCORE_OBJECTNESS_X_MAX_PROB = "objectness_x_max_prob"
SCORES = (SCORE_MAX_PROB, SCORE_OBJECTNESS_X_MAX_PROB)


@dataclass(frozen=True, kw_only=True)
class Certified:
    """A certified singleton prediction.

    Attributes
    ----------
    index, label
        The predicted class (``argmax``) as index and name.
    confidence
        ``P̂ = max softmax``, ≥ ``lambda_hat``.
    alpha, delta, lambda_hat
        The guarantee it carries: with probability ≥ ``1 - delta`` over calibration,
        predictions with ``P̂ ≥ lambda_hat`` are wrong with probability ≤ ``alpha``.
    """

    index: int
    label: str
    confidence: float
    alpha: float
    delta: float
    lambda_hat: float

    @property
    def is_certified(self) -> bool:
        return True


@dataclass(frozen=True, kw_only=True)
class Abstained:
    """An abstention: stage 1 could not certify; stage 2's prediction set instead.

    Attributes
    ----------
    set_indices, set_labels
        The conformal set ``{y : 1 - f̂_y ≤ q̂_y}`` in class order (may be empty with the
        LAC score when every class is unlikely).
    epsilon
        Target miscoverage: the set contains the true label with probability ≥ 1 - ε.
    q_hat
        The marginal quantile (``math.inf``: the set is every class).
    class_q_hat
        Per-class quantiles when calibrated class-conditionally (the set used these),
        else ``None``.
    top_index, top_label, confidence
        The model's own best guess and its ``P̂``.
    lambda_hat
        The stage-1 threshold it fell below, or ``None`` when nothing certifies.
    """

    set_indices: tuple[int, ...]
    set_labels: tuple[str, ...]
    epsilon: float
    q_hat: float
    class_q_hat: tuple[float, ...] | None
    top_index: int
    top_label: str
    confidence: float
    lambda_hat: float | None

    @property
    def is_certified(self) -> bool:
        return False


Certification = Certified | Abstained


@dataclass(frozen=True, kw_only=True, eq=False)
class CertificationBatch:
    """Vectorised outcome for ``m`` samples.

    Attributes
    ----------
    certified
        Stage 1 certified the sample, shape ``(m,)``.
    top
        ``argmax`` class index, shape ``(m,)``.
    confidence
        ``P̂``, shape ``(m,)``.
    sets
        Membership mask, shape ``(m, K)``: the conformal set for abstained rows, the
        singleton ``{top}`` for certified rows.
    """

    certified: npt.NDArray[np.bool_]
    top: npt.NDArray[np.int64]
    confidence: npt.NDArray[np.float64]
    sets: npt.NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.certified.size)


def data_sha256(
    probs: npt.NDArray[np.float64], labels: npt.NDArray[np.int64], correct: npt.NDArray[np.bool_]
) -> str:
    """Hex digest identifying a calibration set (see :data:`HASH_SCHEME`)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(probs, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(labels, dtype="<i8").tobytes())
    h.update(np.ascontiguousarray(correct, dtype=np.uint8).tobytes())
    return h.hexdigest()


def library_versions() -> dict[str, str]:
    """Versions of the code that produced a calibration (for the artifact)."""
    import scipy

    try:
        ours = importlib.metadata.version("co-glance")
    except importlib.metadata.PackageNotFoundError:  # running from a bare checkout
        ours = "unknown"
    return {"co-glance": ours, "numpy": np.__version__, "scipy": scipy.__version__}


@dataclass(frozen=True, kw_only=True, eq=False)
class TwoStage:
    """Both stages, calibrated, with the provenance an artifact records.

    Build one with :func:`calibrate` or :func:`uq.artifact.load`.

    Attributes
    ----------
    class_names
        Class names in index order (``K`` of them).
    risk
        Stage 1.
    conformal
        Stage 2, calibrated on the ``risk.n_abstained`` samples below ``λ̂``.
    data_sha256
        Digest of the calibration data (:func:`data_sha256`).
    correct_source
        ``"argmax"`` (correct = argmax equals label) or ``"given"`` (flags passed in).
    created_utc
        When it was calibrated (timezone-aware, UTC).
    versions
        Library versions that produced it.
    n_no_class
        Calibration samples labelled ``-1`` (no true class), all of them errors in stage 1.
    n_no_class_abstained
        Of those, the ones below ``λ̂``: abstained, but left out of stage 2, so
        ``conformal.n + n_no_class_abstained == risk.n_abstained``.
    score
        What stage 1 thresholds: ``"max_prob"`` (the top softmax probability) or
        ``"objectness_x_max_prob"`` (the detector's objectness score times the top
        softmax probability, like a YOLO confidence; then :meth:`certify_batch` needs
        the ``objectness`` of every row).
    top_label
        ``None``: calibrated on every prediction, so stage 1 bounds the error of all
        certified labels together. A class name: calibrated only on the predictions
        whose most probable class is that one (label-conditional, see
        :func:`calibrate`), so stage 1 bounds the error of certified claims of that
        class; it certifies nothing else (:meth:`certify_batch` refuses other rows).
    """

    class_names: tuple[str, ...]
    risk: RiskCalibration
    conformal: ConformalCalibration
    data_sha256: str
    correct_source: str
    created_utc: datetime
    versions: Mapping[str, str] = field(default_factory=dict)
    n_no_class: int = 0
    n_no_class_abstained: int = 0
    score: str = SCORE_MAX_PROB
    top_label: str | None = None

    def __post_init__(self) -> None:
        names = check_class_names(self.class_names, len(self.class_names))
        object.__setattr__(self, "class_names", names)
        if self.top_label is not None and self.top_label not in names:
            raise CalibrationError(
                f"top_label {self.top_label!r} is not one of the classes {list(names)}"
            )
        if self.conformal.n_classes != len(names):
            raise CalibrationError(
                f"stage 2 has {self.conformal.n_classes} classes but class_names has {len(names)}"
            )
        if not 0 <= self.n_no_class_abstained <= self.n_no_class <= self.risk.n_calibration:
            raise CalibrationError(
                f"n_no_class_abstained={self.n_no_class_abstained} and n_no_class="
                f"{self.n_no_class} must satisfy 0 <= abstained <= n_no_class <= "
                f"{self.risk.n_calibration} (the calibration samples)"
            )
        if self.conformal.n + self.n_no_class_abstained != self.risk.n_abstained:
            raise CalibrationError(
                f"stage 2 was calibrated on {self.conformal.n} samples (plus "
                f"{self.n_no_class_abstained} without a true class left out) but stage 1 "
                f"abstains on {self.risk.n_abstained}; both must come from the same "
                "calibration set"
            )
        if self.n_no_class - self.n_no_class_abstained > self.risk.n_errors:
            raise CalibrationError(
                f"{self.n_no_class - self.n_no_class_abstained} retained samples have no true "
                f"class, more than the {self.risk.n_errors} stage-1 errors among the retained"
            )
        if self.score not in SCORES:
            raise CalibrationError(f"score must be one of {SCORES}, got {self.score!r}")
        if self.correct_source not in ("argmax", "given"):
            raise CalibrationError(
                f"correct_source must be 'argmax' or 'given', got {self.correct_source!r}"
            )

    @property
    def n_classes(self) -> int:
        return len(self.class_names)

    @property
    def alpha(self) -> float:
        return self.risk.alpha

    @property
    def delta(self) -> float:
        return self.risk.delta

    @property
    def epsilon(self) -> float:
        return self.conformal.epsilon

    @property
    def lambda_hat(self) -> float | None:
        return self.risk.lambda_hat

    def certify_batch(
        self, probs: npt.ArrayLike, objectness: npt.ArrayLike | None = None
    ) -> CertificationBatch:
        """Certify ``m`` softmax vectors at once.

        Parameters
        ----------
        probs
            Shape ``(m, K)`` (or ``(K,)`` for one sample), rows summing to 1.
        objectness
            Shape ``(m,)``, in ``[0, 1]``: required when :attr:`score` is
            ``"objectness_x_max_prob"``, refused otherwise.
        """
        p = check_probs(
            np.atleast_2d(np.asarray(probs, dtype=np.float64)), n_classes=self.n_classes
        )
        top = np.argmax(p, axis=1).astype(np.int64)
        if self.top_label is not None:
            want = self.class_names.index(self.top_label)
            other = np.flatnonzero(top != want)
            if other.size:
                i = int(other[0])
                raise CalibrationError(
                    f"this calibration holds for predictions whose most probable class is "
                    f"{self.top_label!r}; row {i} is most probably "
                    f"{self.class_names[int(top[i])]!r} (certify it with a calibration of "
                    "all predictions)"
                )
        conf = stage1_scores(p, objectness, self.score)
        certified = self.risk.retains(conf)
        sets = (1.0 - p) <= self.conformal.thresholds[None, :]
        sets[certified] = False
        sets[np.flatnonzero(certified), top[certified]] = True
        return CertificationBatch(certified=certified, top=top, confidence=conf, sets=sets)

    def certify_one(self, probs: npt.ArrayLike, objectness: float | None = None) -> Certification:
        """Certify one softmax vector, shape ``(K,)`` (``objectness``: see certify_batch)."""
        p = np.asarray(probs, dtype=np.float64)
        if p.ndim != 1:
            raise CalibrationError(f"certify_one takes one (K,) vector, got shape {p.shape}")
        obj = None if objectness is None else [objectness]
        return self._outcomes(self.certify_batch(p[None, :], obj))[0]

    def certify_many(
        self, probs: npt.ArrayLike, objectness: npt.ArrayLike | None = None
    ) -> list[Certification]:
        """Certify a batch, shape ``(m, K)``; one outcome per row."""
        p = np.asarray(probs, dtype=np.float64)
        if p.ndim != 2:
            raise CalibrationError(f"certify_many takes an (m, K) array, got shape {p.shape}")
        return self._outcomes(self.certify_batch(p, objectness))

    def certify(
        self, probs: npt.ArrayLike, objectness: npt.ArrayLike | None = None
    ) -> Certification | list[Certification]:
        """One outcome for a ``(K,)`` vector, a list of them for an ``(m, K)`` batch."""
        p = np.asarray(probs, dtype=np.float64)
        if p.ndim == 1:
            return self.certify_one(p, None if objectness is None else float(objectness))  # type: ignore[arg-type]
        return self.certify_many(p, objectness)

    def _outcomes(self, batch: CertificationBatch) -> list[Certification]:
        names = self.class_names
        lam = self.risk.lambda_hat
        conf = self.conformal
        out: list[Certification] = []
        for i in range(len(batch)):
            top = int(batch.top[i])
            c = float(batch.confidence[i])
            if batch.certified[i]:
                assert lam is not None
                out.append(
                    Certified(
                        index=top,
                        label=names[top],
                        confidence=c,
                        alpha=self.alpha,
                        delta=self.delta,
                        lambda_hat=lam,
                    )
                )
            else:
                idx = tuple(int(j) for j in np.flatnonzero(batch.sets[i]))
                out.append(
                    Abstained(
                        set_indices=idx,
                        set_labels=tuple(names[j] for j in idx),
                        epsilon=conf.epsilon,
                        q_hat=conf.q_hat,
                        class_q_hat=conf.class_q_hat,
                        top_index=top,
                        top_label=names[top],
                        confidence=c,
                        lambda_hat=lam,
                    )
                )
        return out


def stage1_scores(
    probs: npt.NDArray[np.float64], objectness: npt.ArrayLike | None, score: str
) -> npt.NDArray[np.float64]:
    """What stage 1 thresholds for each row of validated ``probs`` (see TwoStage.score)."""
    top = probs.max(axis=1)
    if score == SCORE_MAX_PROB:
        if objectness is not None:
            raise CalibrationError(
                "objectness given, but this calibration thresholds the max softmax alone "
                "(score 'max_prob'); pass no objectness"
            )
        return top
    if objectness is None:
        raise CalibrationError(
            "this calibration thresholds objectness × max softmax (score "
            "'objectness_x_max_prob'); pass the objectness of every row"
        )
    obj = check_confidences(np.reshape(objectness, -1), name="objectness")
    if obj.shape != top.shape:
        raise CalibrationError(
            f"objectness has {obj.size} values for {top.size} rows; give one per row"
        )
    return obj * top


def calibrate(
    probs: npt.ArrayLike,
    labels: npt.ArrayLike,
    correct: npt.ArrayLike | None = None,
    *,
    alpha: float,
    delta: float,
    epsilon: float | None = None,
    class_names: Sequence[str] | None = None,
    grid: GridSpec = None,
    min_support: int = DEFAULT_MIN_SUPPORT,
    class_conditional: bool = False,
    objectness: npt.ArrayLike | None = None,
    top_label: str | None = None,
    now: datetime | None = None,
) -> TwoStage:
    """Calibrate both stages on one calibration set.

    Parameters
    ----------
    probs
        Softmax outputs, shape ``(n, K)``, rows summing to 1.
    labels
        True class indices, shape ``(n,)``, in ``0 .. K-1``, or ``-1`` for a sample with
        no true class (a false positive: an error in stage 1, left out of stage 2).
    correct
        Stage-1 correctness flags, shape ``(n,)``; default ``argmax(probs) == labels``.
        For occlusions pass ``(mask IoU ≥ 0.5) & (label correct)``. Rows labelled
        ``-1`` must be ``False``.
    alpha, delta
        Stage-1 risk tolerance and failure probability, in (0, 1).
    epsilon
        Stage-2 miscoverage, in (0, 1); default ``alpha`` (the paper's choice).
    class_names
        ``K`` distinct names (default ``"0" … "K-1"``).
    grid, min_support
        Stage-1 threshold grid and minimum support (:func:`uq.risk.calibrate_risk`).
    class_conditional
        Calibrate stage 2 per class (Mondrian).
    objectness
        Shape ``(n,)``, in ``[0, 1]``: the detector's score that the object is there
        at all. Given, stage 1 thresholds ``objectness × max softmax`` (the artifact's
        ``score`` is then ``"objectness_x_max_prob"`` and certifying needs it too);
        default: the max softmax alone.
    top_label
        Calibrate only on the rows whose most probable class is this one
        (label-conditional): stage 1 then bounds the error of certified claims of that
        class, ``P(wrong | certified, top = top_label) ≤ α`` with probability ``1 - δ``,
        where the calibration over all rows bounds it only on average over classes. A
        rare class that is often confused (a person among many distractors) needs it.
        The model certifies only rows with that top class.
    now
        Creation time to record (default: the current UTC time).

    Returns
    -------
    TwoStage
    """
    p = check_probs(probs)
    n, k = p.shape
    names = check_class_names(class_names, k)
    y = check_labels(labels, n, k, allow_no_class=True)
    check_level(alpha, "alpha")
    eps = check_level(alpha if epsilon is None else epsilon, "epsilon")
    top = np.argmax(p, axis=1)
    if correct is None:
        ok = top == y  # never true for -1
    else:
        ok = check_correct(correct, n)
        check_no_class_incorrect(y, ok)
    score = SCORE_MAX_PROB if objectness is None else SCORE_OBJECTNESS_X_MAX_PROB
    if top_label is not None:
        if top_label not in names:
            raise CalibrationError(
                f"top_label {top_label!r} is not one of the classes {list(names)}"
            )
        if objectness is not None and np.shape(objectness) != (n,):
            raise CalibrationError(
                f"objectness has shape {np.shape(objectness)}; expected ({n},), one per row"
            )
        keep = top == names.index(top_label)
        if not keep.any():
            raise CalibrationError(f"no calibration row is most probably {top_label!r}")
        p, y, ok, top = p[keep], y[keep], ok[keep], top[keep]
        if objectness is not None:
            objectness = np.asarray(objectness, dtype=np.float64)[keep]
    conf = stage1_scores(p, objectness, score)
    risk = calibrate_risk(conf, ok, alpha=alpha, delta=delta, grid=grid, min_support=min_support)
    below = ~risk.retains(conf)
    real = y != NO_CLASS
    conformal = calibrate_conformal(
        p[below & real],
        y[below & real],
        epsilon=eps,
        class_conditional=class_conditional,
        n_classes=k,
    )
    stamp = datetime.now(UTC) if now is None else now
    if stamp.tzinfo is None:
        raise CalibrationError("now must be timezone-aware (e.g. datetime.now(UTC))")
    return TwoStage(
        class_names=names,
        risk=risk,
        conformal=conformal,
        data_sha256=data_sha256(p, y, ok),
        correct_source="argmax" if correct is None else "given",
        created_utc=stamp.astimezone(UTC),
        versions=library_versions(),
        n_no_class=int((~real).sum()),
        n_no_class_abstained=int((below & ~real).sum()),
        score=score,
        top_label=top_label,
    )
