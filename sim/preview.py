"""Contact sheets: sample frames with their labels drawn on, for a person to look at.

Occlusion masks are filled in their label's colour (``ground`` cyan, ``either`` yellow,
``both`` magenta) with the first letter of the label at their centre; person boxes are
red and distractor boxes blue, each with the visible fraction when it is known. Sheets
are made either from freshly rendered scenes (:func:`render_sheet`) or from the label
files of a dataset on disk (:func:`dataset_sheet`), so what is drawn is what a model
would read.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from coglance.errors import SimulationError
from coglance.labels import PLATFORM_LABELS
from coglance.sim.dataset import (
    DETECT_CLASSES,
    DatasetConfig,
    mask_pieces,
    plan_scenes,
    scene_frames,
)
from coglance.sim.formats import join_pieces

__all__ = ["LABEL_COLORS", "Tile", "dataset_sheet", "draw_tile", "render_sheet", "sheet"]

#: RGB overlay colour per platform label value.
LABEL_COLORS = {"ground": (0, 220, 255), "either": (255, 220, 0), "both": (255, 0, 200)}
_BOX_COLORS = {"person": (255, 40, 40), "distractor": (60, 120, 255)}


@dataclass(frozen=True)
class Tile:
    """One frame to draw: RGB image, labelled polygons, labelled boxes and a caption."""

    rgb: np.ndarray
    polygons: Sequence[tuple[str, np.ndarray]]  # (label value, (k, 2) pixels)
    boxes: Sequence[tuple[str, tuple[float, float, float, float], str]]  # (class, box, note)
    caption: str


def _outlined(img: np.ndarray, text: str, at: tuple[int, int], color: tuple[int, int, int]) -> None:
    """Text in ``color`` on a black outline, readable on any background."""
    for c, thick in (((0, 0, 0), 3), (color, 1)):
        cv2.putText(img, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.5, c, thick, cv2.LINE_AA)


def draw_tile(tile: Tile, *, scale: int = 2) -> np.ndarray:
    """The tile's image enlarged ``scale`` times with its labels drawn on (RGB)."""
    img = cv2.resize(tile.rgb, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    over = img.copy()
    for label, poly in tile.polygons:
        pts = np.rint(np.asarray(poly) * scale).astype(np.int32)
        cv2.fillPoly(over, [pts], LABEL_COLORS[label])
    img = cv2.addWeighted(over, 0.45, img, 0.55, 0)
    for label, poly in tile.polygons:
        pts = np.rint(np.asarray(poly) * scale).astype(np.int32)
        cv2.polylines(img, [pts], True, LABEL_COLORS[label], 1, cv2.LINE_AA)
        c = pts.mean(axis=0).astype(int)
        _outlined(img, label[0].upper(), (int(c[0]) - 5, int(c[1]) + 5), LABEL_COLORS[label])
    for cls, (x0, y0, x1, y1), note in tile.boxes:
        color = _BOX_COLORS[cls]
        p0 = (round(x0 * scale), round(y0 * scale))
        p1 = (round(x1 * scale) - 1, round(y1 * scale) - 1)
        cv2.rectangle(img, p0, p1, color, 1)
        if note:
            cv2.putText(
                img,
                note,
                (p0[0], max(10, p0[1] - 3)),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4,
                color,
                1,
                cv2.LINE_AA,
            )
    cv2.rectangle(img, (0, 0), (img.shape[1] - 1, 16), (0, 0, 0), -1)
    cv2.putText(
        img, tile.caption, (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA
    )
    return img


def sheet(tiles: Sequence[Tile], *, cols: int = 4, scale: int = 2) -> np.ndarray:
    """Tiles drawn and arranged in a grid (RGB), with a legend strip on top."""
    if not tiles:
        raise SimulationError("nothing to put on a contact sheet")
    drawn = [draw_tile(t, scale=scale) for t in tiles]
    h, w = drawn[0].shape[:2]
    rows = (len(drawn) + cols - 1) // cols
    out = np.full((rows * h + 24, cols * w, 3), 30, dtype=np.uint8)
    x = 6
    for name, color in [*LABEL_COLORS.items(), *_BOX_COLORS.items()]:
        cv2.rectangle(out, (x, 6), (x + 12, 18), color, -1)
        cv2.putText(
            out, name, (x + 16, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (230, 230, 230), 1, cv2.LINE_AA
        )
        x += 30 + 9 * len(name)
    for i, img in enumerate(drawn):
        r, c = divmod(i, cols)
        out[24 + r * h : 24 + (r + 1) * h, c * w : (c + 1) * w] = img[:h, :w]
    return out


def render_sheet(cfg: DatasetConfig, *, count: int) -> np.ndarray:
    """Render ``count`` frames of the dataset ``cfg`` describes and draw their labels."""
    tiles: list[Tile] = []
    for job in plan_scenes(cfg):
        for sf in scene_frames(job, cfg):
            polys = []
            for o in sf.truth.occlusions:
                if o.label is None or o.pixels < (cfg.min_mask_px or 0):
                    continue
                pieces = mask_pieces(o, cfg)
                if pieces:
                    polys.append((o.label.value, join_pieces(pieces)))
            boxes = [
                (t.category, t.box_px, f"{t.visible_fraction:.2f}")
                for t in sf.truth.targets
                if t.box_px is not None and t.visible_px >= (cfg.min_box_px or 0)
            ]
            tiles.append(
                Tile(sf.frame.rgb, polys, boxes, f"{sf.name} {job.scenario.value} {sf.view}")
            )
            if len(tiles) >= count:
                return sheet(tiles)
    return sheet(tiles)


def dataset_sheet(root: Path, *, count: int, split: str = "train") -> np.ndarray:
    """Draw ``count`` frames of a dataset on disk from its YOLO label files."""
    images = sorted((root / "images" / split).glob("*.png"))[:count]
    if not images:
        raise SimulationError(f"no images under {root / 'images' / split}; is {root} a dataset?")
    tiles = []
    for path in images:
        bgr = cv2.imread(str(path))
        if bgr is None:
            raise SimulationError(f"cannot read {path}")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        h, w = rgb.shape[:2]
        polys = []
        for line in (root / "labels" / split / f"{path.stem}.txt").read_text().splitlines():
            v = line.split()
            xy = np.asarray(v[1:], float).reshape(-1, 2) * [w, h]
            polys.append((PLATFORM_LABELS[int(v[0])].value, xy))
        meta_path = root / "meta" / split / f"{path.stem}.json"
        meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
        boxes = []
        for line in (root / "labels_detect" / split / f"{path.stem}.txt").read_text().splitlines():
            c, cx, cy, bw, bh = line.split()
            b = (
                float(cx) - float(bw) / 2,
                float(cy) - float(bh) / 2,
                float(cx) + float(bw) / 2,
                float(cy) + float(bh) / 2,
            )
            boxes.append((DETECT_CLASSES[int(c)], (b[0] * w, b[1] * h, b[2] * w, b[3] * h), ""))
        caption = f"{path.stem} {meta.get('scenario', '')} {meta.get('view', '')}"
        tiles.append(Tile(rgb, polys, boxes, caption))
    return sheet(tiles)
