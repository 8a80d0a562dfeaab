"""``coglance calibrate`` end to end on score files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coglance.mission.cli import main
from coglance.uq.artifact import load
from coglance.uq.scores import save_scores
from coglance.uq.synthetic import CIFAR10_CLASSES, cifar_like


@pytest.fixture(scope="module")
def scores_npz(tmp_path_factory) -> Path:
    p, y = cifar_like(3000, seed=3)
    return save_scores(tmp_path_factory.mktemp("s") / "s.npz", p, y, class_names=CIFAR10_CLASSES)


def test_calibrate_writes_artifact_report_and_json(
    scores_npz: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "cal.json"
    rc = main(
        [
            "calibrate",
            str(scores_npz),
            "--alpha",
            "0.2",
            "--delta",
            "0.1",
            "--epsilon",
            "0.2",
            "--out",
            str(out),
            "--report",
            str(tmp_path / "rep"),
            "--test-fraction",
            "0.5",
            "--seed",
            "1",
            "--json",
        ]
    )
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    model = load(out, class_names=CIFAR10_CLASSES)
    assert s["n_calibration"] == 1500 and s["test"]["n"] == 1500
    assert s["stage1"]["lambda_hat"] == model.lambda_hat
    assert s["stage2"]["q_hat"] == model.conformal.q_hat
    assert (tmp_path / "rep" / "report.md").exists() and (tmp_path / "rep" / "risk.png").exists()


def test_text_output_and_options(scores_npz: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "c.json"
    rc = main(
        [
            "calibrate",
            str(scores_npz),
            "--alpha",
            "0.25",
            "--out",
            str(out),
            "--unique-grid",
            "--class-conditional",
            "--min-support",
            "40",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "calibrated 10 classes on 3000 samples" in text and "(per class)" in text
    m = load(out)
    assert m.risk.grid_kind == "unique" and m.risk.min_support == 40 and m.epsilon == 0.25
    assert m.conformal.class_conditional


def test_csv_input_with_correct_flags(tmp_path: Path, capsys) -> None:
    p, y = cifar_like(400, seed=1, n_classes=3)
    correct = (p.argmax(1) == y) & (np.arange(400) % 10 != 0)
    path = save_scores(
        tmp_path / "a.csv", p, y, class_names=("ground", "either", "both"), correct=correct
    )
    assert main(["calibrate", str(path), "--alpha", "0.3", "--out", str(tmp_path / "a.json")]) == 0
    m = load(tmp_path / "a.json", class_names=["ground", "either", "both"])
    assert m.correct_source == "given"


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("p_0,p_1,label\n0.5,0.5,0\n0.4,0.5,1\n", "line 3 sums to 0.9"),
        ("p_0,p_1,label\n" + "0.5,0.5,0\n" * 10, "min_support=25"),
        ("p_0,p_1,label\n" + "0.5,0.5,3\n", "line 2 is 3"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys, body: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(body)
    rc = main(["calibrate", str(path), "--alpha", "0.2", "--out", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1
    assert not (tmp_path / "x.json").exists()


def test_test_split_too_large_for_min_support(scores_npz: Path, tmp_path: Path, capsys) -> None:
    rc = main(
        [
            "calibrate",
            str(scores_npz),
            "--alpha",
            "0.2",
            "--out",
            str(tmp_path / "x.json"),
            "--test-fraction",
            "0.995",
        ]
    )
    assert rc == 2 and "after holding out" in capsys.readouterr().err


def test_readme_worked_example_figures(tmp_path: Path, capsys) -> None:
    """The README's CIFAR-like table comes from exactly this run (numpy's seeded streams)."""
    p, y = cifar_like(10_000, seed=0)
    path = save_scores(tmp_path / "cifar-like.npz", p, y, class_names=CIFAR10_CLASSES)
    rc = main(
        [
            "calibrate",
            str(path),
            "--alpha",
            "0.2",
            "--delta",
            "0.1",
            "--epsilon",
            "0.2",
            "--test-fraction",
            "0.6",
            "--seed",
            "0",
            "--out",
            str(tmp_path / "c.json"),
            "--json",
        ]
    )
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    s1, s2, t = s["stage1"], s["stage2"], s["test"]
    assert (s1["lambda_hat"], s1["n_retained"], s1["n_abstained"]) == (0.804, 1366, 2634)
    assert (round(s1["empirical_risk"], 4), round(s1["risk_upper_bound"], 4)) == (0.1845, 0.1986)
    assert round(s2["q_hat"], 4) == 0.9642
    assert (t["n_certified"], t["n_abstained"]) == (2054, 3946)
    assert (round(t["certified_error"], 4), round(t["coverage"], 4)) == (0.1884, 0.8183)
    assert round(t["mean_set_size"], 2) == 4.15


def test_top_label_calibrates_and_tests_on_that_class_claims_only(
    scores_npz: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "cat.json"
    args = ["calibrate", str(scores_npz), "--alpha", "0.3", "--out", str(out)]
    rc = main(
        [
            *args,
            "--top-label",
            "cat",
            "--test-fraction",
            "0.3",
            "--report",
            str(tmp_path / "r"),
            "--json",
        ]
    )
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    with np.load(scores_npz) as z:
        n_cat = int(np.sum(z["probs"].argmax(1) == CIFAR10_CLASSES.index("cat")))
    assert s["top_label"] == "cat"
    assert s["n_calibration"] + s["test"]["n"] == n_cat
    assert load(out).top_label == "cat"
    assert "only those most probably `cat`" in (tmp_path / "r" / "report.md").read_text()
    # an unknown class is one clear line and exit 2, and writes nothing
    bad = tmp_path / "bad.json"
    rc = main(
        ["calibrate", str(scores_npz), "--alpha", "0.3", "--out", str(bad), "--top-label", "cow"]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "'cow' is not one of the classes" in err and not bad.exists()
