"""Label file formats other tools read: YOLO segmentation/detection lines and COCO.

* **YOLO segmentation** (Ultralytics): one ``.txt`` per image, one line per instance,
  ``class x1 y1 x2 y2 …`` with coordinates normalised to ``[0, 1]`` by image width and
  height. An instance split into several visible pieces becomes one polygon whose
  pieces are joined by zero-width bridges (the convention Ultralytics' own COCO
  converter uses), so it stays one instance.
* **YOLO detection**: ``class cx cy w h`` normalised.
* **COCO instances**: ``images``, ``annotations`` (``segmentation`` as a list of
  polygons ``[x1, y1, x2, y2, …]`` in pixels, ``area`` = mask pixel count, ``bbox`` =
  ``[x, y, w, h]``, ``iscrowd`` 0) and ``categories``.

Polygon vertices are pixel centres of the mask's boundary in continuous pixel
coordinates (``column + 0.5``, ``row + 0.5``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

__all__ = [
    "CocoBuilder",
    "join_pieces",
    "mask_polygons",
    "yolo_box_line",
    "yolo_polygon_line",
]


def mask_polygons(
    mask: np.ndarray, *, min_area_px: int, epsilon_px: float = 0.7
) -> list[np.ndarray]:
    """Outer boundaries of a mask's pieces at least ``min_area_px`` pixels big.

    Returns ``(k, 2)`` float arrays (``k >= 3``) in continuous pixel coordinates,
    largest piece first.
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    n_labels, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    out: list[tuple[int, np.ndarray]] = []
    for c in contours:
        x, y = int(c[0, 0, 0]), int(c[0, 0, 1])
        area = int(stats[labels[y, x], cv2.CC_STAT_AREA]) if n_labels > 1 else 0
        if area < min_area_px:
            continue
        approx = cv2.approxPolyDP(c, epsilon_px, True).reshape(-1, 2).astype(float)
        if len(approx) < 3:
            continue
        out.append((area, approx + 0.5))
    out.sort(key=lambda t: -t[0])
    return [p for _, p in out]


def join_pieces(pieces: Sequence[np.ndarray]) -> np.ndarray:
    """One ring through several polygons, joined at their closest vertices."""
    ring = np.asarray(pieces[0], dtype=float)
    for piece in pieces[1:]:
        p = np.asarray(piece, dtype=float)
        d = ((ring[:, None, :] - p[None, :, :]) ** 2).sum(-1)
        a, b = np.unravel_index(int(np.argmin(d)), d.shape)
        rolled = np.roll(p, -int(b), axis=0)
        ring = np.concatenate([ring[: a + 1], rolled, rolled[:1], ring[a:]])
    return ring


def _norm(values: np.ndarray) -> str:
    return " ".join(f"{v:.6f}" for v in np.clip(values, 0.0, 1.0).ravel())


def yolo_polygon_line(class_id: int, polygon: np.ndarray, width_px: int, height_px: int) -> str:
    """``class x1 y1 …`` normalised (YOLO segmentation)."""
    xy = np.asarray(polygon, dtype=float) / [width_px, height_px]
    return f"{class_id} {_norm(xy)}"


def yolo_box_line(class_id: int, box_px: Sequence[float], width_px: int, height_px: int) -> str:
    """``class cx cy w h`` normalised (YOLO detection) from ``(x0, y0, x1, y1)`` pixels."""
    x0, y0, x1, y1 = box_px
    v = np.array(
        [
            (x0 + x1) / 2 / width_px,
            (y0 + y1) / 2 / height_px,
            (x1 - x0) / width_px,
            (y1 - y0) / height_px,
        ]
    )
    return f"{class_id} {_norm(v)}"


class CocoBuilder:
    """Accumulates one COCO instances document.

    Parameters
    ----------
    categories
        Category names; their ids are 1, 2, … in this order.
    description
        ``info.description``.
    """

    def __init__(self, categories: Sequence[str], *, description: str) -> None:
        self.categories = [
            {"id": i + 1, "name": c, "supercategory": "occlusion"} for i, c in enumerate(categories)
        ]
        self.info = {"description": description, "version": "1.0"}
        self.images: list[dict[str, Any]] = []
        self.annotations: list[dict[str, Any]] = []

    def add_image(self, file_name: str, width_px: int, height_px: int, **extra: Any) -> int:
        image_id = len(self.images) + 1
        self.images.append(
            {
                "id": image_id,
                "file_name": file_name,
                "width": width_px,
                "height": height_px,
                **extra,
            }
        )
        return image_id

    def add_instance(
        self,
        image_id: int,
        category_id: int,
        pieces: Sequence[np.ndarray],
        *,
        area_px: int,
        box_px: Sequence[float],
        **extra: Any,
    ) -> None:
        x0, y0, x1, y1 = box_px
        self.annotations.append(
            {
                "id": len(self.annotations) + 1,
                "image_id": image_id,
                "category_id": category_id,
                "segmentation": [[round(float(v), 2) for v in p.ravel()] for p in pieces],
                "area": int(area_px),
                "bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)],
                "iscrowd": 0,
                **extra,
            }
        )

    def document(self) -> dict[str, Any]:
        return {
            "info": self.info,
            "images": self.images,
            "annotations": self.annotations,
            "categories": self.categories,
        }
