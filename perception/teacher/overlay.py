"""Lettered mask overlays: what the VLM sees in a self-review turn.

Each candidate is blended over the frame in its own colour, outlined, and marked with
its letter at the mask's most interior point (the maximum of its distance transform),
white on a dark outline so it reads on any background.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from coglance.perception.teacher.contract import mask_letters

__all__ = ["PALETTE_BGR", "letter_anchor", "render_overlay"]


def _palette(n: int) -> tuple[tuple[int, int, int], ...]:
    # Hues spread by the golden angle so neighbouring letters get distant colours.
    out = []
    for i in range(n):
        hue = int((i * 137.508) % 180)
        val = 255 if i % 2 == 0 else 200
        hsv = np.array([[[hue, 230, val]]], np.uint8)
        b, g, r = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
        out.append((int(b), int(g), int(r)))
    return tuple(out)


#: One BGR colour per mask letter a..z.
PALETTE_BGR = _palette(26)


def letter_anchor(mask: np.ndarray) -> tuple[int, int]:
    """The (x, y) pixel deepest inside ``mask`` (where its letter goes)."""
    m = np.pad(mask.astype(np.uint8), 1)
    dist = cv2.distanceTransform(m, cv2.DIST_L2, 3)
    y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return int(x) - 1, int(y) - 1


def render_overlay(
    image_bgr: np.ndarray, masks: Sequence[np.ndarray], *, alpha: float = 0.45
) -> np.ndarray:
    """The frame with ``masks[i]`` coloured and lettered ``"a" + i``.

    Parameters
    ----------
    image_bgr
        ``H×W×3`` uint8 frame (not modified).
    masks
        ``H×W`` bool masks, at most 26.
    alpha
        Opacity of the mask colour.

    Returns
    -------
    numpy.ndarray
        A new ``H×W×3`` uint8 image.
    """
    letters = mask_letters(len(masks))
    out = image_bgr.astype(np.float32)
    h, w = image_bgr.shape[:2]
    for i, m in enumerate(masks):
        colour = np.array(PALETTE_BGR[i], np.float32)
        out[m] = (1.0 - alpha) * out[m] + alpha * colour
    img = np.clip(out, 0, 255).astype(np.uint8)
    thick = max(1, round(min(h, w) / 300))
    scale = max(0.5, min(h, w) / 400)
    for i, m in enumerate(masks):
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, contours, -1, PALETTE_BGR[i], thick + 1, cv2.LINE_AA)
    for i, m in enumerate(masks):
        if not m.any():
            continue
        x, y = letter_anchor(m)
        text = letters[i]
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 2 * thick)
        org = (int(np.clip(x - tw // 2, 0, max(0, w - tw))), int(np.clip(y + th // 2, th, h - 1)))
        cv2.putText(
            img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 4 * thick, cv2.LINE_AA
        )
        cv2.putText(
            img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 2 * thick, cv2.LINE_AA
        )
    return img
