"""Samples with no true class (label -1): errors in stage 1, outside stage 2 and coverage.

This is how a false-positive occlusion mask or person box enters a calibration: it has
a softmax but nothing real to be right about.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coglance.errors import CalibrationError
from coglance.mission.cli import main
from coglance.uq.artifact import ArtifactError, from_dict, load, save, to_dict
from coglance.uq.conformal import calibrate_conformal
from coglance.uq.evaluation import evaluate
from coglance.uq.risk import calibrate_risk
from coglance.uq.scores import load_scores, save_scores
from coglance.uq.two_stage import calibrate
from tests.uq.conftest import ALLOCATION, FIXED_TIME


@pytest.fixture(scope="module")
def with_false_positives():
    """2000 allocation-like scores of real objects (a fairly accurate model) plus 300
    false positives (label -1), 40 of them over-confident; shuffled."""
    rng = np.random.default_rng(7)
    n = 2000
    y = rng.choice(3, size=n, p=[0.322, 0.547, 0.131])
    logits = rng.normal(size=(n, 3))
    logits[np.arange(n), y] += rng.gamma(3.0, 1.2, n)
    p = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    fp = rng.dirichlet([0.6, 0.6, 0.6], size=300)
    peak = rng.uniform(0.9, 0.999, 40)
    fp[:40] = ((1 - peak) / 2)[:, None]
    fp[np.arange(40), rng.integers(0, 3, 40)] = peak
    probs = np.vstack([p, fp])
    labels = np.concatenate([y, np.full(300, -1)])
    flags = np.concatenate([p.argmax(axis=1) == y, np.zeros(300, bool)])
    order = rng.permutation(n + 300)
    return probs[order], labels[order], flags[order]


def test_stage1_counts_no_class_as_errors_and_stage2_leaves_them_out(with_false_positives):
    p, y, ok = with_false_positives
    m = calibrate(p, y, ok, alpha=0.15, delta=0.1, class_names=ALLOCATION, now=FIXED_TIME)
    conf = p.max(axis=1)
    # Stage 1 is exactly the risk calibration of the flags (-1 rows are errors) ...
    ref = calibrate_risk(conf, ok, alpha=0.15, delta=0.1)
    assert m.lambda_hat == ref.lambda_hat and m.risk.n_errors == ref.n_errors
    assert m.lambda_hat is not None
    # ... and the false positives cost something: without them the threshold is lower.
    real = y >= 0
    clean = calibrate(p[real], y[real], ok[real], alpha=0.15, delta=0.1)
    assert clean.lambda_hat is not None and clean.lambda_hat < m.lambda_hat
    # Stage 2 is calibrated on the abstained samples that have a true class only.
    below = conf < m.lambda_hat
    cp = calibrate_conformal(p[below & real], y[below & real], epsilon=0.15)
    assert m.conformal.n == cp.n and m.conformal.q_hat == cp.q_hat
    assert m.n_no_class == 300
    assert m.n_no_class_abstained == int((below & ~real).sum()) > 0
    assert m.conformal.n + m.n_no_class_abstained == m.risk.n_abstained


def test_without_flags_a_no_class_sample_is_never_correct(with_false_positives):
    p, y, _ = with_false_positives
    m = calibrate(p, y, alpha=0.2, delta=0.1)
    top = p.argmax(axis=1)
    ref = calibrate_risk(p.max(axis=1), (top == y) & (y >= 0), alpha=0.2, delta=0.1)
    assert m.lambda_hat == ref.lambda_hat and m.correct_source == "argmax"


def test_no_class_cannot_be_flagged_correct_and_other_negatives_are_refused():
    p = np.tile([0.8, 0.1, 0.1], (40, 1))
    y = np.zeros(40, int)
    ok = np.ones(40, bool)
    y[5] = -1
    with pytest.raises(CalibrationError, match=r"correct row 5 is true but its label is -1"):
        calibrate(p, y, ok, alpha=0.2, delta=0.1)
    y[5] = -2
    with pytest.raises(CalibrationError, match=r"labels row 5 is -2.*or -1 \(no true class\)"):
        calibrate(p, y, alpha=0.2, delta=0.1)


def test_evaluation_counts_certified_no_class_as_errors_and_skips_them_in_coverage(
    with_false_positives,
):
    p, y, ok = with_false_positives
    m = calibrate(p[::2], y[::2], ok[::2], alpha=0.15, delta=0.1, class_names=ALLOCATION)
    e = evaluate(m, p[1::2], y[1::2], ok[1::2])
    yt, pt, okt = y[1::2], p[1::2], ok[1::2]
    batch = m.certify_batch(pt)
    assert e.n_no_class == int((yt == -1).sum())
    assert e.n_no_class_certified == int(((yt == -1) & batch.certified).sum()) > 0
    assert e.certified_error == pytest.approx(1 - okt[batch.certified].mean())
    keep = ~batch.certified & (yt >= 0)
    covered = batch.sets[np.flatnonzero(keep), yt[keep]]
    assert e.coverage == pytest.approx(covered.mean())
    assert sum(b.n for b in e.per_class) == len(yt) - e.n_no_class


def test_artifact_round_trip_and_consistency_checks(with_false_positives, tmp_path: Path):
    p, y, ok = with_false_positives
    m = calibrate(p, y, ok, alpha=0.15, delta=0.1, class_names=ALLOCATION, now=FIXED_TIME)
    path = save(m, tmp_path / "a.json")
    d = json.loads(path.read_text())
    assert d["schema_version"] == 2
    assert d["data"]["n_no_class"] == 300
    assert d["stage2"]["n_no_class"] + d["stage2"]["n"] == d["stage1"]["n_abstained"]
    again = load(path, class_names=ALLOCATION)
    assert to_dict(again) == to_dict(m)
    bad = json.loads(path.read_text())
    bad["stage2"]["n_no_class"] += 1
    with pytest.raises(ArtifactError, match="stage2"):
        from_dict(bad)


def test_schema_1_artifacts_still_load(with_false_positives, tmp_path: Path):
    p, y, ok = with_false_positives
    real = y >= 0
    p, y, ok = p[real], y[real], ok[real]
    m = calibrate(p, y, ok, alpha=0.15, delta=0.1, class_names=ALLOCATION, now=FIXED_TIME)
    d = to_dict(m)
    d["schema_version"] = 1
    del d["data"]["n_no_class"], d["stage2"]["n_no_class"]
    old = from_dict(d)
    assert old.n_no_class == 0 and old.lambda_hat == m.lambda_hat


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_score_files_carry_no_class_labels(with_false_positives, tmp_path: Path, suffix: str):
    p, y, ok = with_false_positives
    path = save_scores(tmp_path / f"s{suffix}", p, y, class_names=ALLOCATION, correct=ok)
    s = load_scores(path)
    assert (s.labels == -1).sum() == 300 and np.array_equal(s.correct, ok)
    bad = ok.copy()
    bad[np.flatnonzero(y == -1)[0]] = True
    with pytest.raises(CalibrationError, match="label is -1"):
        save_scores(tmp_path / f"t{suffix}", p, y, class_names=ALLOCATION, correct=bad)


def test_cli_calibrates_and_reports_no_class_samples(with_false_positives, tmp_path, capsys):
    p, y, ok = with_false_positives
    scores = save_scores(tmp_path / "s.npz", p, y, class_names=ALLOCATION, correct=ok)
    out = tmp_path / "cal.json"
    rc = main(
        [
            "calibrate",
            str(scores),
            "--alpha",
            "0.15",
            "--out",
            str(out),
            "--test-fraction",
            "0.4",
            "--report",
            str(tmp_path / "rep"),
            "--json",
        ]
    )
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert 0 < s["n_no_class"] < 300 and 0 < s["test"]["n_no_class"] < 300
    assert s["n_no_class"] + s["test"]["n_no_class"] == 300
    md = (tmp_path / "rep" / "report.md").read_text()
    assert f"| Samples with no true class (label −1, always errors) | {s['n_no_class']} |" in md
