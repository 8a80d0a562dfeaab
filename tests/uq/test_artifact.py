"""Calibration artifacts: exact round trip, and clear refusals of bad files."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from coglance.errors import CalibrationError
from coglance.uq.artifact import SCHEMA_VERSION, ArtifactError, from_dict, load, save, to_dict
from coglance.uq.two_stage import TwoStage, calibrate
from tests.uq.conftest import ALLOCATION, FIXED_TIME


def test_round_trip_is_exact(cifar_model: TwoStage, cifar_scores, tmp_path: Path) -> None:
    path = save(cifar_model, tmp_path / "sub" / "cifar.json")
    again = load(path, class_names=cifar_model.class_names)
    assert to_dict(again) == to_dict(cifar_model)
    p, _ = cifar_scores
    a, b = cifar_model.certify_batch(p[4000:]), again.certify_batch(p[4000:])
    assert np.array_equal(a.certified, b.certified) and np.array_equal(a.sets, b.sets)
    assert again.certify(p[4001]) == cifar_model.certify(p[4001])
    assert again.created_utc == FIXED_TIME


def test_file_has_the_documented_fields(cifar_model: TwoStage, tmp_path: Path) -> None:
    d = json.loads(save(cifar_model, tmp_path / "a.json").read_text())
    s1, s2 = d["stage1"], d["stage2"]
    assert s1["lambda_hat"] == cifar_model.lambda_hat
    assert s1["empirical_risk"] == cifar_model.risk.empirical_risk
    assert s1["risk_upper_bound"] == cifar_model.risk.risk_upper_bound
    assert s1["n_retained"] + s1["n_abstained"] == d["data"]["n"] == 4000
    assert s2["q_hat"] == cifar_model.conformal.q_hat and s2["n"] == s1["n_abstained"]
    assert (s1["alpha"], s1["delta"], s2["epsilon"]) == (0.2, 0.1, 0.2)
    assert len(s1["curve"]["grid"]) == 1001
    assert d["class_names"][3] == "cat" and len(d["data"]["sha256"]) == 64
    assert d["created_utc"] == "2025-03-01T12:00:00Z"
    assert d["schema_version"] == SCHEMA_VERSION and "numpy" in d["versions"]


def test_infinite_quantile_is_null_and_comes_back_infinite(tmp_path: Path) -> None:
    p = np.tile([0.9, 0.05, 0.05], (200, 1))
    p[:2] = [0.4, 0.35, 0.25]
    y = np.zeros(200, int)
    y[:2] = 1
    m = calibrate(p, y, alpha=0.02, delta=0.1, class_names=ALLOCATION, now=FIXED_TIME)
    assert math.isinf(m.conformal.q_hat)
    path = save(m, tmp_path / "inf.json")
    assert json.loads(path.read_text())["stage2"]["q_hat"] is None
    assert math.isinf(load(path).conformal.q_hat)


def test_no_threshold_round_trips_as_nulls(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.ones(3), size=100)
    m = calibrate(p, rng.integers(0, 3, 100), np.zeros(100, bool), alpha=0.1, delta=0.1)
    d = json.loads(save(m, tmp_path / "none.json").read_text())
    assert d["stage1"]["lambda_hat"] is None and d["stage1"]["certifies"] is False
    assert load(tmp_path / "none.json").lambda_hat is None


def test_class_conditional_round_trip(allocation_scores, tmp_path: Path) -> None:
    p, y, correct = allocation_scores
    m = calibrate(
        p, y, correct, alpha=0.15, delta=0.1, class_names=ALLOCATION, class_conditional=True
    )
    again = load(save(m, tmp_path / "m.json"), class_names=list(ALLOCATION))
    assert again.conformal.class_q_hat == m.conformal.class_q_hat
    assert again.correct_source == "given"


@pytest.fixture
def doc(cifar_model: TwoStage) -> dict:
    return copy.deepcopy(to_dict(cifar_model))


def _write(tmp_path: Path, d: dict) -> Path:
    path = tmp_path / "art.json"
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize(
    ("edit", "field", "match"),
    [
        (lambda d: d["stage1"].pop("lambda_hat"), "stage1.lambda_hat", "missing field"),
        (lambda d: d.pop("stage2"), "stage2", "missing field"),
        (lambda d: d.update(schema_version=SCHEMA_VERSION + 1), "schema_version", "newer"),
        (lambda d: d.update(format="something-else"), "format", "not a Co-GLANCE"),
        (lambda d: d["stage1"].update(lambda_hat=0.5), "stage1.lambda_hat", "edited or is corrupt"),
        (lambda d: d["stage1"].update(n_retained=1), "stage1.n_retained", "edited or is corrupt"),
        (lambda d: d["stage1"].update(alpha=0.3), "stage1.lambda_hat", "edited or is corrupt"),
        (lambda d: d["stage1"].update(alpha="0.2"), "stage1.alpha", "finite number"),
        (lambda d: d["stage2"].update(q_hat=None), "stage2", "q_hat"),
        (lambda d: d["stage2"].update(rank_k=5), "stage2", "rank_k"),
        (lambda d: d["stage2"].update(n=10, rank_k=9), "stage2", "same calibration set"),
        (lambda d: d["stage1"]["curve"]["n_errors"].reverse(), "stage1.curve", "non-increasing"),
        (lambda d: d["stage1"]["curve"]["grid"].pop(), "stage1.curve", "same length"),
        (lambda d: d["data"].update(sha256="xyz"), "data.sha256", "hex"),
        (lambda d: d.update(class_names=["a", "a"]), "class_names", "distinct"),
        (lambda d: d.update(created_utc="yesterday"), "created_utc", "ISO 8601"),
    ],
)
def test_corrupt_artifacts_are_refused_naming_the_field(
    doc: dict, tmp_path: Path, edit, field: str, match: str
) -> None:
    edit(doc)
    path = _write(tmp_path, doc)
    with pytest.raises(ArtifactError, match=match) as info:
        load(path)
    assert info.value.field == field
    assert str(path) in str(info.value)
    assert isinstance(info.value, CalibrationError)


def test_mismatched_class_names_are_refused(cifar_model: TwoStage, tmp_path: Path) -> None:
    path = save(cifar_model, tmp_path / "c.json")
    with pytest.raises(ArtifactError, match="model predicts") as info:
        load(path, class_names=ALLOCATION)
    assert info.value.field == "class_names"
    reordered = list(cifar_model.class_names)[::-1]
    with pytest.raises(ArtifactError, match="same order"):
        load(path, class_names=reordered)


def test_unreadable_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ArtifactError, match="cannot read"):
        load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "coglance-uq-calibration",')
    with pytest.raises(ArtifactError, match="not valid JSON"):
        load(bad)
    with pytest.raises(ArtifactError, match="JSON object"):
        from_dict([1, 2, 3])
