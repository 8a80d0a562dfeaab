"""Training losses for :class:`~perception.models.centernet.CentreNet`.

* objectness: CenterNet's penalty-reduced focal loss on the heatmap, per object;
* class: cross-entropy at the positive cells, weighted by their bump value;
* box: GIoU loss of the box decoded at each positive cell;
* mask (occlusion): binary cross-entropy plus Dice between
  ``sigmoid(coef · protos)`` and the true mask, inside the true box (YOLACT's crop),
  normalised by the box area so small occluders count as much as large ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from coglance.perception.models.targets import Targets

__all__ = ["BatchTargets", "LossWeights", "collate_targets", "compute_loss"]


@dataclass(frozen=True, kw_only=True)
class LossWeights:
    heat: float = 1.0
    cls: float = 1.0
    box: float = 2.0
    mask: float = 2.0


@dataclass(frozen=True, kw_only=True, eq=False)
class BatchTargets:
    """Targets of a batch as tensors; object indices are global over the batch."""

    heat: torch.Tensor  # (B, 1, h, w)
    pos_batch: torch.Tensor  # (P,)
    pos_cell: torch.Tensor  # (P,)
    pos_object: torch.Tensor  # (P,)
    pos_weight: torch.Tensor  # (P,)
    class_ids: torch.Tensor  # (N,)
    boxes: torch.Tensor  # (N, 4)
    masks: torch.Tensor | None  # (N, Hp, Wp)
    num_objects: int


def collate_targets(targets: Sequence[Targets]) -> BatchTargets:
    """Stack per-image targets into batch tensors."""
    offset = 0
    pb, pc, po, pw, cl, bx, mk = [], [], [], [], [], [], []
    for b, t in enumerate(targets):
        pb.append(np.full(len(t.pos_cell), b, np.int64))
        pc.append(t.pos_cell)
        po.append(t.pos_object + offset)
        pw.append(t.pos_weight)
        cl.append(t.class_ids)
        bx.append(t.boxes)
        if t.masks is not None:
            mk.append(t.masks)
        offset += len(t.class_ids)
    has_masks = targets[0].masks is not None
    return BatchTargets(
        heat=torch.from_numpy(np.stack([t.heat for t in targets])[:, None]),
        pos_batch=torch.from_numpy(np.concatenate(pb)),
        pos_cell=torch.from_numpy(np.concatenate(pc)),
        pos_object=torch.from_numpy(np.concatenate(po)),
        pos_weight=torch.from_numpy(np.concatenate(pw)),
        class_ids=torch.from_numpy(np.concatenate(cl)),
        boxes=torch.from_numpy(np.concatenate(bx).reshape(-1, 4)),
        masks=torch.from_numpy(np.concatenate(mk)) if has_masks else None,
        num_objects=offset,
    )


def _focal(logit: torch.Tensor, target: torch.Tensor, num: int) -> torch.Tensor:
    p = torch.sigmoid(logit).clamp(1e-4, 1 - 1e-4)
    pos = target.eq(1.0).float()
    neg = 1.0 - pos
    pos_loss = -torch.log(p) * (1 - p) ** 2 * pos
    neg_loss = -torch.log(1 - p) * p**2 * (1 - target) ** 4 * neg
    return (pos_loss.sum() + neg_loss.sum()) / max(num, 1)


def _giou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    ix0 = torch.maximum(a[:, 0], b[:, 0])
    iy0 = torch.maximum(a[:, 1], b[:, 1])
    ix1 = torch.minimum(a[:, 2], b[:, 2])
    iy1 = torch.minimum(a[:, 3], b[:, 3])
    inter = (ix1 - ix0).clamp(min=0) * (iy1 - iy0).clamp(min=0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a + area_b - inter + 1e-6
    ex0 = torch.minimum(a[:, 0], b[:, 0])
    ey0 = torch.minimum(a[:, 1], b[:, 1])
    ex1 = torch.maximum(a[:, 2], b[:, 2])
    ey1 = torch.maximum(a[:, 3], b[:, 3])
    enclose = (ex1 - ex0) * (ey1 - ey0) + 1e-6
    return inter / union - (enclose - union) / enclose


def _gather(t: torch.Tensor, batch: torch.Tensor, cell: torch.Tensor) -> torch.Tensor:
    """``(B, C, h, w)`` → ``(P, C)`` at the given batch indices and flat cells."""
    b, c, h, w = t.shape
    return t.reshape(b, c, h * w)[batch, :, cell]


def compute_loss(
    out: dict[str, torch.Tensor],
    tgt: BatchTargets,
    *,
    stride: int,
    proto_stride: int,
    weights: LossWeights = LossWeights(),
) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts (as floats, for logging)."""
    heat_logit = out["heat_logit"].float()
    parts: dict[str, torch.Tensor] = {"heat": _focal(heat_logit, tgt.heat, tgt.num_objects)}
    zero = heat_logit.sum() * 0.0
    if len(tgt.pos_cell):
        w = tgt.pos_weight
        wsum = w.sum().clamp(min=1e-6)
        logits = _gather(out["cls_logit"].float(), tgt.pos_batch, tgt.pos_cell)
        labels = tgt.class_ids[tgt.pos_object]
        parts["cls"] = (F.cross_entropy(logits, labels, reduction="none") * w).sum() / wsum
        width = out["box"].shape[3]
        ltrb = _gather(out["box"].float(), tgt.pos_batch, tgt.pos_cell)
        cx = (tgt.pos_cell % width).float() * stride + stride / 2.0
        cy = torch.div(tgt.pos_cell, width, rounding_mode="floor").float() * stride + stride / 2.0
        pred = torch.stack([cx - ltrb[:, 0], cy - ltrb[:, 1], cx + ltrb[:, 2], cy + ltrb[:, 3]], 1)
        true = tgt.boxes[tgt.pos_object]
        parts["box"] = ((1.0 - _giou(pred, true)) * w).sum() / wsum
        if "coef" in out and tgt.masks is not None:
            parts["mask"] = _mask_loss(out, tgt, proto_stride)
        elif "coef" in out:
            parts["mask"] = zero
    else:
        parts["cls"] = zero
        parts["box"] = zero
        if "coef" in out:
            parts["mask"] = zero
    total = sum(getattr(weights, k) * v for k, v in parts.items())
    assert isinstance(total, torch.Tensor)
    return total, {k: float(v.detach()) for k, v in parts.items()}


