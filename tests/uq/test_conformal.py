"""Stage 2: split conformal quantile and sets, against independent implementations."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from coglance.errors import CalibrationError
from coglance.uq.conformal import (
    ConformalCalibration,
    calibrate_conformal,
    conformal_quantile,
    conformal_rank,
    lac_scores,
)
from coglance.uq.synthetic import cifar_like


def _reference(cal_p, cal_y, test_p, eps):
    """Straightforward split conformal: sort, take the k-th smallest, threshold."""
    n = len(cal_y)
    scores = sorted(1.0 - cal_p[i][cal_y[i]] for i in range(n))
    target = (n + 1) * (1 - Fraction(str(eps)))
    k = 1
    while k < target:
        k += 1
    q = math.inf if k > n else scores[k - 1]
    sets = [[1.0 - row[y] <= q for y in range(len(row))] for row in test_p]
    return q, np.array(sets)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("n", "eps"), [(50, 0.1), (500, 0.2), (1999, 0.05), (30, 0.3)])
def test_quantile_sets_and_coverage_equal_a_plain_implementation(seed, n, eps) -> None:
    p, y = cifar_like(n + 800, seed=seed)
    cal = calibrate_conformal(p[:n], y[:n], epsilon=eps)
    q_ref, sets_ref = _reference(p[:n].tolist(), y[:n].tolist(), p[n:].tolist(), eps)
    assert cal.q_hat == q_ref
    sets = cal.sets(p[n:])
    assert np.array_equal(sets, sets_ref)
    cover = sets[np.arange(800), y[n:]]
    assert cover.mean() == sets_ref[np.arange(800), y[n:]].mean()


def test_quantile_is_numpy_inverted_cdf_not_higher() -> None:
    rng = np.random.default_rng(0)
    for n, eps in [(100, 0.1), (257, 0.2), (1000, 0.15)]:
        s = rng.random(n)
        k = conformal_rank(n, eps)
        q = float(conformal_quantile(s, eps))
        assert q == np.quantile(s, k / n, method="inverted_cdf") == np.sort(s)[k - 1]
        # method="higher" takes the next order statistic: one step too conservative.
        assert np.quantile(s, k / n, method="higher") == np.sort(s)[k]


def test_rank_is_exact_where_floating_point_is_not() -> None:
    # (9 + 1) * (1 - 0.7) is 3.0000000000000004 in floating point; the rank is 3.
    assert math.ceil((9 + 1) * (1 - 0.7)) == 4
    assert conformal_rank(9, 0.7) == 3
    assert conformal_rank(99, 0.1) == 90
    assert conformal_rank(100, 0.1) == 91
    assert conformal_rank(0, 0.2) == 1


def test_too_few_samples_give_the_full_set() -> None:
    p, y = cifar_like(10, seed=0)
    cal = calibrate_conformal(p[:3], y[:3], epsilon=0.1)  # k = ceil(4 * 0.9) = 4 > 3
    assert cal.rank_k == 4 and math.isinf(cal.q_hat)
    assert cal.sets(p).all()
    empty = calibrate_conformal(np.zeros((0, 10)), np.zeros(0, int), epsilon=0.2, n_classes=10)
    assert empty.n == 0 and math.isinf(empty.q_hat)


def test_each_calibration_sample_is_in_its_own_set_at_the_quantile() -> None:
    p, y = cifar_like(700, seed=4)
    cal = calibrate_conformal(p, y, epsilon=0.2)
    covered = cal.sets(p)[np.arange(700), y]
    # No ties among continuous scores: exactly the k smallest are covered.
    assert covered.sum() == cal.rank_k
    assert covered[np.argmin(np.abs(lac_scores(p, y) - cal.q_hat))]


def test_batch_quantile_equals_row_by_row() -> None:
    s = np.random.default_rng(1).random((6, 301))
    q = conformal_quantile(s, 0.1)
    assert q.shape == (6,)
    assert all(q[i] == conformal_quantile(s[i], 0.1) for i in range(6))


def test_mondrian_calibrates_each_class_on_its_own_samples() -> None:
    p, y = cifar_like(3000, seed=5)
    cal = calibrate_conformal(p, y, epsilon=0.1, class_conditional=True)
    assert cal.class_conditional and cal.class_n is not None and cal.class_q_hat is not None
    for c in range(10):
        mine = y == c
        assert cal.class_n[c] == mine.sum()
        assert cal.class_q_hat[c] == calibrate_conformal(p[mine], y[mine], epsilon=0.1).q_hat
    sets = cal.sets(p)
    assert np.array_equal(sets, (1 - p) <= np.array(cal.class_q_hat)[None, :])
    # Per-class coverage on the calibration set is at least the rank fraction.
    for c in range(10):
        mine = y == c
        assert sets[mine, c].mean() >= cal.class_rank_k[c] / cal.class_n[c]


def test_mondrian_class_without_samples_is_always_in_the_set() -> None:
    p, y = cifar_like(500, seed=6)
    keep = y != 3
    cal = calibrate_conformal(p[keep], y[keep], epsilon=0.1, class_conditional=True)
    assert cal.class_n[3] == 0 and math.isinf(cal.class_q_hat[3])
    assert cal.sets(p)[:, 3].all()


def test_calibration_object_checks_its_own_consistency() -> None:
    with pytest.raises(CalibrationError, match="rank_k"):
        ConformalCalibration(epsilon=0.1, n_classes=3, n=10, rank_k=9, q_hat=0.5)
    with pytest.raises(CalibrationError, match="inf"):
        ConformalCalibration(epsilon=0.1, n_classes=3, n=10, rank_k=10, q_hat=math.inf)


def test_sets_refuse_the_wrong_number_of_classes() -> None:
    p, y = cifar_like(100, seed=0)
    cal = calibrate_conformal(p, y, epsilon=0.1)
    with pytest.raises(CalibrationError, match="10 classes"):
        cal.sets(np.full((2, 3), 1 / 3))


def test_agrees_exactly_with_mapie_split_conformal_lac() -> None:
    pytest.importorskip("mapie")
    from mapie.classification import SplitConformalClassifier
    from sklearn.base import BaseEstimator, ClassifierMixin

    p, y = cifar_like(4000, seed=11)

    class Lookup(ClassifierMixin, BaseEstimator):  # a "prefit model": row index -> scores
        def __init__(self, table=None):
            self.table = table

        def fit(self, x, y=None):
            self.classes_ = np.arange(self.table.shape[1])
            self.n_features_in_ = 1
            return self

        def predict_proba(self, x):
            return self.table[np.asarray(x)[:, 0].astype(int)]

        def predict(self, x):
            return self.classes_[self.predict_proba(x).argmax(axis=1)]

    x = np.arange(4000)[:, None]
    est = Lookup(p).fit(x)
    for n, eps in [(1000, 0.1), (1500, 0.2), (777, 0.05)]:
        mapie = SplitConformalClassifier(
            estimator=est, confidence_level=1 - eps, conformity_score="lac", prefit=True
        )
        mapie.conformalize(x[:n], y[:n])
        _, mapie_sets = mapie.predict_set(x[n:])
        ours = calibrate_conformal(p[:n], y[:n], epsilon=eps)
        q_mapie = float(mapie._mapie_classifier.conformity_score_function_.quantiles_[0])
        assert ours.q_hat == q_mapie
        assert np.array_equal(ours.sets(p[n:]), mapie_sets[:, :, 0])
