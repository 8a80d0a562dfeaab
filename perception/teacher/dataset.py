"""Writing pseudo-labels as a dataset: Ultralytics YOLO segmentation layout + COCO JSON.

Layout of ``DATASET/`` (what the training command reads, and what Ultralytics reads)::

    data.yaml                      path (absolute), train/val/test, names 0 ground, 1 either, 2 both
    images/<split>/<frame>.<ext>   the frames, copied byte for byte
    labels/<split>/<frame>.txt     one line per occlusion: "cls x1 y1 x2 y2 …" normalised to [0, 1]
    annotations/instances_<split>.json   COCO instances (category id = class index + 1)
    provenance/<frame>.json        per-frame record (see perception.teacher.provenance)
    teach_report.json              the run's totals

An empty label file means "labelled, no occlusion" (a background image). A frame that
could not be labelled gets no image and no label file, only its provenance record, so
a failure is never mistaken for "nothing here".

Polygons: the outer outlines of a mask just inside its pixel edges (holes filled),
simplified with Douglas-Peucker at ``epsilon_px`` (< 0.25 px), so they rasterise back
to the mask. COCO keeps one polygon per connected component;
YOLO wants one polygon per instance, so components are joined into one ring by
zero-width bridges between nearest points (the same trick Ultralytics uses when it
converts COCO), which rasterises back to the union of the parts.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coglance.labels import PLATFORM_LABELS, PlatformLabel
from coglance.perception.teacher.errors import TeacherError

__all__ = [
    "SPLITS",
    "DatasetWriter",
    "Instance",
    "join_polygons",
    "mask_to_polygons",
    "yolo_line",
]

SPLITS = ("train", "val", "test")


def mask_to_polygons(
    mask: np.ndarray, *, epsilon_px: float = 0.2, min_area_px: float = 4.0
) -> list[np.ndarray]:
    """Outer outlines of a bool mask as ``(k, 2)`` float polygons (x, y), k ≥ 3, largest first.

    Coordinates are continuous pixel coordinates (pixel ``(c, r)`` spans
    ``[c, c+1) × [r, r+1)``). Each connected component's outline runs a quarter pixel
    inside its pixels' edges: it is OpenCV's contour of the mask upsampled 2×, through
    the boundary sub-pixels' centres. So every pixel centre of the mask is at least
    0.25 px inside and every other centre at least 0.25 px outside, and after
    Douglas-Peucker simplification at ``epsilon_px`` (< 0.25) the polygon still
    rasterises back — by centre sampling, as the dataset readers do — to the mask with
    its holes filled. Components under ``min_area_px`` pixels are dropped.
    """
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    up = np.repeat(np.repeat(m, 2, axis=0), 2, axis=1)
    contours, _ = cv2.findContours(up, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    _, comp, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    polys = []
    for c in contours:
        x, y = (int(v) // 2 for v in c[0, 0])
        area = int(stats[comp[y, x], cv2.CC_STAT_AREA])
        if area < min_area_px:
            continue
        if epsilon_px > 0:
            c = cv2.approxPolyDP(c, 2 * epsilon_px, True)
        p = (c.reshape(-1, 2).astype(np.float64) + 0.5) / 2
        if len(p) >= 3:
            polys.append((area, p))
    polys.sort(key=lambda t: -t[0])
    return [p for _, p in polys]


def join_polygons(polygons: Sequence[np.ndarray]) -> np.ndarray:
    """One ring visiting every polygon, linked by out-and-back bridges at nearest points.

    Polygon ``i + 1`` is entered from polygon ``i`` at their closest pair of vertices;
    the ring walks each polygon from its entry point all the way round, detouring into
    the next one at its exit point and coming back along the same bridge.
    """
    if not polygons:
        raise ValueError("no polygons to join")
    polys = [np.asarray(p, np.float64) for p in polygons]
    if len(polys) == 1:
        return polys[0]
    # links[i] = (index in polys[i], index in polys[i + 1]) of their nearest vertices
    links = []
    for a, b in itertools.pairwise(polys):
        d = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        links.append((int(i), int(j)))

    def walk(k: int, entry: int) -> list[np.ndarray]:
        p = polys[k]
        n = len(p)
        ring = [p[(entry + t) % n] for t in range(n)] + [p[entry]]
        if k == len(polys) - 1:
            return ring
        exit_i, next_entry = links[k]
        cut = (exit_i - entry) % n
        return ring[: cut + 1] + walk(k + 1, next_entry) + ring[cut:]

    return np.array(walk(0, 0))


def yolo_line(cls: int, polygon_px: np.ndarray, width_px: int, height_px: int) -> str:
    """``"cls x1 y1 x2 y2 …"`` with coordinates normalised to [0, 1], 6 decimals."""
    xy = np.asarray(polygon_px, np.float64) / np.array([width_px, height_px], np.float64)
    xy = xy.clip(0.0, 1.0)
    return f"{cls} " + " ".join(f"{v:.6f}" for v in xy.reshape(-1))


@dataclass(frozen=True, kw_only=True)
class Instance:
    """One labelled occlusion as written: polygons in pixels and where it came from."""

    label: PlatformLabel
    polygons_px: tuple[tuple[float, ...], ...]  # flat x1, y1, x2, y2 … per component
    area_px: int
    bbox_xywh_px: tuple[float, float, float, float]
    keyword: str
    score: float
    turn: int

    @property
    def class_id(self) -> int:
        return PLATFORM_LABELS.index(self.label)

    def as_dict(self) -> dict[str, Any]:
        return {
            "class_id": self.class_id,
            "label": self.label.value,
            "keyword": self.keyword,
            "score": round(self.score, 6),
            "turn": self.turn,
            "area_px": self.area_px,
            "bbox_xywh_px": [round(v, 2) for v in self.bbox_xywh_px],
            "polygons_px": [[round(v, 2) for v in p] for p in self.polygons_px],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Instance:
        bx = d["bbox_xywh_px"]
        return cls(
            label=PlatformLabel(d["label"]),
            polygons_px=tuple(tuple(float(v) for v in p) for p in d["polygons_px"]),
            area_px=int(d["area_px"]),
            bbox_xywh_px=(float(bx[0]), float(bx[1]), float(bx[2]), float(bx[3])),
            keyword=str(d["keyword"]),
            score=float(d["score"]),
            turn=int(d["turn"]),
        )

    @classmethod
    def from_mask(
        cls,
        mask: np.ndarray,
        *,
        label: PlatformLabel,
        keyword: str,
        score: float,
        turn: int,
        epsilon_px: float = 0.2,
        min_area_px: float = 4.0,
    ) -> Instance | None:
        """Polygonise ``mask`` (pieces under ``min_area_px`` dropped); ``None`` if none is left."""
        polys = mask_to_polygons(mask, epsilon_px=epsilon_px, min_area_px=min_area_px)
        if not polys:
            return None
        ys, xs = np.nonzero(mask)
        x0, y0 = float(xs.min()), float(ys.min())
        return cls(
            label=label,
            polygons_px=tuple(tuple(float(v) for v in p.reshape(-1)) for p in polys),
            area_px=int(mask.sum()),
            bbox_xywh_px=(x0, y0, float(xs.max()) - x0 + 1, float(ys.max()) - y0 + 1),
            keyword=keyword,
            score=score,
            turn=turn,
        )


class DatasetWriter:
    """Writes frames and their instances into ``root`` in the layout above."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def prepare(self) -> None:
        """Create the directory tree (all splits, so ``data.yaml`` paths always exist)."""
        if self.root.exists() and not self.root.is_dir():
            raise TeacherError(f"output {str(self.root)!r} exists and is not a directory")
        for sub in ("images", "labels"):
            for split in SPLITS:
                (self.root / sub / split).mkdir(parents=True, exist_ok=True)
        (self.root / "annotations").mkdir(exist_ok=True)
        (self.root / "provenance").mkdir(exist_ok=True)

    def image_path(self, split: str, name: str) -> Path:
        return self.root / "images" / split / name

    def label_path(self, split: str, name: str) -> Path:
        return self.root / "labels" / split / (Path(name).stem + ".txt")

    def write_frame(
        self,
        *,
        split: str,
        source: Path,
        width_px: int,
        height_px: int,
        instances: Sequence[Instance],
        link: bool = False,
    ) -> None:
        """Copy (or link) the frame and write its YOLO label file (atomically: label last).

        With ``link`` the image is a hard link to ``source`` (no copy on disk), else a
        symbolic link, else — across file systems that allow neither — a copy.
        """
        if split not in SPLITS:
            raise TeacherError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
        dest = self.image_path(split, source.name)
        if link:
            _link_or_copy(Path(source), dest)
        else:
            shutil.copyfile(source, dest)
        lines = []
        for inst in instances:
            polys = [np.asarray(p, np.float64).reshape(-1, 2) for p in inst.polygons_px]
            lines.append(yolo_line(inst.class_id, join_polygons(polys), width_px, height_px))
        tmp = self.label_path(split, source.name).with_suffix(".txt.tmp")
        tmp.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
        tmp.replace(self.label_path(split, source.name))

    def remove_frame(self, *, split: str, name: str) -> None:
        """Delete a frame's image and label (a re-run that now fails must not leave stale ones)."""
        for s in SPLITS:
            self.image_path(s, name).unlink(missing_ok=True)
            self.label_path(s, name).unlink(missing_ok=True)

    def write_data_yaml(
        self,
        *,
        comment: str = "Written by coglance teach: pseudo-labels from a VLM teacher.",
        metadata: Path | None = None,
    ) -> Path:
        """``data.yaml`` for Ultralytics: absolute ``path``, split dirs, class names.

        ``metadata`` (optional) is a folder of per-frame metadata JSON to point to
        (``metadata:`` key, read by :mod:`perception.data.yolo`).
        """
        lines = [
            f"# {comment}",
            f"path: {json.dumps(str(self.root.resolve()))}",
            *(f"{s}: images/{s}" for s in SPLITS),
            *([f"metadata: {json.dumps(str(Path(metadata).resolve()))}"] if metadata else []),
            "names:",
            *(f"  {i}: {p.value}" for i, p in enumerate(PLATFORM_LABELS)),
            "",
        ]
        p = self.root / "data.yaml"
        p.write_text("\n".join(lines), encoding="utf-8")
        return p

    def write_coco(self, frames: Sequence[Mapping[str, Any]]) -> dict[str, Path]:
        """One COCO instances file per split from labelled frame records.

        Each record needs ``split``, ``file_name``, ``width_px``, ``height_px`` and
        ``instances`` (a list of :class:`Instance`). Images and annotations are numbered
        in the order given (sorted by file name by the caller for stable ids).
        """
        categories = [
            {"id": i + 1, "name": p.value, "supercategory": "occlusion"}
            for i, p in enumerate(PLATFORM_LABELS)
        ]
        out: dict[str, Path] = {}
        for split in SPLITS:
            images: list[dict[str, Any]] = []
            anns: list[dict[str, Any]] = []
            for f in frames:
                if f["split"] != split:
                    continue
                img_id = len(images) + 1
                images.append(
                    {
                        "id": img_id,
                        "file_name": f["file_name"],
                        "width": f["width_px"],
                        "height": f["height_px"],
                    }
                )
                for inst in f["instances"]:
                    anns.append(
                        {
                            "id": len(anns) + 1,
                            "image_id": img_id,
                            "category_id": inst.class_id + 1,
                            "segmentation": [[round(v, 2) for v in p] for p in inst.polygons_px],
                            "area": float(inst.area_px),
                            "bbox": [round(v, 2) for v in inst.bbox_xywh_px],
                            "iscrowd": 0,
                            "score": round(inst.score, 6),
                            "attributes": {"keyword": inst.keyword, "review_turn": inst.turn},
                        }
                    )
            doc = {
                "info": {"description": "Co-GLANCE teacher pseudo-labels", "version": "1"},
                "images": images,
                "annotations": anns,
                "categories": categories,
            }
            p = self.root / "annotations" / f"instances_{split}.json"
            p.write_text(json.dumps(doc), encoding="utf-8")
            out[split] = p
        return out


def _link_or_copy(source: Path, dest: Path) -> None:
    dest.unlink(missing_ok=True)
    try:
        os.link(source, dest)
        return
    except OSError:
        pass
    try:
        dest.symlink_to(source.resolve())
    except OSError:
        shutil.copyfile(source, dest)
