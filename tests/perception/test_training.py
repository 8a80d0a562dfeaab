"""Training: it learns, it is deterministic for a seed, it resumes exactly."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from coglance.errors import PerceptionError
from coglance.perception.data.samples import Task
from coglance.perception.data.synthetic import write_dataset
from coglance.perception.training.checkpoint import load_checkpoint
from coglance.perception.training.trainer import TrainConfig, TrainResult, train


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("small") / "occ"
    return write_dataset(root, task="occlusion", splits={"train": 16, "val": 8}, seed=5)


def cfg(data: Path, out: Path, **kw) -> TrainConfig:
    base = {"epochs": 2, "batch": 8, "imgsz": (128, 96), "seed": 0, "arch": "tiny", "threads": 1}
    return TrainConfig(task=Task.OCCLUSION, data=data, out=out, **{**base, **kw})


def weights(path: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(path)["model"]


def same_weights(a: Path, b: Path) -> bool:
    wa, wb = weights(a), weights(b)
    return wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)


def metric_rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open() as f:
        return [
            {k: v for k, v in r.items() if not k.endswith("_time_s")} for r in csv.DictReader(f)
        ]


def test_the_occlusion_model_learns(trained_occ: TrainResult) -> None:
    first, last = trained_occ.history[0], trained_occ.history[-1]
    assert first["val_f1"] < 0.2
    assert last["val_f1"] > 0.5 and trained_occ.best_fitness > 0.25
    assert last["val_loss"] < 0.7 * first["val_loss"]
    run = trained_occ.best.parent
    assert len(metric_rows(run)) == 10
    assert (run / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    best = load_checkpoint(trained_occ.best)
    row = trained_occ.history[best["epoch"] - 1]
    assert best["card"]["conf_threshold"] == row["val_conf"]
    assert row["val_joint_f1"] == pytest.approx(trained_occ.best_fitness)


def test_the_detector_learns(trained_det: TrainResult) -> None:
    first, last = trained_det.history[0], trained_det.history[-1]
    assert last["val_loss"] < 0.8 * first["val_loss"]
    assert trained_det.best_fitness > max(0.1, first["val_joint_f1"])
    assert load_checkpoint(trained_det.best)["card"]["class_names"] == ["person", "post", "crate"]


def test_same_seed_same_weights_other_seed_other_weights(small: Path, tmp_path: Path) -> None:
    train(cfg(small, tmp_path / "a"), progress=False)
    train(cfg(small, tmp_path / "b"), progress=False)
    train(cfg(small, tmp_path / "c", seed=1), progress=False)
    assert same_weights(tmp_path / "a" / "last.pt", tmp_path / "b" / "last.pt")
    assert metric_rows(tmp_path / "a") == metric_rows(tmp_path / "b")
    assert not same_weights(tmp_path / "a" / "last.pt", tmp_path / "c" / "last.pt")


def test_an_interrupted_run_resumes_to_the_same_result(small: Path, tmp_path: Path) -> None:
    train(cfg(small, tmp_path / "full", epochs=3), progress=False)

    def stop_after_first(row: dict) -> None:
        if row["epoch"] == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cfg(small, tmp_path / "cut", epochs=3), progress=False, on_epoch_end=stop_after_first)
    assert load_checkpoint(tmp_path / "cut" / "last.pt")["epoch"] == 1
    assert (tmp_path / "cut" / "curves.png").is_file()
    result = train(cfg(small, tmp_path / "cut", epochs=3), resume=True, progress=False)
    assert len(result.history) == 3
    assert same_weights(tmp_path / "full" / "last.pt", tmp_path / "cut" / "last.pt")
    assert same_weights(tmp_path / "full" / "best.pt", tmp_path / "cut" / "best.pt")
    assert metric_rows(tmp_path / "full") == metric_rows(tmp_path / "cut")


def test_runs_are_never_overwritten_and_bad_resumes_are_refused(
    small: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    with pytest.raises(PerceptionError, match="nothing to resume"):
        train(cfg(small, out), resume=True, progress=False)
    train(cfg(small, out, epochs=1), progress=False)
    before = (out / "last.pt").read_bytes()
    with pytest.raises(PerceptionError, match="--resume"):
        train(cfg(small, out, epochs=1), progress=False)
    with pytest.raises(PerceptionError, match="larger"):
        train(cfg(small, out, epochs=1), resume=True, progress=False)
    with pytest.raises(PerceptionError, match="occlusion model, not detector"):
        train(TrainConfig(task=Task.DETECTOR, data=small, out=out), resume=True, progress=False)
    assert (out / "last.pt").read_bytes() == before


def test_a_dataset_without_val_is_refused(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "d", task="occlusion", splits={"train": 2})
    with pytest.raises(PerceptionError, match="no 'val' split"):
        train(cfg(data, tmp_path / "run"), progress=False)
    assert not (tmp_path / "run").exists()


def test_frames_without_objects_are_fine(tmp_path: Path) -> None:
    data = write_dataset(tmp_path / "d", task="occlusion", splits={"train": 8, "val": 4}, seed=2)
    for i, label in enumerate(sorted((data / "labels" / "train").glob("*.txt"))):
        if i % 2 == 0:
            label.write_text("")  # background-only frames
    for label in (data / "labels" / "val").glob("*.txt"):
        label.unlink()  # no label files at all
    result = train(cfg(data, tmp_path / "run", epochs=1), progress=False)
    assert result.history[0]["val_f1"] is None or result.history[0]["val_f1"] == 0.0
    assert result.best.is_file()
