"""Small synthetic datasets drawn with OpenCV, in the formats the readers accept.

Occlusion data: on a noisy textured background, 2–4 filled shapes whose *shape* gives
the platform label — ellipse = ``ground``, rectangle = ``either``, triangle = ``both`` —
in random colours (so colour is no cue); some pairs of rectangles touch edge to edge,
the case where separate instances matter. Detector data: small blobs = ``person``,
thin tall bars = ``post``, squares = ``crate``. Written as YOLO (polygons / boxes),
optionally COCO (polygons or RLE) and per-frame metadata JSON.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from coglance.perception.data.rle import rle_encode
from coglance.perception.data.samples import rasterise_polygons

OCCLUSION_NAMES = ("ground", "either", "both")
DETECTOR_NAMES = ("person", "post", "crate")


@dataclass
class Obj:
    cls: int
    polygon: np.ndarray  # (N, 2) continuous pixel coordinates


def _background(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    base = rng.integers(60, 200, 3).astype(np.float32)
    grad = np.linspace(-30, 30, w, dtype=np.float32)[None, :, None]
    img = base[None, None, :] + grad + rng.normal(0, 12, (h, w, 3)).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def _colour(rng: np.random.Generator, bg: np.ndarray) -> tuple[int, int, int]:
    while True:
        c = rng.integers(0, 256, 3)
        if np.abs(c - bg.reshape(-1, 3).mean(0)).sum() > 120:
            return (int(c[0]), int(c[1]), int(c[2]))


def _shape(cls: int, cx: float, cy: float, rx: float, ry: float) -> np.ndarray:
    if cls == 0:  # ellipse
        t = np.linspace(0, 2 * math.pi, 24, endpoint=False)
        return np.column_stack([cx + rx * np.cos(t), cy + ry * np.sin(t)])
    if cls == 1:  # rectangle
        return np.array(
            [[cx - rx, cy - ry], [cx + rx, cy - ry], [cx + rx, cy + ry], [cx - rx, cy + ry]]
        )
    return np.array([[cx, cy - ry], [cx + rx, cy + ry], [cx - rx, cy + ry]])  # triangle


def _boxes_clear(box, boxes, gap: float) -> bool:
    for b in boxes:
        if not (
            box[2] + gap <= b[0]
            or b[2] + gap <= box[0]
            or box[3] + gap <= b[1]
            or b[3] + gap <= box[1]
        ):
            return False
    return True


Box = tuple[float, float, float, float]


def _place(
    rng: np.random.Generator,
    w: int,
    h: int,
    want: int,
    gap: float,
    pick: Callable[[], tuple[int, int, float, float]],
    neighbour: Callable[[Obj, Box, list[Box]], tuple[Obj, Box] | None] | None = None,
) -> list[Obj]:
    """Rejection-sample up to ``want`` objects whose boxes keep ``gap`` px apart.

    ``pick()`` gives ``(class, shape, rx, ry)``; ``neighbour`` may add an object that
    touches the one just placed (exempt from the gap with it).
    """
    objs: list[Obj] = []
    boxes: list[Box] = []
    for _ in range(60):
        if len(objs) >= want:
            break
        cls, shape, rx, ry = pick()
        cx = rng.uniform(rx + 1, w - rx - 1)
        cy = rng.uniform(ry + 1, h - ry - 1)
        box = (cx - rx, cy - ry, cx + rx, cy + ry)
        if not _boxes_clear(box, boxes, gap):
            continue
        objs.append(Obj(cls, _shape(shape, cx, cy, rx, ry)))
        boxes.append(box)
        extra = neighbour(objs[-1], box, boxes[:-1]) if neighbour and len(objs) < want else None
        if extra is not None:
            objs.append(extra[0])
            boxes.append(extra[1])
    return objs


def _paint(rng: np.random.Generator, img: np.ndarray, objs: list[Obj]) -> np.ndarray:
    h, w = img.shape[:2]
    for o in objs:
        img[rasterise_polygons([o.polygon], h, w)] = _colour(rng, img)
    return img


def occlusion_scene(rng: np.random.Generator, w: int, h: int) -> tuple[np.ndarray, list[Obj]]:
    img = _background(rng, w, h)

    def pick() -> tuple[int, int, float, float]:
        cls = int(rng.integers(0, 3))
        return cls, cls, rng.uniform(0.09, 0.18) * w, rng.uniform(0.12, 0.25) * h

    def touching(o: Obj, box: Box, others: list[Box]) -> tuple[Obj, Box] | None:
        # Sometimes a second rectangle against this rectangle's right edge.
        if o.cls != 1 or rng.random() >= 0.5:
            return None
        rx2 = rng.uniform(0.07, 0.12) * w
        cy, ry = (box[1] + box[3]) / 2, (box[3] - box[1]) / 2 * 0.8
        box2 = (box[2], cy - ry, box[2] + 2 * rx2, cy + ry)
        if box2[2] >= w - 1 or not _boxes_clear(box2, others, 3.0):
            return None
        return Obj(1, _shape(1, box[2] + rx2, cy, rx2, ry)), box2

    objs = _place(rng, w, h, int(rng.integers(2, 5)), 3.0, pick, touching)
    return _paint(rng, img, objs), objs


def detector_scene(rng: np.random.Generator, w: int, h: int) -> tuple[np.ndarray, list[Obj]]:
    img = _background(rng, w, h)
    aspect = {0: (0.45, 1.0), 1: (0.3, 1.1), 2: (0.7, 0.7)}  # person, post, crate

    def pick() -> tuple[int, int, float, float]:
        cls = int(rng.integers(0, 3))
        s = rng.uniform(0.16, 0.26) * h
        return cls, 0 if cls == 0 else 1, s * aspect[cls][0], s * aspect[cls][1]

    objs = _place(rng, w, h, int(rng.integers(2, 6)), 2.0, pick)
    return _paint(rng, img, objs), objs


def _metadata(i: int, w: int, h: int) -> dict:
    aerial = i % 2 == 0
    return {
        "frame": i,
        "camera": {
            "view": "aerial" if aerial else "ground",
            "pose": {
                "position_enu_m": [1.0 * i, -2.0, 10.0 if aerial else 0.5],
                "yaw_deg": 30.0,
                "pitch_deg": -45.0 if aerial else -5.0,
                "roll_deg": 0.0,
            },
            "intrinsics": {
                "fx": w * 0.8,
                "fy": w * 0.8,
                "cx": w / 2,
                "cy": h / 2,
                "width": w,
                "height": h,
            },
        },
    }


def write_dataset(
    root: Path,
    *,
    task: str,
    splits: dict[str, int],
    size: tuple[int, int] = (128, 96),
    seed: int = 0,
    coco: str | None = None,
    metadata: bool = False,
) -> Path:
    """Draw and write a dataset; returns ``root``.

    Parameters
    ----------
    task
        ``"occlusion"`` or ``"detector"``.
    splits
        Images per split, e.g. ``{"train": 48, "val": 16}``.
    coco
        Also write ``annotations/instances_<split>.json`` with ``"polygon"`` or ``"rle"``
        segmentations.
    metadata
        Write ``metadata/<split>/<stem>.json`` (alternating aerial / ground views).
    """
    w, h = size
    names = OCCLUSION_NAMES if task == "occlusion" else DETECTOR_NAMES
    scene = occlusion_scene if task == "occlusion" else detector_scene
    root.mkdir(parents=True, exist_ok=True)
    yaml_lines = ["path: .", *(f"{s}: images/{s}" for s in splits), f"names: {list(names)}"]
    (root / "data.yaml").write_text("\n".join(yaml_lines) + "\n")
    for split_no, (split, n) in enumerate(splits.items()):
        rng = np.random.default_rng([seed, split_no])
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        coco_doc = {
            "images": [],
            "annotations": [],
            "categories": [{"id": k + 1, "name": nm} for k, nm in enumerate(names)],
        }
        for i in range(n):
            img, objs = scene(rng, w, h)
            stem = f"{split}_{i:04d}"
            cv2.imwrite(str(root / "images" / split / f"{stem}.png"), img)
            lines = []
            for o in objs:
                p = o.polygon / np.array([w, h])
                if task == "occlusion":
                    lines.append(" ".join([str(o.cls), *(f"{v:.6f}" for v in p.ravel())]))
                else:
                    x0, y0 = p.min(0)
                    x1, y1 = p.max(0)
                    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
                    lines.append(f"{o.cls} {cx:.6f} {cy:.6f} {x1 - x0:.6f} {y1 - y0:.6f}")
            (root / "labels" / split / f"{stem}.txt").write_text("\n".join(lines) + "\n")
            if metadata:
                md = root / "metadata" / split
                md.mkdir(parents=True, exist_ok=True)
                (md / f"{stem}.json").write_text(json.dumps(_metadata(i, w, h)))
            if coco:
                iid = i + 1
                coco_doc["images"].append(
                    {"id": iid, "file_name": f"{stem}.png", "width": w, "height": h}
                )
                for o in objs:
                    x0, y0 = o.polygon.min(0)
                    x1, y1 = o.polygon.max(0)
                    if coco == "rle":
                        seg = rle_encode(rasterise_polygons([o.polygon], h, w))
                    else:
                        seg = [[float(v) for v in o.polygon.ravel()]]
                    coco_doc["annotations"].append(
                        {
                            "id": len(coco_doc["annotations"]) + 1,
                            "image_id": iid,
                            "category_id": o.cls + 1,
                            "segmentation": seg,
                            "bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)],
                            "iscrowd": 0,
                        }
                    )
        if coco:
            (root / "annotations").mkdir(exist_ok=True)
            (root / "annotations" / f"instances_{split}.json").write_text(json.dumps(coco_doc))
    return root