def _mask_loss(out: dict[str, torch.Tensor], tgt: BatchTargets, proto_stride: int) -> torch.Tensor:
    assert tgt.masks is not None
    protos = out["protos"].float()  # (B, M, Hp, Wp)
    b, m, hp, wp = protos.shape
    coef = _gather(out["coef"].float(), tgt.pos_batch, tgt.pos_cell)  # (P, M)
    flat = protos.reshape(b, m, hp * wp)
    # One matrix product per image keeps memory at P × Hp·Wp; positives are stored in
    # batch order (collate_targets), so concatenating per image keeps their order.
    counts = torch.bincount(tgt.pos_batch, minlength=b).tolist()
    chunks = torch.split(coef, counts)
    logits = torch.cat([c @ flat[i] for i, c in enumerate(chunks) if len(c)]).reshape(-1, hp, wp)
    true = tgt.masks[tgt.pos_object]
    boxes = tgt.boxes[tgt.pos_object] / proto_stride
    xs = torch.arange(wp, dtype=torch.float32) + 0.5
    ys = torch.arange(hp, dtype=torch.float32) + 0.5
    inside = (
        (xs[None, None, :] >= boxes[:, 0, None, None] - 1)
        & (xs[None, None, :] <= boxes[:, 2, None, None] + 1)
        & (ys[None, :, None] >= boxes[:, 1, None, None] - 1)
        & (ys[None, :, None] <= boxes[:, 3, None, None] + 1)
    ).float()
    area = inside.sum(dim=(1, 2)).clamp(min=1.0)
    bce = F.binary_cross_entropy_with_logits(logits, true, reduction="none")
    bce = (bce * inside).sum(dim=(1, 2)) / area
    prob = torch.sigmoid(logits) * inside
    dice = 1.0 - (2.0 * (prob * true).sum(dim=(1, 2)) + 1.0) / (
        prob.sum(dim=(1, 2)) + (true * inside).sum(dim=(1, 2)) + 1.0
    )
    w = tgt.pos_weight
    return ((bce + dice) * w).sum() / w.sum().clamp(min=1e-6)
