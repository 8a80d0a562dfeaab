"""Mask → polygon → YOLO/COCO conversions keep the instance and its shape."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from coglance.sim.formats import (
    CocoBuilder,
    join_pieces,
    mask_polygons,
    yolo_box_line,
    yolo_polygon_line,
)


def raster(poly: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    img = np.zeros(shape, np.uint8)
    cv2.fillPoly(img, [np.rint(poly - 0.5).astype(np.int32)], 1)
    return img.astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def blobs() -> np.ndarray:
    m = np.zeros((60, 80), bool)
    cv2.ellipse(m.view(np.uint8), (20, 30), (12, 8), 20, 0, 360, 1, -1)
    m[10:25, 50:75] = True
    m[55, 5] = True  # a speck below the size limit
    return m


def test_each_visible_piece_becomes_a_polygon_and_specks_are_dropped() -> None:
    pieces = mask_polygons(blobs(), min_area_px=10)
    assert len(pieces) == 2
    assert all(p.shape[1] == 2 and len(p) >= 3 for p in pieces)
    assert iou(raster(pieces[0], (60, 80)) | raster(pieces[1], (60, 80)), blobs()) > 0.85


def test_joined_pieces_stay_one_instance_with_the_same_shape() -> None:
    pieces = mask_polygons(blobs(), min_area_px=10)
    ring = join_pieces(pieces)
    assert len(ring) == sum(len(p) for p in pieces) + 2
    assert iou(raster(ring, (60, 80)), blobs()) > 0.85


def test_yolo_lines_are_normalised_by_image_size() -> None:
    line = yolo_polygon_line(2, np.array([[0.0, 0.0], [80.0, 0.0], [40.0, 60.0]]), 80, 60)
    assert line == "2 0.000000 0.000000 1.000000 0.000000 0.500000 1.000000"
    assert (
        yolo_box_line(0, (20.0, 15.0, 60.0, 45.0), 80, 60)
        == "0 0.500000 0.500000 0.500000 0.500000"
    )


def test_coco_document_has_one_based_ids_and_pixel_boxes() -> None:
    c = CocoBuilder(["ground", "either", "both"], description="t")
    img = c.add_image("images/train/a.png", 80, 60, scene="s0")
    c.add_instance(
        img,
        3,
        mask_polygons(blobs(), min_area_px=10),
        area_px=400,
        box_px=(8, 10, 75, 40),
        occluder_id="x",
    )
    doc = c.document()
    assert [k["id"] for k in doc["categories"]] == [1, 2, 3]
    (ann,) = doc["annotations"]
    assert (ann["id"], ann["image_id"], ann["category_id"], ann["iscrowd"]) == (1, 1, 3, 0)
    assert ann["bbox"] == pytest.approx([8, 10, 67, 30])
    assert len(ann["segmentation"]) == 2 and all(len(s) % 2 == 0 for s in ann["segmentation"])
