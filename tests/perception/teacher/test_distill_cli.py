"""``coglance distill-report`` end to end on a tiny simulated dataset (1 epoch, tiny net)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from coglance.mission.cli import main
from coglance.sim.dataset import DatasetConfig, generate_dataset

FAST = ["--epochs", "1", "--arch", "tiny", "--batch", "8", "--bootstrap", "50"]


@pytest.fixture(scope="module")
def sim_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("distill") / "data"
    cfg = DatasetConfig(
        scenario=None,
        frames=20,
        seed=5,
        width_px=128,
        height_px=96,
        frames_per_scene=4,
        split=(0.6, 0.2, 0.2),
    )
    generate_dataset(cfg, out, workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def report_run(sim_data: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("report")
    argv = ["distill-report", "--data", str(sim_data), "--out", str(out), *FAST]
    return out, argv


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    assert main([*argv, "--exact-student", "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_distill_report_end_to_end(report_run, capsys: pytest.CaptureFixture[str]) -> None:
    out, argv = report_run
    rep = _run(argv, capsys)
    assert rep["schema"] == "coglance-distill-report/1"
    assert rep["truth_source"] == "rendered"
    assert set(rep["teachers"]) == set(rep["students"]) == {"no-review", "self-review", "exact"}
    # the truth, pushed through the same writer and metric, scores perfectly
    exact = rep["teachers"]["exact"]["test"]
    assert exact["precision"] == exact["recall"] == exact["allocation_accuracy"] == 1.0
    for name in ("no-review", "self-review"):
        t = rep["teachers"][name]["test"]
        assert t["n_true"] == exact["n_true"] > 0
        assert t["recall"] < 1.0 and t["precision"] < 1.0
        lo, hi = t["interval"]["precision"]
        assert lo - 1e-3 <= t["precision"] <= hi + 1e-3  # intervals are rounded to 4 places
    for name, s in rep["students"].items():
        # trained on that teacher's pseudo-labels, scored against the truth
        config = json.loads((out / "students" / name / "config.json").read_text())
        assert Path(config["data"]) == out / "pseudo" / name
        assert config["epochs"] == 1 and config["threads"] == 1 and config["arch"] == "tiny"
        assert s["test"]["data"] == rep["config"]["data"] and s["test"]["split"] == "test"
        assert s["test"]["n_true"] == exact["n_true"]
        assert s["inference"]["median_ms"] > 0
    train_labels = sorted((out / "pseudo" / "no-review" / "labels" / "train").glob("*.txt"))
    truth_dir = Path(rep["config"]["data"]) / "labels" / "train"
    assert len(train_labels) == rep["frames"]["train"]
    assert any(p.read_text() != (truth_dir / p.name).read_text() for p in train_labels)
    md = (out / "distill_report.md").read_text()
    assert "## Model level" in md and "## Per class" in md and "paper: VLM (self-review)" in md
    assert "coglance distill-report --data" in md
    assert (
        json.loads((out / "distill_report.json").read_text())["students"].keys()
        == rep["students"].keys()
    )


def test_rerun_reuses_pseudo_labels_and_students(report_run, capsys) -> None:
    out, argv = report_run
    if not (out / "students" / "exact" / "last.pt").is_file():
        _run(argv, capsys)
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("students/*/last.pt")}
    labels = {p: p.stat().st_mtime_ns for p in out.glob("pseudo/*/teach_report.json")}
    rep = _run(argv, capsys)
    assert {p: p.stat().st_mtime_ns for p in out.glob("students/*/last.pt")} == stamps
    assert {p: p.stat().st_mtime_ns for p in out.glob("pseudo/*/teach_report.json")} == labels
    assert rep["teachers"]["exact"]["test"]["recall"] == 1.0


def test_fit_only_writes_settings_the_report_can_use(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["distill-report", "--data", str(sim_data), "--out", str(tmp_path), "--json"]
    assert main([*argv, "--fit-only", "--fit-frames", "8", "--fit-rounds", "2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    fitted = json.loads((tmp_path / "fitted_teachers.json").read_text())
    assert [f["name"] for f in fitted] == ["no-review", "self-review"]
    assert doc["fits"]["no-review"]["frames"] == 8
    assert len(doc["fits"]["no-review"]["rounds"]) == 3
    assert not (tmp_path / "students").exists()


def test_unknown_teacher_is_a_one_line_error(
    sim_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["distill-report", "--data", str(sim_data), "--out", str(tmp_path)]
    assert main([*argv, "--teachers", "no-review,oracle"]) == 2
    err = capsys.readouterr().err
    (line,) = [e for e in err.splitlines() if e.startswith("coglance: error:")]
    assert "unknown teacher" in line and "self-review" in line
