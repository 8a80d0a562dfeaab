"""Truth-objects files, the simulated teacher's dataset writer, teacher scoring, intervals."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from coglance.labels import PLATFORM_LABELS, PlatformLabel
from coglance.perception.data.discover import open_dataset
from coglance.perception.data.samples import Task
from coglance.perception.evaluation import OcclusionEvaluator
from coglance.perception.teacher.dataset import DatasetWriter, Instance
from coglance.perception.teacher.errors import TeacherError
from coglance.perception.teacher.intervals import frame_counts, metrics_from_counts, scene_bootstrap
from coglance.perception.teacher.presets import PRESETS
from coglance.perception.teacher.quality import QualityMeter, as_predictions, score_dataset
from coglance.perception.teacher.simulated import NoiseSettings
from coglance.perception.teacher.simulated_run import SimulatedFrame, simulate_teach
from coglance.perception.teacher.truth_objects import (
    object_record,
    read_truth_objects,
    truth_frame,
    write_truth_objects,
)

H, W = 48, 64
G, E, B = PlatformLabel.GROUND, PlatformLabel.EITHER, PlatformLabel.BOTH


def rect(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


def _scene(k: int) -> tuple[list[tuple[np.ndarray, PlatformLabel, str]], list[np.ndarray]]:
    """Occlusions (mask, label, key) and negatives of frame k: objects drift with k."""
    d = k % 3
    occ = [
        (rect(4 + d, 4, 20 + d, 16), E, "wall"),
        (rect(30, 6 + d, 46, 22 + d), G, "tree"),
        (rect(8, 28, 24, 44), B, "thicket"),
    ]
    neg = [rect(50, 36, 56, 42)]
    return occ, neg


def write_truth_dataset(root: Path, frames_per_split: int = 3) -> Path:
    """A tiny YOLO dataset of the truth with per-frame metadata (scene ids)."""
    writer = DatasetWriter(root)
    writer.prepare()
    (root / "meta").mkdir()
    records = []
    for split in ("train", "val", "test"):
        (root / "meta" / split).mkdir()
        for k in range(frames_per_split):
            name = f"s{k % 2}_{split}{k}"
            img = np.full((H, W, 3), 90 + 20 * k, np.uint8)
            src = root / f"{name}.png"
            cv2.imwrite(str(src), img)
            occ, neg = _scene(k)
            inst = [
                Instance.from_mask(m, label=lab, keyword=key, score=1.0, turn=0)
                for m, lab, key in occ
            ]
            writer.write_frame(split=split, source=src, width_px=W, height_px=H, instances=inst)
            src.unlink()
            (root / "meta" / split / f"{name}.json").write_text(json.dumps({"scene": f"s{k % 2}"}))
            objects = [
                object_record(key=f"s{k % 2}/{key}", kind=key, mask=m, label=lab)
                for m, lab, key in occ
            ] + [object_record(key=f"s{k % 2}/bush", kind="small-bush", mask=neg[0], label=None)]
            records.append(
                {"split": split, "frame": name, "width_px": W, "height_px": H, "objects": objects}
            )
    writer.write_data_yaml(metadata=root / "meta")
    write_truth_objects(root / "truth_objects.jsonl", records)
    return root


@pytest.fixture
def truth_data(tmp_path: Path) -> Path:
    return write_truth_dataset(tmp_path / "truth")


def _frames(data: Path, splits=("train", "val", "test")):
    recs = read_truth_objects(data / "truth_objects.jsonl")
    for split in splits:
        for im in open_dataset(data, Task.OCCLUSION, split).images:
            s = im.load(with_masks=True)
            yield SimulatedFrame(
                split=split, image_path=im.image_path, truth=truth_frame(s, recs[(split, im.name)])
            )


# -- truth objects -------------------------------------------------------------------------


def test_truth_frame_keys_occlusions_by_overlap_and_decodes_negatives(truth_data: Path) -> None:
    recs = read_truth_objects(truth_data / "truth_objects.jsonl")
    (im,) = [
        i for i in open_dataset(truth_data, Task.OCCLUSION, "train").images if i.name == "s1_train1"
    ]
    tf = truth_frame(im.load(with_masks=True), recs[("train", im.name)])
    assert sorted(o.key for o in tf.occlusions) == ["s1/thicket", "s1/tree", "s1/wall"]
    assert [o.kind for o in tf.negatives] == ["small-bush"]
    assert np.array_equal(tf.negatives[0].mask, rect(50, 36, 56, 42))
    tree = next(o for o in tf.occlusions if o.key == "s1/tree")
    assert tree.label is G


def test_truth_frame_without_a_record_has_per_frame_keys_and_no_negatives(truth_data: Path) -> None:
    im = open_dataset(truth_data, Task.OCCLUSION, "train").images[0]
    tf = truth_frame(im.load(with_masks=True), None)
    assert [o.key for o in tf.occlusions] == [f"{im.name}#{i}" for i in range(3)]
    assert tf.negatives == ()


def test_truth_objects_file_errors_name_the_line(tmp_path: Path) -> None:
    p = tmp_path / "t.jsonl"
    p.write_text('{"schema": "coglance-truth-objects/1", "split": "train"}\n')
    with pytest.raises(TeacherError, match=r"t.jsonl:1"):
        read_truth_objects(p)
    p.write_text('{"schema": "other/1"}\n')
    with pytest.raises(TeacherError, match="schema"):
        read_truth_objects(p)
    with pytest.raises(TeacherError, match="cannot read"):
        read_truth_objects(tmp_path / "missing.jsonl")


# -- the writer ------------------------------------------------------------------------------


def test_simulated_teach_writes_a_dataset_the_readers_take(
    truth_data: Path, tmp_path: Path
) -> None:
    out = tmp_path / "pseudo"
    doc = simulate_teach(
        _frames(truth_data),
        out,
        PRESETS["no-review"],
        seed=1,
        truth_source="test",
        metadata=truth_data / "meta",
    )
    assert doc["frames"] == doc["labelled"] == 9
    assert doc["cost"]["total_tokens"] == 0 and doc["cost"]["frames_without_token_counts"] == 9
    assert doc["simulated"]["teacher"] == "no-review" and doc["simulated"]["seed"] == 1
    assert sum(doc["simulated"]["fates"].values()) >= 9 * 2
    train = open_dataset(out, Task.OCCLUSION, "train")
    assert len(train) == 3
    coco = open_dataset(out / "annotations" / "instances_train.json", Task.OCCLUSION, "train")
    assert len(coco) == 3
    for a, b in zip(train.images, coco.images, strict=True):
        sa, sb = a.load(), b.load()
        assert np.array_equal(sa.masks, sb.masks) and np.array_equal(sa.class_ids, sb.class_ids)
        assert sa.meta is not None and sa.meta.scene_id in {"s0", "s1"}
    # images are links to the source, not copies
    src = open_dataset(truth_data, Task.OCCLUSION, "train").images[0].image_path
    assert os.path.samefile(out / "images" / "train" / src.name, src)
    prov = json.loads((out / "provenance" / f"{src.stem}.json").read_text())
    assert prov["schema"] == "coglance-simulated-teacher-provenance/1"
    assert prov["teacher"]["name"] == "no-review" and len(prov["events"]) >= 3
    assert len(prov["instances"]) == len(train.images[0].annotations)


def test_exact_teacher_scores_perfectly_and_a_noisy_one_does_not(
    truth_data: Path, tmp_path: Path
) -> None:
    exact = simulate_teach(
        _frames(truth_data), tmp_path / "exact", NoiseSettings.exact(), seed=0, truth_source="t"
    )
    assert exact["simulated"]["fates"] == {"kept": 27}
    r = score_dataset(tmp_path / "exact", truth_data, "test")
    assert r["precision"] == r["recall"] == r["allocation_accuracy"] == 1.0
    assert r["n_true"] == 9 and r["frames_without_pseudo_labels"] == 0
    noisy = PRESETS["no-review"].with_(miss_prob=(0.5, 0.5, 0.5), background_rate=3.0)
    simulate_teach(_frames(truth_data), tmp_path / "noisy", noisy, seed=0, truth_source="t")
    r = score_dataset(tmp_path / "noisy", truth_data, "test")
    assert r["recall"] < 1.0 and r["precision"] < 1.0


def test_frames_the_teacher_did_not_label_count_as_found_nothing(
    truth_data: Path, tmp_path: Path
) -> None:
    frames = [f for f in _frames(truth_data, ("test",))][1:]
    simulate_teach(frames, tmp_path / "part", NoiseSettings.exact(), seed=0, truth_source="t")
    r = score_dataset(tmp_path / "part", truth_data, "test")
    assert r["frames_without_pseudo_labels"] == 1
    assert r["recall"] == pytest.approx(6 / 9) and r["precision"] == 1.0


# -- quality and intervals ---------------------------------------------------------------------


def test_pseudo_labels_as_predictions_are_sure_one_hot_with_their_boxes() -> None:
    p = as_predictions([rect(2, 3, 10, 8)], [B])
    assert p.scores.tolist() == [1.0]
    assert p.probs.tolist() == [[0.0, 0.0, 1.0]]
    assert p.boxes.tolist() == [[2.0, 3.0, 10.0, 8.0]]
    assert as_predictions([], []).masks is None


def test_per_frame_counts_add_up_to_the_evaluator_and_bootstrap_brackets_it() -> None:
    rng = np.random.default_rng(0)
    total = OcclusionEvaluator([p.value for p in PLATFORM_LABELS])
    counts, scenes = [], []
    for k in range(12):
        occ, _ = _scene(k)
        truth = np.stack([m for m, _, _ in occ])
        ids = np.array([PLATFORM_LABELS.index(lab) for _, lab, _ in occ])
        masks = [
            np.roll(m, int(rng.integers(0, 6)), axis=1) for m, _, _ in occ if rng.random() < 0.8
        ]
        labels = [PLATFORM_LABELS[int(rng.integers(0, 3))] for _ in masks]
        masks.append(rect(40, 30, 60, 46))
        labels.append(E)
        meter = QualityMeter()
        meter.add(truth_masks=truth, truth_class_ids=ids, masks=masks, labels=labels)
        counts.append(frame_counts(meter.report()))
        scenes.append(f"s{k // 3}")
        total.add(
            as_predictions(masks, labels),
            gt_class_ids=ids,
            gt_boxes=np.zeros((3, 4)),
            gt_masks=truth,
        )
    want = total.report(0.0)
    got = metrics_from_counts(sum(counts))
    for k in ("precision", "recall", "f1", "allocation_accuracy"):
        assert got[k] == pytest.approx(want[k])
    for c in ("ground", "either", "both"):
        for k in ("precision", "recall", "allocation_accuracy"):
            assert got["per_class"][c][k] == pytest.approx(want["per_class"][c][k])
    iv = scene_bootstrap(scenes, counts, resamples=200, seed=1)
    assert iv["scenes"] == 4
    for k in ("precision", "recall", "allocation_accuracy"):
        lo, hi = iv[k]
        assert lo <= want[k] <= hi and lo < hi
    assert iv == scene_bootstrap(scenes, counts, resamples=200, seed=1)
