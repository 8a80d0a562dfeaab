"""Training targets for :class:`~perception.models.centernet.CentreNet` (numpy).

For every object in a (letterboxed, augmented) image:

* its *centre*: for a mask, the pixel deepest inside it (maximum of the distance
  transform) — inside the object even for L-shapes and rings, and never on the border
  with a touching neighbour; for a box, the box centre;
* a Gaussian bump on the objectness map around the centre cell (σ ∝ the object's
  size, CenterNet style, at least 4 input pixels), value 1 at the centre cell;
* up to :data:`MAX_POSITIVES` *positive cells* near the centre — cells where this
  object's bump is highest among all objects, at least :data:`POSITIVE_MIN` and (for
  masks) whose centre pixel lies in the mask. Class, box and mask losses are taken at
  these cells, weighted by the bump value.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["MAX_POSITIVES", "POSITIVE_MIN", "Targets", "build_targets", "centre_of"]

MAX_POSITIVES = 9
POSITIVE_MIN = 0.5
_SIGMA_FRACTION = 1.0 / 6.0  # σ = size / 6 (in cells): a 3σ bump spans half the object
# Smallest σ, in input pixels: half a cell at stride 8; at stride 4 a whole cell, so a
# person 6 px wide still gets the 3×3 cells around its centre as positives (with 0.5
# cells it got one, and the stride-4 detector learned its boxes from ~2 cells a frame).
_SIGMA_MIN_PX = 4.0


@dataclass(frozen=True, kw_only=True, eq=False)
class Targets:
    """Targets of one image.

    Attributes
    ----------
    heat
        ``(h, w)`` float32 objectness target at the output stride.
    pos_cell
        ``(P,)`` int64 flat indices ``row * w + col`` of the positive cells.
    pos_object
        ``(P,)`` int64 index of the object each positive cell belongs to.
    pos_weight
        ``(P,)`` float32.
    class_ids
        ``(n,)`` int64, per object.
    boxes
        ``(n, 4)`` float32 ``x0, y0, x1, y1`` input pixels.
    masks
        ``(n, H/ps, W/ps)`` float32 soft masks at prototype resolution, or ``None``.
    """

    heat: np.ndarray
    pos_cell: np.ndarray
    pos_object: np.ndarray
    pos_weight: np.ndarray
    class_ids: np.ndarray
    boxes: np.ndarray
    masks: np.ndarray | None = field(default=None)


def centre_of(mask: np.ndarray | None, box: np.ndarray) -> tuple[float, float]:
    """The object's centre in continuous pixel coordinates (see the module docstring)."""
    if mask is None:
        return (float(box[0] + box[2]) / 2.0, float(box[1] + box[3]) / 2.0)
    x0 = max(int(np.floor(box[0])) - 1, 0)
    y0 = max(int(np.floor(box[1])) - 1, 0)
    x1 = min(int(np.ceil(box[2])) + 1, mask.shape[1])
    y1 = min(int(np.ceil(box[3])) + 1, mask.shape[0])
    crop = np.zeros((y1 - y0 + 2, x1 - x0 + 2), np.uint8)
    crop[1:-1, 1:-1] = mask[y0:y1, x0:x1]
    dist = cv2.distanceTransform(crop, cv2.DIST_L2, 3)
    r, c = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return (float(c - 1 + x0) + 0.5, float(r - 1 + y0) + 0.5)


def build_targets(
    *,
    input_hw: tuple[int, int],
    class_ids: np.ndarray,
    boxes: np.ndarray,
    masks: np.ndarray | None,
    stride: int,
    proto_stride: int | None = None,
) -> Targets:
    """Targets for one image.

    Parameters
    ----------
    input_hw
        Network input ``(H, W)``.
    class_ids, boxes
        ``(n,)`` and ``(n, 4)`` in input pixels.
    masks
        ``(n, H, W)`` bool, or ``None`` for a box-only (detector) target.
    stride, proto_stride
        Output strides of the centre maps and (with masks) of the prototypes.
    """
    H, W = input_hw
    h, w = H // stride, W // stride
    heat = np.zeros((h, w), np.float32)
    owner = np.full((h, w), -1, np.int64)
    owner_val = np.zeros((h, w), np.float32)
    n = len(class_ids)
    gy, gx = np.mgrid[0:h, 0:w]
    centres = np.zeros((n, 2), np.int64)
    bumps = []
    for i in range(n):
        m = None if masks is None else masks[i]
        u, v = centre_of(m, boxes[i])
        cx = min(max(int(u // stride), 0), w - 1)
        cy = min(max(int(v // stride), 0), h - 1)
        centres[i] = (cy, cx)
        bw = max(float(boxes[i, 2] - boxes[i, 0]), 1.0) / stride
        bh = max(float(boxes[i, 3] - boxes[i, 1]), 1.0) / stride
        sx = max(bw * _SIGMA_FRACTION, _SIGMA_MIN_PX / stride)
        sy = max(bh * _SIGMA_FRACTION, _SIGMA_MIN_PX / stride)
        g = np.exp(-(((gx - cx) / sx) ** 2 + ((gy - cy) / sy) ** 2) / 2.0).astype(np.float32)
        g[cy, cx] = 1.0
        bumps.append(g)
        np.maximum(heat, g, out=heat)
        better = g > owner_val
        owner[better] = i
        owner_val[better] = g[better]
    # Where two centres fall in one cell, the later object wins it; keep both peaks at 1.
    for cy, cx in centres:
        heat[cy, cx] = 1.0
    cells, objects, weights = [], [], []
    for i in range(n):
        g = bumps[i]
        ok = (owner == i) & (g >= POSITIVE_MIN)
        if masks is not None:
            # Positive only where the cell's centre pixel is on the object.
            rows = np.minimum(gy * stride + stride // 2, H - 1)
            cols = np.minimum(gx * stride + stride // 2, W - 1)
            ok &= masks[i][rows, cols]
        idx = np.flatnonzero(ok.ravel())
        cy, cx = centres[i]
        peak = cy * w + cx
        if peak not in idx:
            idx = np.append(idx, peak)
        idx = idx[np.argsort(-g.ravel()[idx], kind="stable")][:MAX_POSITIVES]
        cells.append(idx)
        objects.append(np.full(len(idx), i, np.int64))
        weights.append(g.ravel()[idx])
    soft = None
    if masks is not None:
        ps = proto_stride or stride
        soft = np.zeros((n, H // ps, W // ps), np.float32)
        for i in range(n):
            soft[i] = cv2.resize(
                masks[i].astype(np.float32), (W // ps, H // ps), interpolation=cv2.INTER_AREA
            )
    return Targets(
        heat=heat,
        pos_cell=np.concatenate(cells) if cells else np.zeros(0, np.int64),
        pos_object=np.concatenate(objects) if objects else np.zeros(0, np.int64),
        pos_weight=(np.concatenate(weights) if weights else np.zeros(0)).astype(np.float32),
        class_ids=np.asarray(class_ids, np.int64),
        boxes=np.asarray(boxes, np.float32).reshape(-1, 4),
        masks=soft,
    )
