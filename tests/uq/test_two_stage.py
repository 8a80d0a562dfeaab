"""The two-stage scheme as the mission controller uses it: calibrate, then certify."""

from __future__ import annotations

import math
from datetime import datetime

import numpy as np
import pytest

from coglance.errors import CalibrationError
from coglance.uq.conformal import calibrate_conformal
from coglance.uq.two_stage import Abstained, Certified, TwoStage, calibrate, data_sha256
from tests.uq.conftest import ALLOCATION, FIXED_TIME


def test_single_sample_gives_one_outcome_with_its_guarantee(cifar_model: TwoStage) -> None:
    lam = cifar_model.lambda_hat
    assert lam is not None
    sure = np.full(10, (1 - 0.95) / 9)
    sure[3] = 0.95
    out = cifar_model.certify(sure)
    assert isinstance(out, Certified)
    assert (out.index, out.label, out.confidence) == (3, "cat", 0.95)
    assert (out.alpha, out.delta, out.lambda_hat) == (0.2, 0.1, lam)
    assert out.is_certified

    unsure = np.full(10, 0.05)
    unsure[[1, 9]] = [0.35, 0.25]
    out = cifar_model.certify(unsure)
    assert isinstance(out, Abstained) and not out.is_certified
    assert out.top_index == 1 and out.top_label == "automobile" and out.confidence == 0.35
    assert out.epsilon == 0.2 and out.q_hat == cifar_model.conformal.q_hat
    assert out.set_labels == tuple(cifar_model.class_names[i] for i in out.set_indices)
    assert {1, 9} <= set(out.set_indices)


def test_batch_outcomes_follow_the_two_stages(cifar_model: TwoStage, cifar_scores) -> None:
    p, _ = cifar_scores
    test = p[4000:4600]
    outs = cifar_model.certify(test)
    assert isinstance(outs, list) and len(outs) == 600
    conf = test.max(axis=1)
    sets = cifar_model.conformal.sets(test)
    for row, out in enumerate(outs):
        if conf[row] >= cifar_model.lambda_hat:
            assert isinstance(out, Certified) and out.index == test[row].argmax()
        else:
            assert isinstance(out, Abstained)
            assert out.set_indices == tuple(np.flatnonzero(sets[row]))
    batch = cifar_model.certify_batch(test)
    assert np.array_equal(batch.certified, conf >= cifar_model.lambda_hat)
    assert (batch.sets[batch.certified].sum(axis=1) == 1).all()
    assert np.array_equal(batch.sets[~batch.certified], sets[~batch.certified])
    assert cifar_model.certify_one(test[0]) == outs[0]
    assert cifar_model.certify_many(test[:2]) == outs[:2]


def test_stage_two_is_calibrated_on_the_abstained_calibration_samples(
    cifar_model: TwoStage, cifar_scores
) -> None:
    p, y = cifar_scores
    below = p[:4000].max(axis=1) < cifar_model.lambda_hat
    assert cifar_model.conformal.n == below.sum() == cifar_model.risk.n_abstained
    ref = calibrate_conformal(p[:4000][below], y[:4000][below], epsilon=0.2)
    assert cifar_model.conformal.q_hat == ref.q_hat
    assert cifar_model.data_sha256 == data_sha256(
        p[:4000], y[:4000], p[:4000].argmax(1) == y[:4000]
    )


def test_explicit_correctness_flags_drive_stage_one(allocation_scores) -> None:
    p, y, correct = allocation_scores
    by_argmax = calibrate(p, y, alpha=0.15, delta=0.1, class_names=ALLOCATION, now=FIXED_TIME)
    by_flags = calibrate(
        p, y, correct, alpha=0.15, delta=0.1, class_names=ALLOCATION, now=FIXED_TIME
    )
    assert by_flags.correct_source == "given" and by_argmax.correct_source == "argmax"
    # Mask misses add errors, so certifying needs a higher threshold.
    assert by_flags.lambda_hat > by_argmax.lambda_hat
    keep = p.max(axis=1) >= by_flags.lambda_hat
    assert by_flags.risk.n_errors == (keep & ~correct).sum()
    out = by_flags.certify(p[np.argmax(p.max(axis=1))])
    assert isinstance(out, Certified) and out.label in ALLOCATION


