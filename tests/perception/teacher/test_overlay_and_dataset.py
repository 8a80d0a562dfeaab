"""Lettered overlays and the YOLO-seg / COCO writers."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy import ndimage

from coglance.labels import PlatformLabel
from coglance.perception.data.samples import rasterise_polygons
from coglance.perception.teacher.dataset import (
    DatasetWriter,
    Instance,
    join_polygons,
    mask_to_polygons,
    yolo_line,
)
from coglance.perception.teacher.overlay import PALETTE_BGR, letter_anchor, render_overlay
from coglance.perception.teacher.segmenter import mask_iou
from tests.perception.teacher.scripted import scene_image, scene_masks


def raster(polygon_px: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """Rasterise as the dataset readers do (pixel centres inside the polygon)."""
    return rasterise_polygons([polygon_px], *hw)


def test_overlay_colours_each_mask_and_letters_it_inside() -> None:
    img = scene_image()
    masks = [scene_masks()["canopy"], scene_masks()["grass"]]
    out = render_overlay(img, masks)
    assert out.shape == img.shape and out.dtype == np.uint8
    assert not np.array_equal(out, img) and np.array_equal(img, scene_image())  # input untouched
    far = np.zeros(img.shape[:2], bool)
    far[:, 62:78] = True  # between the two masks, away from outlines and letters
    assert np.array_equal(out[far], img[far])
    for i, m in enumerate(masks):
        x, y = letter_anchor(m)
        assert m[y, x]
        # the mask's interior moved towards its palette colour
        inner = cv2.erode(m.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
        inner[y - 8 : y + 9, x - 8 : x + 9] = False  # skip the letter
        d_before = np.abs(img[inner].astype(int) - PALETTE_BGR[i]).mean()
        d_after = np.abs(out[inner].astype(int) - PALETTE_BGR[i]).mean()
        assert d_after < d_before
        # the letter is drawn in white at its anchor
        patch = out[max(0, y - 8) : y + 9, max(0, x - 8) : x + 9]
        assert (patch.min(axis=2) > 240).any()


def test_polygons_rasterise_back_to_the_mask() -> None:
    m = np.zeros((120, 160), bool)
    cv2.circle(m.view(np.uint8), (80, 60), 30, 1, -1)
    (poly,) = mask_to_polygons(m)
    assert np.array_equal(raster(poly, m.shape), m)


def test_split_masks_are_joined_into_one_yolo_ring() -> None:
    masks = scene_masks()
    m = masks["canopy"] | masks["shadow"] | masks["grass"]
    polys = mask_to_polygons(m)
    assert len(polys) == 3
    ring = join_polygons(polys)
    assert np.array_equal(raster(ring, m.shape), m)
    line = yolo_line(2, ring, 160, 120).split()
    assert line[0] == "2" and len(line) == 1 + 2 * len(ring)
    xy = np.array(line[1:], float)
    assert xy.min() >= 0 and xy.max() <= 1


def test_instance_from_mask_and_back_from_json() -> None:
    m = scene_masks()["wall"]
    inst = Instance.from_mask(m, label=PlatformLabel.BOTH, keyword="brick wall", score=0.8, turn=2)
    assert inst is not None and inst.class_id == 2 and inst.area_px == int(m.sum())
    assert inst.bbox_xywh_px == (80.0, 20.0, 70.0, 15.0)
    assert Instance.from_dict(json.loads(json.dumps(inst.as_dict()))) == inst
    assert (
        Instance.from_mask(np.zeros_like(m), label=PlatformLabel.BOTH, keyword="x", score=0, turn=0)
        is None
    )


def test_dataset_layout_yolo_and_coco(tmp_path) -> None:
    yaml = pytest.importorskip("yaml")
    src = tmp_path / "frame7.png"
    cv2.imwrite(str(src), scene_image())
    w = DatasetWriter(tmp_path / "ds")
    w.prepare()
    masks = scene_masks()
    insts = [
        Instance.from_mask(
            masks["canopy"], label=PlatformLabel.GROUND, keyword="tree canopy", score=0.9, turn=1
        ),
        Instance.from_mask(
            masks["wall"], label=PlatformLabel.EITHER, keyword="brick wall", score=0.8, turn=2
        ),
    ]
    w.write_frame(split="val", source=src, width_px=160, height_px=120, instances=insts)
    data = yaml.safe_load(w.write_data_yaml().read_text())
    assert data["path"] == str((tmp_path / "ds").resolve())
    assert (data["train"], data["val"], data["test"]) == (
        "images/train",
        "images/val",
        "images/test",
    )
    assert data["names"] == {0: "ground", 1: "either", 2: "both"}
    assert (tmp_path / "ds/images/val/frame7.png").read_bytes() == src.read_bytes()
    lines = (tmp_path / "ds/labels/val/frame7.txt").read_text().splitlines()
    assert [ln.split()[0] for ln in lines] == ["0", "1"]
    wall = np.array(lines[1].split()[1:], float).reshape(-1, 2) * [160, 120]
    assert mask_iou(raster(wall, (120, 160)), masks["wall"]) > 0.9
    w.write_coco(
        [
            {
                "split": "val",
                "file_name": "frame7.png",
                "width_px": 160,
                "height_px": 120,
                "instances": insts,
            }
        ]
    )
    coco = json.loads((tmp_path / "ds/annotations/instances_val.json").read_text())
    assert [c["name"] for c in coco["categories"]] == ["ground", "either", "both"]
    assert coco["images"] == [{"id": 1, "file_name": "frame7.png", "width": 160, "height": 120}]
    assert [a["category_id"] for a in coco["annotations"]] == [1, 2]
    assert coco["annotations"][1]["bbox"] == [80.0, 20.0, 70.0, 15.0]
    assert coco["annotations"][0]["attributes"]["keyword"] == "tree canopy"
    empty = json.loads((tmp_path / "ds/annotations/instances_train.json").read_text())
    assert empty["images"] == [] and empty["annotations"] == []


@pytest.mark.parametrize("seed", range(3))
def test_random_masks_round_trip_through_polygons_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(20):
        m = np.zeros((48, 64), np.uint8)
        for _ in range(int(rng.integers(1, 4))):
            c = (int(rng.integers(0, 64)), int(rng.integers(0, 48)))
            axes = (int(rng.integers(1, 20)), int(rng.integers(1, 8)))
            cv2.ellipse(m, c, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        m = ndimage.binary_fill_holes(m.astype(bool))  # outlines fill holes, by design
        polys = mask_to_polygons(m, min_area_px=1)
        back = rasterise_polygons(polys, *m.shape)
        ring = rasterise_polygons([join_polygons(polys)], *m.shape)
        assert np.array_equal(back, m) and np.array_equal(ring, m)
