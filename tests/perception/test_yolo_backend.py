"""Bring-your-own YOLO: tiny torch modules exported with Ultralytics' output layouts."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from torch import nn

from coglance.errors import PerceptionError
from coglance.labels import PlatformLabel
from coglance.perception.runtime import OcclusionSegmenter, PersonDetector
from coglance.perception.types import Frame

IN_H, IN_W = 64, 128  # model input; proto maps are 16×32 (stride 4)


class FixedHead(nn.Module):
    """Returns fixed tensors (laid out like Ultralytics' raw heads) whatever the image."""

    def __init__(self, *outputs: np.ndarray) -> None:
        super().__init__()
        for i, o in enumerate(outputs):
            self.register_buffer(f"o{i}", torch.from_numpy(o.astype(np.float32)))
        self.n = len(outputs)

    def forward(self, x: torch.Tensor):
        zero = x.mean() * 0.0  # keep the input in the graph
        outs = tuple(getattr(self, f"o{i}") + zero for i in range(self.n))
        return outs if self.n > 1 else outs[0]


def export(module: nn.Module, path: Path, meta: dict[str, str], n_out: int) -> Path:
    names = ["output0", "output1"][:n_out]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the TorchScript exporter's notice
        torch.onnx.export(
            module,
            (torch.zeros(1, 3, IN_H, IN_W),),
            str(path),
            dynamo=False,
            opset_version=17,
            input_names=["images"],
            output_names=names,
        )
    model = onnx.load(str(path))
    for k, v in meta.items():
        e = model.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(model, str(path))
    return path


def candidates(rows: list[tuple[list[float], list[float], list[float]]]) -> np.ndarray:
    """(1, 4 + nc + nm, N) from per-candidate (cx cy w h, class scores, coefficients)."""
    return np.array([[*b, *s, *c] for b, s, c in rows], np.float64).T[None]


SEG_NAMES = "{0: 'tree', 1: 'wall', 2: 'rubble', 3: 'sign'}"
SEG_MAP = {"tree": "ground", "wall": "either", "rubble": "both", "sign": None}


@pytest.fixture(scope="module")
def yolo_seg(tmp_path_factory: pytest.TempPathFactory) -> Path:
    protos = np.full((1, 2, IN_H // 4, IN_W // 4), -10.0)
    yy, xx = np.mgrid[0 : IN_H // 4, 0 : IN_W // 4]
    protos[0, 0][(xx + 0.5 - 10) ** 2 + (yy + 0.5 - 8) ** 2 <= 4**2] = 10.0  # disk at (40, 32) px
    protos[0, 1][4:12, 20:28] = 10.0  # square 80..112 × 16..48 px
    out0 = candidates(
        [
            ([40, 32, 36, 36], [0.9, 0.05, 0.02, 0.01], [1, 0]),  # tree
            ([41, 33, 36, 36], [0.6, 0.30, 0.02, 0.01], [1, 0]),  # duplicate: NMS removes it
            ([96, 32, 32, 32], [0.05, 0.2, 0.7, 0.01], [0, 1]),  # rubble
            ([20, 50, 10, 10], [0.1, 0.1, 0.1, 0.05], [1, 0]),  # below threshold
            ([110, 55, 10, 10], [0.0, 0.0, 0.0, 0.95], [1, 0]),  # a sign: dropped by the map
        ]
    )
    meta = {"names": SEG_NAMES, "stride": "32", "task": "segment", "imgsz": f"[{IN_H}, {IN_W}]"}
    return export(FixedHead(out0, protos), tmp_path_factory.mktemp("y") / "seg.onnx", meta, 2)


@pytest.fixture(scope="module")
def yolo_det(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out0 = candidates(
        [
            ([30, 30, 10, 30], [0.8, 0.1, 0.0], []),  # person
            ([90, 30, 16, 16], [0.1, 0.7, 0.2], []),  # backpack
            ([60, 40, 40, 20], [0.0, 0.0, 0.9], []),  # car: dropped by the map
        ]
    )
    meta = {"names": "{0: 'person', 1: 'backpack', 2: 'car'}", "task": "detect", "stride": "32"}
    return export(FixedHead(out0), tmp_path_factory.mktemp("y") / "det.onnx", meta, 1)


def test_yolo_seg_decodes_masks_nms_and_the_class_map(yolo_seg: Path) -> None:
    seg = OcclusionSegmenter(yolo_seg, threads=1, class_map=SEG_MAP)
    assert seg.conf_threshold == 0.25 and seg.class_names == ("ground", "either", "both")
    preds = seg.predict(Frame(image_bgr=np.zeros((IN_H, IN_W, 3), np.uint8)))
    assert [p.label for p in preds] == [PlatformLabel.GROUND, PlatformLabel.BOTH]
    tree, rubble = preds
    assert tree.confidence == pytest.approx(0.9, abs=1e-6)
    assert tree.probs == pytest.approx(np.array([0.9, 0.05, 0.02]) / 0.97, abs=1e-6)
    assert tree.box.as_tuple() == pytest.approx((22, 14, 58, 50), abs=1e-4)
    yy, xx = np.mgrid[0:IN_H, 0:IN_W]
    disk = (xx + 0.5 - 40) ** 2 + (yy + 0.5 - 32) ** 2 <= 16**2
    assert (tree.mask ^ disk).sum() < 0.1 * disk.sum()
    assert rubble.mask[16:48, 80:112].mean() > 0.9 and rubble.mask.sum() <= 32 * 32 + 64


def test_yolo_seg_letterboxes_frames_of_another_size(yolo_seg: Path) -> None:
    seg = OcclusionSegmenter(yolo_seg, threads=1, class_map=SEG_MAP)
    frame = Frame(image_bgr=np.zeros((2 * IN_H, 2 * IN_W, 3), np.uint8))  # scale 1/2, no pad
    tree = seg.predict(frame)[0]
    assert tree.mask.shape == (2 * IN_H, 2 * IN_W)
    assert tree.box.as_tuple() == pytest.approx((44, 28, 116, 100), abs=1e-4)
    tall = Frame(image_bgr=np.zeros((IN_H, IN_H, 3), np.uint8))  # 64×64 in 128×64: pad 32 each side
    box = seg.predict(tall)[0].box
    assert box.as_tuple() == pytest.approx((0, 14, 26, 50), abs=1e-4)


def test_yolo_seg_without_a_map_needs_label_names(yolo_seg: Path) -> None:
    with pytest.raises(PerceptionError, match="class map"):
        OcclusionSegmenter(yolo_seg)
    with pytest.raises(PerceptionError, match="not among"):
        OcclusionSegmenter(yolo_seg, class_map={"tree": "canopy"})
    with pytest.raises(PerceptionError, match="does not have"):
        OcclusionSegmenter(yolo_seg, class_map={"bush": "ground"})


def test_yolo_detect_maps_classes_and_drops_unmapped(yolo_det: Path) -> None:
    det = PersonDetector(
        yolo_det, threads=1, class_map={"person": "person", "backpack": "bag", "car": None}
    )
    assert det.class_names == ("person", "bag")
    dets = det.predict(Frame(image_bgr=np.zeros((IN_H, IN_W, 3), np.uint8)))
    assert [d.label for d in dets] == ["person", "bag"]
    assert dets[0].box.as_tuple() == pytest.approx((25, 15, 35, 45), abs=1e-4)
    assert dets[0].prob_of("person") == pytest.approx(0.8 / 0.9, abs=1e-6)
    plain = PersonDetector(yolo_det, threads=1)
    assert plain.class_names == ("person", "backpack", "car")
    assert len(plain.predict(Frame(image_bgr=np.zeros((IN_H, IN_W, 3), np.uint8)))) == 3


def test_unsupported_layouts_are_explained(tmp_path: Path) -> None:
    e2e = export(FixedHead(np.zeros((1, 300, 6))), tmp_path / "e2e.onnx", {"names": "{0: 'a'}"}, 1)
    with pytest.raises(PerceptionError, match="end-to-end"):
        PersonDetector(e2e)
    lying = export(
        FixedHead(candidates([([1, 1, 1, 1], [0.9], [])])),
        tmp_path / "l.onnx",
        {"names": "{0: 'a'}", "task": "segment"},
        1,
    )
    with pytest.raises(PerceptionError, match="task=segment"):
        PersonDetector(lying)
