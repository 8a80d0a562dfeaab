"""Networks, targets and decoding: shapes, sizes, and an oracle round trip.

The oracle test builds the outputs a perfect network would give for known objects
(from the training targets) and decodes them: if targets and decoding disagreed about
centres, strides, box distances, prototype geometry or the letterbox, the objects
would not come back.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from coglance.perception.data.samples import Sample, Task, rasterise_polygons
from coglance.perception.decode import decode_centrenet, mask_iou
from coglance.perception.letterbox import Letterbox
from coglance.perception.models.centernet import OUTPUT_NAMES, InferenceHead, build_model
from coglance.perception.models.losses import collate_targets, compute_loss
from coglance.perception.models.targets import build_targets, centre_of
from coglance.perception.training.augment import prepare_sample
from coglance.perception.training.trainer import ARCHITECTURES


@pytest.mark.parametrize(("task", "k"), [(Task.OCCLUSION, 3), (Task.DETECTOR, 4)])
def test_output_shapes_and_size(task: Task, k: int) -> None:
    net = build_model(task, [str(i) for i in range(k)], ARCHITECTURES["nano"]).eval()
    n_params = sum(p.numel() for p in net.parameters())
    assert n_params < 1_000_000  # "a few million at most": ours is far below
    with torch.no_grad():
        outs = InferenceHead(net)(torch.rand(2, 3, 256, 320))
    shapes = {n: tuple(o.shape) for n, o in zip(OUTPUT_NAMES[task], outs, strict=True)}
    assert shapes["heat"] == (2, 1, 32, 40)
    assert shapes["cls"] == (2, k, 32, 40)
    assert shapes["box"] == (2, 4, 32, 40)
    if task is Task.OCCLUSION:
        assert shapes["coef"] == (2, 16, 32, 40)
        assert shapes["protos"] == (2, 16, 64, 80)
    heat, cls = outs[0], outs[1]
    assert float(heat.min()) >= 0 and float(heat.max()) <= 1
    assert torch.allclose(cls.sum(1), torch.ones(2, 32, 40), atol=1e-5)


def _scene(h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two rectangles touching edge to edge, an L-shape and an ellipse."""
    polys = [
        np.array([[10, 10], [40, 10], [40, 50], [10, 50]], float),
        np.array([[40, 14], [64, 14], [64, 46], [40, 46]], float),
        np.array([[74, 8], [120, 8], [120, 22], [88, 22], [88, 60], [74, 60]], float),
    ]
    t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    polys.append(np.column_stack([40 + 20 * np.cos(t), 75 + 12 * np.sin(t)]))
    masks = np.stack([rasterise_polygons([p], h, w) for p in polys])
    boxes = np.array([[*p.min(0), *p.max(0)] for p in polys])
    return masks, boxes, np.array([1, 1, 2, 0])


def test_centre_is_inside_each_mask_even_for_l_shapes_and_touching_objects() -> None:
    masks, boxes, _ = _scene(96, 128)
    for m, b in zip(masks, boxes, strict=True):
        u, v = centre_of(m, b)
        assert m[int(v), int(u)]