def test_epsilon_defaults_to_alpha_and_class_conditional_sets(allocation_scores) -> None:
    p, y, _ = allocation_scores
    m = calibrate(p, y, alpha=0.15, delta=0.1, class_conditional=True, now=FIXED_TIME)
    assert m.epsilon == 0.15 and m.class_names == ("0", "1", "2")
    assert m.conformal.class_conditional
    low = p[p.max(axis=1) < m.lambda_hat][0]
    out = m.certify(low)
    assert isinstance(out, Abstained) and out.class_q_hat == m.conformal.class_q_hat


def test_nothing_certifies_then_everything_abstains_with_full_information() -> None:
    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.ones(3), size=300)
    y = rng.integers(0, 3, 300)
    m = calibrate(p, y, np.zeros(300, bool), alpha=0.1, delta=0.1, now=FIXED_TIME)
    assert not m.risk.certifies and m.lambda_hat is None
    assert m.conformal.n == 300
    outs = m.certify(p)
    assert all(isinstance(o, Abstained) and o.lambda_hat is None for o in outs)
    assert not m.certify_batch(p).certified.any()


def test_too_few_abstentions_give_full_sets() -> None:
    # 198 confident and right, 2 unsure and wrong: only the 2 abstain at α = 0.02,
    # and stage 2 cannot reach rank k = ⌈3 · 0.98⌉ = 3 with 2 scores.
    p = np.tile([0.9, 0.05, 0.05], (200, 1))
    p[:2] = [0.4, 0.35, 0.25]
    y = np.zeros(200, int)
    y[:2] = 1
    m = calibrate(p, y, alpha=0.02, delta=0.1, now=FIXED_TIME)
    assert m.lambda_hat == pytest.approx(0.401)
    assert m.conformal.n == 2 and math.isinf(m.conformal.q_hat)
    out = m.certify(np.array([0.4, 0.35, 0.25]))
    assert isinstance(out, Abstained) and out.set_indices == (0, 1, 2)


@pytest.mark.parametrize(
    ("probs", "match"),
    [
        (np.full(3, 1 / 3), "3 columns but the calibration has 10 classes"),
        (np.full((2, 10), 0.2), "row 0 sums to 2"),
        (np.r_[np.nan, np.full(9, 0.1)], "not finite"),
        (np.ones((2, 2, 10)) / 10, r"got shape \(2, 2, 10\)"),
    ],
)
def test_certify_refuses_malformed_scores(cifar_model: TwoStage, probs, match) -> None:
    with pytest.raises(CalibrationError, match=match):
        cifar_model.certify(probs)


def test_calibrate_validates_its_inputs(cifar_scores) -> None:
    p, y = cifar_scores
    with pytest.raises(CalibrationError, match="labels row 5 is 10"):
        calibrate(p[:100], np.r_[y[:5], 10, y[6:100]], alpha=0.2, delta=0.1)
    with pytest.raises(CalibrationError, match="distinct"):
        calibrate(p[:100], y[:100], alpha=0.2, delta=0.1, class_names=["a"] * 10)
    with pytest.raises(CalibrationError, match="epsilon"):
        calibrate(p[:100], y[:100], alpha=0.2, delta=0.1, epsilon=1.5)
    with pytest.raises(CalibrationError, match="timezone"):
        calibrate(p[:100], y[:100], alpha=0.2, delta=0.1, now=datetime(2025, 1, 1))
    with pytest.raises(CalibrationError, match="min_support"):
        calibrate(p[:10], y[:10], alpha=0.2, delta=0.1)
