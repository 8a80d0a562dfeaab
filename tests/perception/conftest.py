"""Fixtures: small synthetic datasets and models trained on them once per session.

Training runs on one CPU thread (the machine is shared) with the ``nano`` network at
128×96; the trained models are reused by the export, runtime, evaluation and CLI tests.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from coglance.perception.data.samples import Task
from coglance.perception.data.synthetic import write_dataset
from coglance.perception.training.trainer import TrainConfig, TrainResult, train

SIZE = (128, 96)


@pytest.fixture(scope="session")
def occ_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Occlusion data: YOLO polygons + COCO RLE + metadata; train 80 / val 16 / test 16."""
    root = tmp_path_factory.mktemp("occ") / "occlusion"
    return write_dataset(
        root,
        task="occlusion",
        splits={"train": 80, "val": 16, "test": 16},
        size=SIZE,
        seed=0,
        coco="rle",
        metadata=True,
    )


@pytest.fixture(scope="session")
def det_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Detector data (person / post / crate boxes) with aerial/ground metadata."""
    root = tmp_path_factory.mktemp("det") / "detection"
    return write_dataset(
        root,
        task="detector",
        splits={"train": 80, "val": 16, "test": 16},
        size=SIZE,
        seed=1,
        metadata=True,
    )


def _train(task: Task, data: Path, out: Path, epochs: int) -> TrainResult:
    cfg = TrainConfig(
        task=task, data=data, out=out, epochs=epochs, batch=8, imgsz=SIZE, seed=0, threads=1
    )
    return train(cfg, progress=False)


@pytest.fixture(scope="session")
def trained_occ(occ_data: Path, tmp_path_factory: pytest.TempPathFactory) -> TrainResult:
    return _train(Task.OCCLUSION, occ_data, tmp_path_factory.mktemp("run_occ"), epochs=10)


@pytest.fixture(scope="session")
def trained_det(det_data: Path, tmp_path_factory: pytest.TempPathFactory) -> TrainResult:
    return _train(Task.DETECTOR, det_data, tmp_path_factory.mktemp("run_det"), epochs=6)


@pytest.fixture(scope="session")
def sim_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small dataset from the simulator (``coglance sim dataset``): 30 frames, 5 scenes,
    a third of them from the ground robot; train/val/test split by scene."""
    from coglance.sim.dataset import DatasetConfig, generate_dataset

    out = tmp_path_factory.mktemp("sim") / "ds"
    cfg = DatasetConfig(scenario=None, frames=30, seed=5, frames_per_scene=6, ground_fraction=0.35)
    generate_dataset(cfg, out, workers=1, progress=False)
    return out
