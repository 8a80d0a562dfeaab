"""Training-time augmentation and the sample → network-input pipeline (numpy/OpenCV).

Photometric jitter (hue, saturation, brightness, contrast, sensor noise, blur) is
applied to the source image; then one affine warp does the geometric augmentation
(horizontal flip, scale, small rotation, translation) *and* the letterbox into the
network input, so the image is resampled once. Masks go through the same warp
(nearest neighbour); boxes of box-only objects through their corners. Objects left
mostly outside the input are dropped. Flips and small rotations do not change a
platform label or a person/distractor class.

All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from coglance.perception.data.samples import Sample
from coglance.perception.letterbox import Letterbox, affine_index_matrix

__all__ = ["AugmentConfig", "Prepared", "prepare_sample"]

# Keep an object only if this share of it (area after the warp) stays in the input.
_MIN_KEPT_FRACTION = 0.35
_MIN_SIDE_PX = 2.0


@dataclass(frozen=True, kw_only=True)
class AugmentConfig:
    flip_prob: float = 0.5
    scale_range: tuple[float, float] = (0.75, 1.3)
    rotate_deg: float = 5.0
    translate_frac: float = 0.1
    hue_deg: float = 8.0
    saturation: float = 0.35
    brightness: float = 0.3
    contrast: float = 0.25
    noise_std_max: float = 6.0
    noise_prob: float = 0.5
    blur_prob: float = 0.15


@dataclass(frozen=True, kw_only=True, eq=False)
class Prepared:
    """A sample in network-input space: ``image`` ``(H, W, 3)`` uint8 BGR, objects in input px."""

    image: np.ndarray
    class_ids: np.ndarray
    boxes: np.ndarray
    masks: np.ndarray | None


def _photometric(img: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    # Lookup tables on uint8 channels (as Ultralytics does): a few OpenCV calls per image.
    ramp = np.arange(256, dtype=np.float32)
    dh = rng.uniform(-cfg.hue_deg, cfg.hue_deg) / 2.0  # OpenCV hue is degrees / 2
    fs = rng.uniform(1 - cfg.saturation, 1 + cfg.saturation)
    fv = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    h, s, v = cv2.split(cv2.cvtColor(img, cv2.COLOR_BGR2HSV))
    lut_h = np.mod(ramp + dh, 180.0).astype(np.uint8)
    lut_s = np.clip(ramp * fs, 0, 255).astype(np.uint8)
    lut_v = np.clip(ramp * fv, 0, 255).astype(np.uint8)
    hsv = cv2.merge([cv2.LUT(h, lut_h), cv2.LUT(s, lut_s), cv2.LUT(v, lut_v)])
    out = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    c = rng.uniform(1 - cfg.contrast, 1 + cfg.contrast)
    mean = float(out.mean())
    out = cv2.LUT(out, np.clip((ramp - mean) * c + mean, 0, 255).astype(np.uint8))
    sigma = rng.uniform(0.0, cfg.noise_std_max)
    seed = int(rng.integers(2**31))  # drawn always, so later draws do not depend on sigma
    if sigma > 0.5 and rng.random() < cfg.noise_prob:
        # OpenCV's Gaussian generator is ~3× faster than numpy's; seeded from ours.
        cv2.setRNGSeed(seed)
        noise = np.empty(out.shape, np.int16)
        cv2.randn(noise, 0.0, sigma)  # type: ignore[call-overload]
        out = np.clip(out.astype(np.int16) + noise, 0, 255).astype(np.uint8)
    if rng.random() < cfg.blur_prob:
        out = cv2.GaussianBlur(out, (3, 3), 0)
    return out


def _geometry(
    src_w: int, src_h: int, in_w: int, in_h: int, cfg: AugmentConfig | None, rng
) -> np.ndarray:
    """``(2, 3)`` continuous affine source → input."""
    base = Letterbox.fit(src_w, src_h, in_w, in_h)
    if cfg is None:
        return base.matrix()
    flip = -1.0 if rng.random() < cfg.flip_prob else 1.0
    s = base.scale * rng.uniform(*cfg.scale_range)
    th = math.radians(rng.uniform(-cfg.rotate_deg, cfg.rotate_deg))
    tx = rng.uniform(-cfg.translate_frac, cfg.translate_frac) * in_w
    ty = rng.uniform(-cfg.translate_frac, cfg.translate_frac) * in_h
    centre = np.array([[1, 0, -src_w / 2], [0, 1, -src_h / 2], [0, 0, 1]], float)
    mirror = np.diag([flip, 1.0, 1.0])
    rot = np.array(
        [
            [s * math.cos(th), -s * math.sin(th), 0],
            [s * math.sin(th), s * math.cos(th), 0],
            [0, 0, 1],
        ]
    )
    place = np.array([[1, 0, in_w / 2 + tx], [0, 1, in_h / 2 + ty], [0, 0, 1]], float)
    return (place @ rot @ mirror @ centre)[:2]


def prepare_sample(
    sample: Sample,
    *,
    in_w: int,
    in_h: int,
    rng: np.random.Generator | None = None,
    cfg: AugmentConfig | None = None,
    pad_value: int = 114,
) -> Prepared:
    """Letterbox (and, with ``rng`` and ``cfg``, augment) a sample into the input size."""
    img = sample.image_bgr
    src_h, src_w = img.shape[:2]
    augment = rng is not None and cfg is not None
    if augment:
        img = _photometric(img, cfg, rng)  # type: ignore[arg-type]
    a = _geometry(src_w, src_h, in_w, in_h, cfg if augment else None, rng)
    m = affine_index_matrix(a)
    out = cv2.warpAffine(
        img,
        m,
        (in_w, in_h),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(pad_value,) * 3,
    )
    det = abs(float(np.linalg.det(a[:, :2])))
    keep, boxes, masks = [], [], []
    if sample.masks is not None:
        for i, mk in enumerate(sample.masks):
            w = cv2.warpAffine(mk.view(np.uint8), m, (in_w, in_h), flags=cv2.INTER_NEAREST)
            area = cv2.countNonZero(w)
            if area == 0 or area < _MIN_KEPT_FRACTION * det * cv2.countNonZero(mk.view(np.uint8)):
                continue
            x, y, bw, bh = cv2.boundingRect(w)
            box = np.array([x, y, x + bw, y + bh], float)
            keep.append(i)
            boxes.append(box)
            masks.append(w.astype(bool))
    else:
        for i, b in enumerate(sample.boxes_px):
            corners = np.array([[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]])
            p = corners @ a[:, :2].T + a[:, 2]
            full = np.array([*p.min(0), *p.max(0)])
            clipped = np.clip(full, 0, [in_w, in_h, in_w, in_h])
            fa = (full[2] - full[0]) * (full[3] - full[1])
            ca = (clipped[2] - clipped[0]) * (clipped[3] - clipped[1])
            if (
                clipped[2] - clipped[0] < _MIN_SIDE_PX
                or clipped[3] - clipped[1] < _MIN_SIDE_PX
                or ca < _MIN_KEPT_FRACTION * fa
            ):
                continue
            keep.append(i)
            boxes.append(clipped)
    ids = sample.class_ids[np.array(keep, np.int64)] if keep else np.zeros(0, np.int64)
    return Prepared(
        image=out,
        class_ids=ids.astype(np.int64),
        boxes=np.array(boxes, np.float64).reshape(-1, 4),
        masks=np.array(masks, bool).reshape(-1, in_h, in_w) if sample.masks is not None else None,
    )
