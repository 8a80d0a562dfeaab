"""The readers on what ``coglance sim dataset`` actually writes (both models' labels,
metadata with view, pose, intrinsics and the visible fraction of every box)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from coglance.labels import PLATFORM_LABELS
from coglance.perception.data import open_dataset, resolve_dataset
from coglance.perception.data.coco import read_coco
from coglance.perception.data.samples import Task
from coglance.perception.types import View


def _meta(root: Path, split: str, name: str) -> dict:
    return json.loads((root / "meta" / split / f"{name}.json").read_text())


def test_one_folder_serves_both_models(sim_data: Path) -> None:
    assert resolve_dataset(sim_data, Task.OCCLUSION, "train") == ("yolo", sim_data / "dataset.yaml")
    assert resolve_dataset(sim_data, Task.DETECTOR, "train") == ("yolo", sim_data / "detect.yaml")
    occ = open_dataset(sim_data, Task.OCCLUSION, "train")
    det = open_dataset(sim_data, Task.DETECTOR, "train")
    assert occ.class_names == tuple(lab.value for lab in PLATFORM_LABELS)
    assert det.class_names == ("person", "distractor")
    summary = json.loads((sim_data / "summary.json").read_text())
    for split in ("train", "val", "test"):
        o = open_dataset(sim_data, Task.OCCLUSION, split)
        d = open_dataset(sim_data, Task.DETECTOR, split)
        assert len(o) == len(d) == summary["splits"][split]["frames"]
        assert o.class_counts() == summary["splits"][split]["instances"]
        assert sum(d.class_counts().values()) == summary["splits"][split]["boxes"]


def test_detection_boxes_come_with_view_pose_and_visible_fraction(sim_data: Path) -> None:
    det = open_dataset(sim_data, Task.DETECTOR, "train")
    views, boxes = set(), 0
    for item in det.images:
        s = item.load(with_masks=False)
        m = _meta(sim_data, "train", s.name)
        assert s.meta is not None and s.meta.view is View(m["view"])
        views.add(s.meta.view)
        pose, k = m["camera"]["pose"], m["camera"]["intrinsics"]
        assert s.meta.pose is not None and s.meta.pose.up_m == pose["up_m"]
        assert s.meta.pose.yaw_deg == pose["yaw_deg"] and s.meta.pose.roll_deg == pose["roll_deg"]
        assert s.meta.intrinsics is not None and s.meta.intrinsics.fx_px == k["fx_px"]
        assert s.meta.scene_id == m["scene"]
        labelled = [t for t in m["targets"] if t["box_px"] is not None and t["visible_px"] >= 12]
        assert s.visible_fraction is not None and len(s.visible_fraction) == len(labelled)
        for i, t in enumerate(labelled):  # the label file keeps the metadata's order
            assert s.class_ids[i] == (0 if t["category"] == "person" else 1)
            assert np.allclose(s.boxes_px[i], t["box_px"], atol=0.01)
            assert s.visible_fraction[i] == t["visible_fraction"]
        boxes += len(labelled)
    assert boxes > 0 and views == {View.AERIAL, View.GROUND}


def test_occlusion_masks_agree_between_yolo_and_coco(sim_data: Path) -> None:
    yolo = open_dataset(sim_data, Task.OCCLUSION, "val")
    coco = read_coco(sim_data / "annotations" / "instances_val.json", "val")
    assert [im.name for im in yolo.images] == [im.name for im in coco.images]
    n = 0
    for a, b in zip(yolo.images, coco.images, strict=True):
        sa, sb = a.load(), b.load()
        assert sa.masks is not None and sb.masks is not None
        assert list(sa.class_ids) == [c for c in sb.class_ids]  # COCO ids 1..3 → 0..2
        for ma, mb in zip(sa.masks, sb.masks, strict=True):
            inter = (ma & mb).sum()
            assert inter / (ma | mb).sum() > 0.97  # zero-width bridges vs separate pieces
            n += 1
        # COCO images get the full per-frame metadata file, not just the inline view
        assert sb.meta is not None and sb.meta.pose is not None and sb.meta.view is sa.meta.view
    assert n > 0