def _oracle(t, k: int, hw: tuple[int, int], stride: int, ps: int) -> dict[str, np.ndarray]:
    """Outputs of a perfect network for targets ``t``."""
    h, w = hw[0] // stride, hw[1] // stride
    n = len(t.class_ids)
    heat = t.heat[None, None].astype(np.float32)
    cls = np.full((1, k, h * w), 1.0 / k, np.float32)
    box = np.zeros((1, 4, h * w), np.float32)
    coef = np.zeros((1, n, h * w), np.float32)
    cx = (t.pos_cell % w) * stride + stride / 2
    cy = (t.pos_cell // w) * stride + stride / 2
    for cell, obj, x, y in zip(t.pos_cell, t.pos_object, cx, cy, strict=True):
        cls[0, :, cell] = np.eye(k)[t.class_ids[obj]]
        x0, y0, x1, y1 = t.boxes[obj]
        box[0, :, cell] = (x - x0, y - y0, x1 - x, y1 - y)
        coef[0, obj, cell] = 1.0
    protos = np.where(t.masks >= 0.5, 10.0, -10.0)[None].astype(np.float32)
    return {
        "heat": heat,
        "cls": cls.reshape(1, k, h, w),
        "box": box.reshape(1, 4, h, w),
        "coef": coef.reshape(1, n, h, w),
        "protos": protos,
    }


@pytest.mark.parametrize("frame_hw", [(96, 128), (90, 160)])
def test_oracle_outputs_decode_back_to_the_objects(frame_hw: tuple[int, int]) -> None:
    in_hw = (96, 128)
    fh, fw = frame_hw
    # Objects drawn in input space, mapped to the frame by the inverse letterbox.
    lb = Letterbox.fit(fw, fh, in_hw[1], in_hw[0])
    masks_in, _, cls = _scene(*in_hw)
    y0, x0 = round(lb.pad_y), round(lb.pad_x)
    y1, x1 = round(lb.pad_y + fh * lb.scale), round(lb.pad_x + fw * lb.scale)
    frame_masks = np.stack(
        [
            cv2.resize(m[y0:y1, x0:x1].astype(np.uint8), (fw, fh), interpolation=cv2.INTER_NEAREST)
            for m in masks_in
        ]
    ).astype(bool)
    rows = [np.nonzero(m) for m in frame_masks]
    frame_boxes = np.array([[c.min(), r.min(), c.max() + 1, r.max() + 1] for r, c in rows], float)
    sample = Sample(
        image_bgr=np.zeros((fh, fw, 3), np.uint8),
        class_ids=cls,
        boxes_px=frame_boxes,
        masks=frame_masks,
    )
    prep = prepare_sample(sample, in_w=in_hw[1], in_h=in_hw[0])
    t = build_targets(
        input_hw=in_hw,
        class_ids=prep.class_ids,
        boxes=prep.boxes,
        masks=prep.masks,
        stride=8,
        proto_stride=4,
    )
    out = _oracle(t, 3, in_hw, 8, 4)
    raw = decode_centrenet(out, letterbox=lb, stride=8, proto_stride=4, threshold=0.9)
    assert len(raw) == len(cls)
    iou = mask_iou(raw.masks, frame_masks)
    best = iou.argmax(1)
    assert sorted(best.tolist()) == list(range(len(cls)))  # one prediction per object
    assert iou.max(1).min() > 0.8
    assert (raw.probs.argmax(1) == cls[best]).all()
    # The touching rectangles stay two instances that do not overlap.
    a, b = raw.masks[list(best).index(0)], raw.masks[list(best).index(1)]
    assert (a & b).sum() < 0.05 * min(a.sum(), b.sum())


def test_loss_is_finite_and_falls_when_fitting_one_image() -> None:
    torch.manual_seed(0)
    net = build_model(Task.OCCLUSION, ["g", "e", "b"], ARCHITECTURES["tiny"])
    masks, boxes, cls = _scene(96, 128)
    t = build_targets(
        input_hw=(96, 128), class_ids=cls, boxes=boxes, masks=masks, stride=8, proto_stride=4
    )
    tgt = collate_targets([t, t])
    x = torch.rand(2, 3, 96, 128)
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    losses = []
    for _ in range(30):
        loss, parts = compute_loss(net(x), tgt, stride=8, proto_stride=4)
        assert set(parts) == {"heat", "cls", "box", "mask"}
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.isfinite(losses).all()
    assert losses[-1] < 0.6 * losses[0]


@pytest.mark.parametrize("with_masks", [True, False])
def test_nothing_above_threshold_decodes_to_nothing(with_masks: bool) -> None:
    out = {
        "heat": np.zeros((1, 1, 12, 16), np.float32),
        "cls": np.full((1, 3, 12, 16), 1 / 3, np.float32),
        "box": np.ones((1, 4, 12, 16), np.float32),
    }
    if with_masks:
        out["coef"] = np.zeros((1, 8, 12, 16), np.float32)
        out["protos"] = np.zeros((1, 8, 24, 32), np.float32)
    raw = decode_centrenet(
        out, letterbox=Letterbox.fit(128, 96, 128, 96), stride=8, proto_stride=4, threshold=0.3
    )
    assert len(raw) == 0 and raw.probs.shape == (0, 3)
    assert (raw.masks is not None) == with_masks
