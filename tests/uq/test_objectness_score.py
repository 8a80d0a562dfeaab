"""Stage 1 on objectness × max softmax: a detector's own score that something is there.

A false-positive mask can have a confident allocation softmax; its objectness is what
gives it away. Calibrating on the product (what a YOLO confidence is) lets the risk
stage certify real objects that the softmax alone cannot separate from false positives.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from coglance.errors import CalibrationError
from coglance.mission.cli import main
from coglance.uq.artifact import from_dict, load, save, to_dict
from coglance.uq.evaluation import evaluate
from coglance.uq.risk import calibrate_risk
from coglance.uq.scores import ScoresFileError, load_scores, save_scores
from coglance.uq.two_stage import Certified, calibrate
from tests.uq.conftest import ALLOCATION, FIXED_TIME


@pytest.fixture(scope="module")
def detections():
    """1500 real objects (high objectness) and 500 false positives whose allocation
    softmax is as peaked as the real ones' but whose objectness is low."""
    rng = np.random.default_rng(3)
    n, m = 1500, 500
    y = rng.choice(3, size=n, p=[0.33, 0.54, 0.13])
    logits = rng.normal(size=(n + m, 3))
    logits[np.arange(n), y] += rng.gamma(3.0, 1.2, n)
    logits[n + np.arange(m), rng.integers(0, 3, m)] += rng.gamma(3.0, 1.2, m)
    p = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    obj = np.concatenate([rng.uniform(0.6, 1.0, n), rng.uniform(0.3, 0.7, m)])
    labels = np.concatenate([y, np.full(m, -1)])
    flags = np.concatenate([p[:n].argmax(axis=1) == y, np.zeros(m, bool)])
    return p, labels, flags, obj


def test_the_product_certifies_where_the_softmax_alone_cannot(detections):
    p, y, ok, obj = detections
    plain = calibrate(p, y, ok, alpha=0.1, delta=0.1, class_names=ALLOCATION, now=FIXED_TIME)
    prod = calibrate(
        p, y, ok, alpha=0.1, delta=0.1, class_names=ALLOCATION, objectness=obj, now=FIXED_TIME
    )
    assert plain.score == "max_prob" and prod.score == "objectness_x_max_prob"
    # stage 1 is exactly the risk calibration of the product
    ref = calibrate_risk(obj * p.max(axis=1), ok, alpha=0.1, delta=0.1)
    assert prod.lambda_hat == ref.lambda_hat and prod.risk.n_retained == ref.n_retained
    assert prod.risk.n_retained > 2 * plain.risk.n_retained
    # both stay within the risk on the data they were calibrated on
    assert prod.risk.empirical_risk is not None and prod.risk.empirical_risk <= 0.1


def test_certifying_needs_the_objectness_the_calibration_used(detections):
    p, y, ok, obj = detections
    prod = calibrate(p, y, ok, alpha=0.1, delta=0.1, objectness=obj, now=FIXED_TIME)
    plain = calibrate(p, y, ok, alpha=0.1, delta=0.1, now=FIXED_TIME)
    with pytest.raises(CalibrationError, match="pass the objectness"):
        prod.certify_batch(p[:5])
    with pytest.raises(CalibrationError, match="pass no objectness"):
        plain.certify_batch(p[:5], obj[:5])
    with pytest.raises(CalibrationError, match="3 values for 5 rows"):
        prod.certify_batch(p[:5], obj[:3])
    with pytest.raises(CalibrationError, match=r"row 1 .*\[0, 1\]"):
        prod.certify_batch(p[:2], [0.5, 1.5])
    # the same row certifies or not depending on its objectness
    assert prod.lambda_hat is not None
    i = int(np.argmax(p.max(axis=1)))
    assert isinstance(prod.certify_one(p[i], 1.0), Certified)
    assert not isinstance(prod.certify_one(p[i], 0.0), Certified)


def test_the_score_survives_the_artifact_and_old_files_mean_max_prob(detections, tmp_path):
    p, y, ok, obj = detections
    prod = calibrate(p, y, ok, alpha=0.1, delta=0.1, objectness=obj, now=FIXED_TIME)
    back = load(save(prod, tmp_path / "a.json"))
    assert back.score == "objectness_x_max_prob" and back.lambda_hat == prod.lambda_hat
    d = to_dict(prod)
    del d["stage1"]["score"]
    assert from_dict(d).score == "max_prob"
    d["stage1"]["score"] = "sum"
    with pytest.raises(CalibrationError, match=r"stage1\.score"):
        from_dict(d)


def test_score_files_carry_the_objectness_by_name(detections, tmp_path):
    p, y, ok, obj = detections
    for suffix in (".npz", ".csv"):
        f = save_scores(tmp_path / f"s{suffix}", p, y, correct=ok, objectness=obj)
        assert load_scores(f).objectness is None  # read only when asked for
        s = load_scores(f, objectness="objectness")
        assert s.objectness is not None and np.allclose(s.objectness, obj)
        with pytest.raises(ScoresFileError, match="'score'"):
            load_scores(f, objectness="score")
    np.savez(tmp_path / "bad.npz", probs=p[:3], labels=y[:3], confidence=[0.2, 2.0, 0.3])
    bad_row = r"bad.npz: objectness row 1 is 2.0; confidences lie in \[0, 1\]"
    with pytest.raises(ScoresFileError, match=bad_row):
        load_scores(tmp_path / "bad.npz", objectness="confidence")


def test_calibrate_command_thresholds_the_product(detections, tmp_path, capsys):
    p, y, ok, obj = detections
    f = tmp_path / "scores.npz"
    np.savez(f, probs=p, labels=y, correct=ok, confidence=obj)
    out = tmp_path / "a.json"
    rc = main(
        [
            *("calibrate", str(f), "--alpha", "0.1", "--objectness", "confidence"),
            *("--out", str(out), "--test-fraction", "0.3", "--json"),
        ]
    )
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["stage1"]["score"] == "objectness_x_max_prob"
    model = load(out)
    assert model.score == "objectness_x_max_prob" and model.lambda_hat is not None
    # held-out rows evaluated with their objectness: the certified error is near α
    ev = evaluate(model, p[:600], y[:600], ok[:600], obj[:600])
    assert ev.n_certified > 0 and ev.certified_error is not None
    assert ev.certified_error <= 0.15
    rc = main(["calibrate", str(f), "--alpha", "0.1", "--objectness", "nope", "--out", str(out)])
    assert rc == 2
    assert "no array 'nope'" in capsys.readouterr().err
