"""Fitting frames to a network input (letterbox) and mapping results back (numpy/OpenCV).

A frame of ``W × H`` pixels is scaled by ``s = min(W_in / W, H_in / H)`` and centred in
the ``W_in × H_in`` input, the rest padded with grey; in continuous pixel coordinates
(:mod:`perception.types`) the map is ``p_in = s · p + pad``. The same affine warp is
used in training (composed with the augmentation), in evaluation and on board, so
every path sees identically resampled pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Letterbox", "affine_index_matrix", "letterbox", "to_input_tensor"]


@dataclass(frozen=True, kw_only=True)
class Letterbox:
    """The frame → input map ``p_in = scale · p + (pad_x, pad_y)`` (continuous px)."""

    scale: float
    pad_x: float
    pad_y: float
    src_w: int
    src_h: int
    in_w: int
    in_h: int

    @classmethod
    def fit(cls, src_w: int, src_h: int, in_w: int, in_h: int) -> Letterbox:
        s = min(in_w / src_w, in_h / src_h)
        return cls(
            scale=s,
            pad_x=(in_w - s * src_w) / 2.0,
            pad_y=(in_h - s * src_h) / 2.0,
            src_w=src_w,
            src_h=src_h,
            in_w=in_w,
            in_h=in_h,
        )

    def matrix(self) -> np.ndarray:
        """``(2, 3)`` continuous-coordinate affine frame → input."""
        return np.array([[self.scale, 0.0, self.pad_x], [0.0, self.scale, self.pad_y]])

    def boxes_to_frame(self, boxes_in: np.ndarray) -> np.ndarray:
        """``(n, 4)`` input-pixel boxes → frame pixels, clipped to the frame."""
        b = np.asarray(boxes_in, np.float64).reshape(-1, 4) - [self.pad_x, self.pad_y] * 2
        b /= self.scale
        return np.clip(b, 0.0, [self.src_w, self.src_h, self.src_w, self.src_h])

    def proto_to_frame_mask(
        self, logits: np.ndarray, proto_stride: float, box_frame: np.ndarray, out: np.ndarray
    ) -> tuple[float, float, float, float] | None:
        """Resample a mask-logit map (input space, ``proto_stride``) into the frame.

        Only the (frame-pixel) box is written — the crop that keeps an instance's mask
        from spilling onto its neighbours (bilinear, logit > 0).

        Parameters
        ----------
        out
            ``(src_h, src_w)`` bool array, all False, that receives the mask.

        Returns
        -------
        tuple | None
            The mask's tight box ``(x0, y0, x1, y1)`` in frame pixels, ``None`` if empty.
        """
        c0 = max(math.floor(box_frame[0]), 0)
        r0 = max(math.floor(box_frame[1]), 0)
        c1 = min(math.ceil(box_frame[2]), self.src_w)
        r1 = min(math.ceil(box_frame[3]), self.src_h)
        if c1 <= c0 or r1 <= r0:
            return None
        # ROI pixel index (x, y) → frame centre (x + c0 + ½) → input → proto index.
        k = self.scale / proto_stride
        m = np.array(
            [
                [k, 0.0, (k * (c0 + 0.5)) + self.pad_x / proto_stride - 0.5],
                [0.0, k, (k * (r0 + 0.5)) + self.pad_y / proto_stride - 0.5],
            ]
        )
        roi = cv2.warpAffine(
            np.ascontiguousarray(logits, np.float32),
            m,
            (c1 - c0, r1 - r0),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        on = roi > 0.0
        cols = np.flatnonzero(on.any(0))
        if not len(cols):
            return None
        rows = np.flatnonzero(on.any(1))
        out[r0:r1, c0:c1] = on
        return (
            float(c0 + cols[0]),
            float(r0 + rows[0]),
            float(c0 + cols[-1] + 1),
            float(r0 + rows[-1] + 1),
        )


def affine_index_matrix(a_cont: np.ndarray) -> np.ndarray:
    """Continuous-coordinate affine → the pixel-index affine OpenCV's warps expect.

    With centres at ``index + ½``: ``p' = A p + t`` becomes
    ``i' = A i + (t + A·½ − ½)``.
    """
    a = np.asarray(a_cont, np.float64)
    lin = a[:, :2]
    t = a[:, 2] + lin @ np.array([0.5, 0.5]) - 0.5
    return np.column_stack([lin, t])


def letterbox(
    image_bgr: np.ndarray, in_w: int, in_h: int, pad_value: int = 114
) -> tuple[np.ndarray, Letterbox]:
    """Fit an image into ``in_w × in_h``; returns the ``(in_h, in_w, 3)`` image and the map."""
    h, w = image_bgr.shape[:2]
    lb = Letterbox.fit(w, h, in_w, in_h)
    out = cv2.warpAffine(
        image_bgr,
        affine_index_matrix(lb.matrix()),
        (in_w, in_h),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(pad_value, pad_value, pad_value),
    )
    return out, lb


def to_input_tensor(image_bgr: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 BGR → ``(1, 3, H, W)`` float32 RGB in ``[0, 1]``."""
    return cv2.dnn.blobFromImage(image_bgr, scalefactor=1.0 / 255.0, swapRB=True)
