"""Stage 2: split conformal prediction sets with the LAC score.

On calibration samples (in the two-stage scheme: those stage 1 abstains on) the
nonconformity score is ``S = 1 - f̂_y(x)`` of the true class ``y`` — the "LAC" score
of the conformal libraries (Sadinle, Lei & Wasserman 2019). With ``n`` scores,
``q̂`` is the ``k``-th smallest, ``k = ⌈(n + 1)(1 - ε)⌉`` (``+∞`` when ``k > n``), and

    Ĉ(x) = {y : f̂_y(x) ≥ 1 - q̂}

covers the true label with probability at least ``1 - ε`` (and at most
``1 - ε + 1/(n + 1)`` for continuous scores) over calibration and test draws
(Angelopoulos & Bates, "A Gentle Introduction to Conformal Prediction", 2022; the
paper's §UQ, stage 2). Membership is evaluated as ``1 - f̂_y(x) ≤ q̂``, the score's
own side of the inequality, so a calibration sample whose score *is* ``q̂`` is always
inside its set (``1 - (1 - p)`` need not round back to ``p``).

``class_conditional=True`` calibrates one ``q̂_y`` per class on the samples of that
class (Mondrian conformal prediction), which gives ``P(y ∈ Ĉ(x) | Y = y) ≥ 1 - ε``
for every class — what imbalanced label sets need (the paper's ``both`` is 13 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import numpy.typing as npt

from coglance.errors import CalibrationError
from coglance.uq.inputs import check_labels, check_level, check_probs

__all__ = [
    "ConformalCalibration",
    "calibrate_conformal",
    "conformal_quantile",
    "conformal_rank",
    "lac_scores",
]


def conformal_rank(n: int, epsilon: float) -> int:
    """``k = ⌈(n + 1)(1 - ε)⌉``, computed exactly.

    ``ε`` is taken as the decimal it prints as (``0.1`` is 1/10), so a product that is
    a whole number stays one: in floating point ``(n + 1)·(1 - ε)`` can land one ulp
    above an integer and make the set one rank too conservative.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise CalibrationError(f"n must be a non-negative integer, got {n!r}")
    eps = Fraction(repr(float(check_level(epsilon, "epsilon"))))
    prod = (int(n) + 1) * (1 - eps)
    return -((-prod.numerator) // prod.denominator)


def conformal_quantile(scores: npt.ArrayLike, epsilon: float) -> npt.NDArray[np.float64]:
    """The split-conformal quantile ``q̂`` of scores along the last axis.

    Parameters
    ----------
    scores
        Nonconformity scores, shape ``(..., n)`` (a leading batch axis computes many
        calibration sets at once).
    epsilon
        Target miscoverage, in (0, 1).

    Returns
    -------
    ndarray of float64, shape ``(...)``
        The ``k``-th smallest score with ``k = conformal_rank(n, ε)``; ``+∞`` if
        ``k > n``. Equals ``np.quantile(s, k / n, method="inverted_cdf")``.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim == 0:
        raise CalibrationError("scores must have at least one axis (..., n)")
    n = s.shape[-1]
    k = conformal_rank(n, epsilon)
    if k > n:
        return np.full(s.shape[:-1], np.inf)
    return np.partition(s, k - 1, axis=-1)[..., k - 1]


def lac_scores(probs: npt.ArrayLike, labels: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``1 - f̂_y(x)`` of the true class for each row; shapes ``(n, K)``, ``(n,)`` → ``(n,)``."""
    p = np.asarray(probs, dtype=np.float64)
    y = np.asarray(labels, dtype=np.int64)
    return 1.0 - np.take_along_axis(p, y[:, None], axis=1)[:, 0]


@dataclass(frozen=True, kw_only=True)
class ConformalCalibration:
    """A calibrated stage 2.

    Attributes
    ----------
    epsilon
        Target miscoverage.
    n_classes
        ``K``.
    n
        Calibration scores used (all classes).
    rank_k
        ``⌈(n + 1)(1 - ε)⌉``.
    q_hat
        The marginal quantile (``math.inf`` when ``rank_k > n``: every set is full).
    class_conditional
        Whether sets use the per-class thresholds below instead of ``q_hat``.
    class_n, class_rank_k, class_q_hat
        Per class ``y`` (Mondrian): samples with label ``y``, their rank and quantile
        (``math.inf`` for a class with too few samples); ``None`` when marginal.
    """

    epsilon: float
    n_classes: int
    n: int
    rank_k: int
    q_hat: float
    class_conditional: bool = False
    class_n: tuple[int, ...] | None = None
    class_rank_k: tuple[int, ...] | None = None
    class_q_hat: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        check_level(self.epsilon, "epsilon")
        if self.rank_k != conformal_rank(self.n, self.epsilon):
            raise CalibrationError(
                f"rank_k={self.rank_k} does not match n={self.n}, epsilon={self.epsilon} "
                f"(expected {conformal_rank(self.n, self.epsilon)})"
            )
        if (self.rank_k > self.n) != math.isinf(self.q_hat):
            raise CalibrationError(
                f"q_hat={self.q_hat} is inconsistent with rank_k={self.rank_k}, n={self.n}: "
                "q_hat is +inf exactly when rank_k > n"
            )
        per_class = (self.class_n, self.class_rank_k, self.class_q_hat)
        if self.class_conditional:
            if any(v is None or len(v) != self.n_classes for v in per_class):
                raise CalibrationError(
                    f"a class-conditional calibration needs class_n, class_rank_k and "
                    f"class_q_hat with {self.n_classes} entries each"
                )
            assert self.class_n is not None and self.class_rank_k is not None
            assert self.class_q_hat is not None
            for y, (ny, ky, qy) in enumerate(
                zip(self.class_n, self.class_rank_k, self.class_q_hat, strict=True)
            ):
                if ky != conformal_rank(ny, self.epsilon) or (ky > ny) != math.isinf(qy):
                    raise CalibrationError(
                        f"class {y}: rank_k={ky}, q_hat={qy} inconsistent with n={ny}"
                    )
            if sum(self.class_n) != self.n:
                raise CalibrationError(f"class_n sums to {sum(self.class_n)}, not n={self.n}")
        elif any(v is not None for v in per_class):
            raise CalibrationError("per-class quantiles given but class_conditional is False")

    @property
    def thresholds(self) -> npt.NDArray[np.float64]:
        """The quantile each class is tested against, shape ``(K,)``."""
        if self.class_conditional:
            assert self.class_q_hat is not None
            return np.array(self.class_q_hat, dtype=np.float64)
        return np.full(self.n_classes, self.q_hat)

    def sets(self, probs: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Prediction sets as a membership mask, shape ``(m, K)``: ``1 - f̂_y ≤ q̂_y``."""
        p = check_probs(
            np.atleast_2d(np.asarray(probs, dtype=np.float64)), n_classes=self.n_classes
        )
        return (1.0 - p) <= self.thresholds[None, :]


def calibrate_conformal(
    probs: npt.ArrayLike,
    labels: npt.ArrayLike,
    *,
    epsilon: float,
    class_conditional: bool = False,
    n_classes: int | None = None,
) -> ConformalCalibration:
    """Calibrate split conformal sets on ``(probs, labels)``.

    Parameters
    ----------
    probs
        Softmax outputs, shape ``(n, K)``; ``n = 0`` is allowed (then ``q̂ = +∞``)
        when ``n_classes`` is given.
    labels
        True class indices, shape ``(n,)``.
    epsilon
        Target miscoverage, in (0, 1).
    class_conditional
        Calibrate one quantile per class (Mondrian) instead of one for all.
    n_classes
        ``K``, needed only when ``probs`` is empty.
    """
    epsilon = check_level(epsilon, "epsilon")
    p_in = np.asarray(probs, dtype=np.float64)
    if p_in.size == 0:
        if n_classes is None:
            n_classes = p_in.shape[1] if p_in.ndim == 2 else None
        if n_classes is None or n_classes < 2:
            raise CalibrationError("empty calibration set: give n_classes (>= 2)")
        p = np.zeros((0, n_classes))
    else:
        p = check_probs(p_in, n_classes=n_classes)
    k_classes = p.shape[1]
    y = check_labels(labels, p.shape[0], k_classes)
    scores = lac_scores(p, y)
    n = int(scores.size)
    q = float(conformal_quantile(scores, epsilon))
    if not class_conditional:
        return ConformalCalibration(
            epsilon=epsilon, n_classes=k_classes, n=n, rank_k=conformal_rank(n, epsilon), q_hat=q
        )
    class_n: list[int] = []
    class_k: list[int] = []
    class_q: list[float] = []
    for c in range(k_classes):
        s_c = scores[y == c]
        class_n.append(int(s_c.size))
        class_k.append(conformal_rank(int(s_c.size), epsilon))
        class_q.append(float(conformal_quantile(s_c, epsilon)))
    return ConformalCalibration(
        epsilon=epsilon,
        n_classes=k_classes,
        n=n,
        rank_k=conformal_rank(n, epsilon),
        q_hat=q,
        class_conditional=True,
        class_n=tuple(class_n),
        class_rank_k=tuple(class_k),
        class_q_hat=tuple(class_q),
    )
