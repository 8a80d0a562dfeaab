"""Dataset readers: YOLO layout, COCO (polygons and RLE), metadata, discovery."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from coglance.errors import PerceptionError
from coglance.perception.data import (
    Task,
    open_dataset,
    parse_metadata,
    read_metadata,
    resolve_dataset,
)
from coglance.perception.data.rle import rle_decode, rle_encode
from coglance.perception.data.samples import rasterise_polygons
from coglance.perception.data.synthetic import write_dataset
from coglance.perception.types import View


def _tiny_yolo(root: Path, lines: list[str], names: str = "[ground, either, both]") -> Path:
    (root / "images" / "train").mkdir(parents=True)
    (root / "labels" / "train").mkdir(parents=True)
    cv2.imwrite(str(root / "images" / "train" / "a.png"), np.zeros((40, 80, 3), np.uint8))
    (root / "labels" / "train" / "a.txt").write_text("\n".join(lines) + "\n")
    (root / "data.yaml").write_text(
        f"path: .\ntrain: images/train\nval: images/train\nnames: {names}\n"
    )
    return root


def test_yolo_polygons_become_pixel_masks_and_boxes(tmp_path: Path) -> None:
    root = _tiny_yolo(tmp_path, ["1 0.25 0.25 0.75 0.25 0.75 0.75 0.25 0.75", "0 0.5 0.5 0.2 0.4"])
    data = open_dataset(root, Task.DETECTOR, "train")
    s = data.images[0].load(with_masks=False)
    assert s.class_ids.tolist() == [1, 0]
    assert s.boxes_px[0] == pytest.approx([20, 10, 60, 30])
    assert s.boxes_px[1] == pytest.approx([32, 12, 48, 28])
    with pytest.raises(PerceptionError, match="only a box"):
        open_dataset(root, Task.OCCLUSION, "train").images[0].load()


def test_yolo_mask_pixels_are_those_whose_centres_are_inside(tmp_path: Path) -> None:
    root = _tiny_yolo(tmp_path, ["2 0.25 0.25 0.75 0.25 0.75 0.75 0.25 0.75"])
    s = open_dataset(root, Task.OCCLUSION, "train").images[0].load()
    assert s.masks.shape == (1, 40, 80)
    assert s.masks[0].sum() == 40 * 20
    assert s.masks[0][10:30, 20:60].all()


def test_occlusion_class_names_are_mapped_to_the_platform_order(tmp_path: Path) -> None:
    root = _tiny_yolo(
        tmp_path,
        ["0 0.1 0.1 0.3 0.1 0.3 0.3", "2 0.5 0.5 0.7 0.5 0.7 0.7"],
        "{0: BOTH, 1: ground, 2: either}",
    )
    data = open_dataset(root, Task.OCCLUSION, "train")
    assert data.class_names == ("ground", "either", "both")
    assert [a.class_id for a in data.images[0].annotations] == [2, 1]
    bad = tmp_path / "bad"
    _tiny_yolo(bad, ["0 0.1 0.1 0.3 0.1 0.3 0.3"], "[tree, wall]")
    with pytest.raises(PerceptionError, match="platform labels"):
        open_dataset(bad, Task.OCCLUSION, "train")


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("7 0.5 0.5 0.1 0.1", "class 7 is not in 0..2"),
        ("0 0.5 0.5 0.1", "got 3 coordinates"),
        ("0 a b c d", "numbers"),
        ("0 0.5 0.5 0.0 0.1", "width and height"),
    ],
)
def test_bad_label_lines_name_file_and_line(tmp_path: Path, line: str, message: str) -> None:
    root = _tiny_yolo(tmp_path, ["0 0.5 0.5 0.1 0.1", line])
    with pytest.raises(PerceptionError, match=message) as err:
        open_dataset(root, Task.DETECTOR, "train")
    assert "a.txt:2" in str(err.value)


def test_yaml_errors_are_clear(tmp_path: Path) -> None:
    root = _tiny_yolo(tmp_path, [])
    with pytest.raises(PerceptionError, match="no 'test' split"):
        open_dataset(root, Task.DETECTOR, "test")
    (root / "data.yaml").write_text("path: .\ntrain: images/nope\nnames: [a]\n")
    with pytest.raises(PerceptionError, match="neither an image folder"):
        open_dataset(root, Task.DETECTOR, "train")
    (root / "data.yaml").write_text("path: .\ntrain: images/train\nnames: [a, a]\n")
    with pytest.raises(PerceptionError, match="distinct"):
        open_dataset(root, Task.DETECTOR, "train")


def test_image_list_txt_and_missing_label_file(tmp_path: Path) -> None:
    root = _tiny_yolo(tmp_path, ["0 0.5 0.5 0.1 0.1"])
    cv2.imwrite(str(root / "images" / "train" / "b.png"), np.zeros((40, 80, 3), np.uint8))
    (root / "train.txt").write_text("images/train/b.png\nimages/train/a.png\n")
    (root / "data.yaml").write_text("path: .\ntrain: train.txt\nval: train.txt\nnames: [p]\n")
    data = open_dataset(root, Task.DETECTOR, "train")
    assert [im.name for im in data.images] == ["b", "a"]
    assert data.images[0].annotations == ()  # no label file: an image without objects


def test_coco_polygons_rle_and_yolo_agree(tmp_path: Path) -> None:
    yolo = write_dataset(tmp_path / "y", task="occlusion", splits={"train": 6}, coco="polygon")
    rle = write_dataset(tmp_path / "r", task="occlusion", splits={"train": 6}, coco="rle")
    a = open_dataset(yolo / "data.yaml", Task.OCCLUSION, "train")
    b = open_dataset(yolo / "annotations" / "instances_train.json", Task.OCCLUSION, "train")
    c = open_dataset(rle / "annotations" / "instances_train.json", Task.OCCLUSION, "train")
    assert b.class_names == c.class_names == ("ground", "either", "both")
    for x, y, z in zip(a.images, b.images, c.images, strict=True):
        sx, sy, sz = x.load(), y.load(), z.load()
        assert sx.class_ids.tolist() == sy.class_ids.tolist() == sz.class_ids.tolist()
        for mx, my, mz in zip(sx.masks, sy.masks, sz.masks, strict=True):
            # Same polygons, same rasterisation; RLE holds exactly that raster.
            assert (mx != my).sum() <= 2
            assert (my == mz).all()
        assert np.abs(sx.boxes_px - sy.boxes_px).max() < 1e-3


def test_coco_errors_name_the_annotation(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "d", task="occlusion", splits={"train": 2}, coco="polygon")
    path = root / "annotations" / "instances_train.json"
    doc = json.loads(path.read_text())
    doc["annotations"][1]["category_id"] = 99
    path.write_text(json.dumps(doc))
    with pytest.raises(PerceptionError, match=r"annotations\[1\]: category_id 99"):
        open_dataset(path, Task.OCCLUSION, "train")
    doc["images"][0]["file_name"] = "missing.png"
    doc["annotations"][1]["category_id"] = 1
    path.write_text(json.dumps(doc))
    with pytest.raises(PerceptionError, match=r"missing\.png"):
        open_dataset(path, Task.OCCLUSION, "train")


def test_rle_round_trip_and_pycocotools_strings() -> None:
    rng = np.random.default_rng(1)
    for _ in range(100):
        h, w = rng.integers(1, 40, 2)
        m = rng.random((h, w)) < rng.random()
        assert (rle_decode(rle_encode(m)) == m).all()
    # Known pycocotools encodings (column-major runs, LEB128-like string).
    m = np.zeros((3, 3), bool)
    m[1, 1] = True
    assert rle_encode(m)["counts"] == "414"
    assert (rle_decode({"size": [3, 3], "counts": [4, 1, 4]}) == m).all()
    big = np.zeros((100, 100), bool)
    big[10:90, 20:80] = True
    assert (rle_decode(rle_encode(big)) == big).all()
    with pytest.raises(PerceptionError, match="sum to"):
        rle_decode({"size": [3, 3], "counts": [4, 1]})


def test_discovery_finds_task_folders_and_coco_files(tmp_path: Path) -> None:
    write_dataset(tmp_path / "occlusion", task="occlusion", splits={"train": 1})
    write_dataset(tmp_path / "detection", task="detector", splits={"train": 1})
    assert resolve_dataset(tmp_path, Task.OCCLUSION, "train") == (
        "yolo",
        tmp_path / "occlusion" / "data.yaml",
    )
    assert resolve_dataset(tmp_path, Task.DETECTOR, "train") == (
        "yolo",
        tmp_path / "detection" / "data.yaml",
    )
    coco = tmp_path / "c"
    write_dataset(coco, task="occlusion", splits={"val": 1}, coco="rle")
    (coco / "data.yaml").unlink()
    assert resolve_dataset(coco, Task.OCCLUSION, "val") == (
        "coco",
        coco / "annotations" / "instances_val.json",
    )
    with pytest.raises(PerceptionError, match="no dataset found"):
        resolve_dataset(tmp_path / "occlusion" / "images", Task.OCCLUSION, "train")


def test_metadata_is_found_and_parsed(tmp_path: Path) -> None:
    root = write_dataset(tmp_path / "d", task="detector", splits={"train": 2}, metadata=True)
    s = open_dataset(root, Task.DETECTOR, "train").images[1].load(with_masks=False)
    assert s.meta is not None and s.meta.view is View.GROUND
    assert s.meta.pose is not None and s.meta.pose.up_m == 0.5 and s.meta.pose.yaw_deg == 30.0
    assert s.meta.intrinsics is not None and s.meta.intrinsics.width_px == 128


@pytest.mark.parametrize(
    "doc",
    [
        {
            "view": "aerial",
            "pose": {"position_enu_m": [1, 2, 10], "yaw_deg": 90, "pitch_deg": -45},
            "intrinsics": {"fx": 200, "fy": 200, "cx": 160, "cy": 120, "width": 320, "height": 240},
        },
        {
            "camera": {
                "kind": "uav",
                "pose": {"east_m": 1, "north_m": 2, "up_m": 10},
                "yaw_deg": 90,
                "gimbal_pitch_deg": -45,
                "K": [[200, 0, 160], [0, 200, 120], [0, 0, 1]],
            }
        },
        {
            "platform": "drone",
            "camera_pose": {
                "x": 1,
                "y": 2,
                "z": 10,
                "yaw_rad": 1.5707963267948966,
                "pitch": -45,
                "roll_deg": 0,
            },
            "camera_intrinsics": {"fx_px": 200, "fy_px": 200, "cx_px": 160, "cy_px": 120},
        },
    ],
)
def test_metadata_spellings_are_tolerated(doc: dict) -> None:
    md = parse_metadata(doc, image_size=(320, 240))
    assert md.view is View.AERIAL
    assert md.pose is not None
    assert (md.pose.east_m, md.pose.north_m, md.pose.up_m) == (1, 2, 10)
    assert md.pose.yaw_deg == pytest.approx(90) and md.pose.pitch_deg == -45
    assert (
        md.intrinsics is not None and md.intrinsics.fx_px == 200 and md.intrinsics.height_px == 240
    )


def test_metadata_without_geometry_leaves_none(tmp_path: Path) -> None:
    md = parse_metadata({"scene_seed": 7, "view": "satellite", "pose": {"yaw_deg": 3}})
    assert md.view is None and md.pose is None and md.intrinsics is None and md.scene_id == "7"
    bad = tmp_path / "m.json"
    bad.write_text("{not json")
    with pytest.raises(PerceptionError, match=r"m\.json"):
        read_metadata(bad)


def test_rasterise_matches_pixel_centres() -> None:
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    m = rasterise_polygons([tri], 10, 10)
    rows, cols = np.nonzero(m)
    # A pixel is in when its centre (c + .5, r + .5) is inside or on x + y <= 10: the
    # 45 inside and the 10 whose centres lie on the hypotenuse.
    assert ((cols + 0.5) + (rows + 0.5) <= 10.0 + 1e-9).all()
    assert m.sum() == 55
    assert rasterise_polygons([tri - 0.02], 10, 10).sum() == 45  # those centres now outside


def test_contours_through_boundary_pixel_centres_give_the_mask_back() -> None:
    # What contour tracers (OpenCV, the simulator's label writer) produce: outlines
    # through the centres of the boundary pixels, rounded as YOLO labels are.
    rng = np.random.default_rng(3)
    for _ in range(20):
        truth = np.zeros((60, 80), np.uint8)
        for _ in range(3):
            c = (int(rng.integers(10, 70)), int(rng.integers(10, 50)))
            axes = (int(rng.integers(3, 15)), int(rng.integers(3, 12)))
            cv2.ellipse(truth, c, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        contours, _ = cv2.findContours(truth, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        polys = [np.round((c.reshape(-1, 2) + 0.5) / [80, 60], 6) * [80, 60] for c in contours]
        m = rasterise_polygons(polys, 60, 80)
        # Exact but for one-pixel-wide spurs (zero-area in a polygon) and pinched holes.
        assert (m != truth.astype(bool)).sum() <= 2 < int(truth.sum()) // 10


def test_polygons_sharing_an_edge_neither_overlap_nor_leave_a_gap() -> None:
    left = np.array([[2.0, 2.0], [10.3, 2.0], [10.3, 9.0], [2.0, 9.0]])
    right = np.array([[10.3, 2.0], [17.0, 2.0], [17.0, 9.0], [10.3, 9.0]])
    a = rasterise_polygons([left], 12, 20)
    b = rasterise_polygons([right], 12, 20)
    both = rasterise_polygons(
        [np.array([[2.0, 2.0], [17.0, 2.0], [17.0, 9.0], [2.0, 9.0]])], 12, 20
    )
    assert not (a & b).any()
    assert ((a | b) == both).all() and both.sum() == 15 * 7
