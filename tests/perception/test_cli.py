"""``coglance train / eval / export`` through the CLI entry point."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coglance.mission.cli import main
from coglance.perception.training.trainer import TrainResult


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_eval_json_and_calibration_scores(
    capsys: pytest.CaptureFixture[str], trained_occ: TrainResult, occ_data: Path, tmp_path: Path
) -> None:
    npz = tmp_path / "scores.npz"
    code, out, _ = run(
        capsys,
        "eval",
        "--model",
        str(trained_occ.best),
        "--data",
        str(occ_data),
        "--json",
        "--export-scores",
        str(npz),
    )
    assert code == 0
    r = json.loads(out)
    assert r["task"] == "occlusion" and r["split"] == "test" and r["images"] == 16
    for key in ("precision", "recall", "f1", "allocation_accuracy"):
        assert 0.0 <= r[key] <= 1.0
    assert set(r["per_class"]) == {"ground", "either", "both"}
    # What `coglance calibrate` reads: probs (n, K) rows summing to 1, int labels 0..K-1,
    # -1 for every prediction that matched no true mask (one unit per prediction).
    d = np.load(npz)
    n = r["scores_units"]
    assert n == r["n_predictions"] and d["probs"].shape == (n, 3)
    assert np.allclose(d["probs"].sum(1), 1.0)
    assert d["labels"].dtype.kind == "i" and set(d["labels"]) <= {-1, 0, 1, 2}
    assert (d["labels"] == -1).sum() == r["n_predictions"] - r["n_matched"]
    assert r["score_units_no_true_class"] == r["n_predictions"] - r["n_matched"]
    assert d["correct"].dtype == bool and d["class_names"].tolist() == ["ground", "either", "both"]
    # "correct" = matched mask and right label: exactly the matched, right-labelled count.
    assert d["correct"].sum() == round(r["n_matched"] * r["allocation_accuracy"])
    assert not d["correct"][d["labels"] == -1].any()


def test_export_then_eval_the_onnx_on_coco_gives_the_same_numbers(
    capsys: pytest.CaptureFixture[str], trained_occ: TrainResult, occ_data: Path, tmp_path: Path
) -> None:
    onnx_path = tmp_path / "m.onnx"
    code, out, _ = run(
        capsys, "export", "--model", str(trained_occ.best), "--onnx", str(onnx_path), "--json"
    )
    assert code == 0 and json.loads(out)["onnx"] == str(onnx_path)
    _, pt, _ = run(
        capsys, "eval", "--model", str(trained_occ.best), "--data", str(occ_data), "--json"
    )
    coco = occ_data / "annotations" / "instances_test.json"
    _, ox, _ = run(
        capsys, "eval", "--model", str(onnx_path), "--data", str(coco), "--json", "--threads", "1"
    )
    a, b = json.loads(pt), json.loads(ox)
    for key in ("precision", "recall", "f1", "allocation_accuracy", "n_matched"):
        assert a[key] == pytest.approx(b[key])


def test_eval_detector_text_shows_views(
    capsys: pytest.CaptureFixture[str], trained_det: TrainResult, det_data: Path
) -> None:
    code, out, _ = run(
        capsys, "eval", "--model", str(trained_det.best), "--data", str(det_data), "--conf", "0.1"
    )
    assert code == 0
    assert "view aerial" in out and "view ground" in out and "person" in out and "accuracy" in out


def test_train_and_resume_from_the_command_line(
    capsys: pytest.CaptureFixture[str], occ_data: Path, tmp_path: Path
) -> None:
    out_dir = tmp_path / "run"
    common = ("--out", str(out_dir), "--arch", "tiny", "--threads", "1", "--no-progress")
    code, out, _ = run(
        capsys,
        "train",
        "occlusion",
        "--data",
        str(occ_data),
        "--epochs",
        "1",
        "--imgsz",
        "128x96",
        "--batch",
        "16",
        *common,
    )
    assert code == 0 and "best epoch 1" in out
    code, out, _ = run(capsys, "train", "occlusion", "--resume", "--epochs", "2", *common)
    assert code == 0
    assert len((out_dir / "metrics.csv").read_text().strip().splitlines()) == 3  # header + 2
    cfg = json.loads((out_dir / "config.json").read_text())
    assert cfg["imgsz"] == [128, 96] and cfg["epochs"] == 2 and cfg["batch"] == 16


def test_user_errors_are_one_line_and_status_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, _, err = run(
        capsys, "eval", "--model", str(tmp_path / "none.onnx"), "--data", str(tmp_path)
    )
    assert code == 2 and err.startswith("coglance: error: ") and len(err.strip().splitlines()) == 1
    code, _, err = run(capsys, "train", "detector", "--out", str(tmp_path / "r"))
    assert code == 2 and "--data is required" in err
    code, _, err = run(
        capsys, "export", "--model", str(tmp_path / "x.pt"), "--onnx", str(tmp_path / "x.onnx")
    )
    assert code == 2 and "no such checkpoint" in err
