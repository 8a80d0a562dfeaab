"""Labelled images as the readers hand them over, and as training/evaluation use them.

A reader (:mod:`perception.data.yolo`, :mod:`perception.data.coco`) produces a
:class:`LabelledSet`: the class names and, per image, its path and its
:class:`Annotation` s in *normalised* image coordinates (x / width, y / height, the
continuous convention of :mod:`perception.types`), so nothing has to open an image to
list a dataset. :meth:`LabelledImage.load` reads the image and turns the annotations
into pixel boxes and boolean masks (a :class:`Sample`).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coglance.errors import PerceptionError
from coglance.perception.data.metadata import FrameMetadata, read_metadata
from coglance.perception.data.rle import rle_decode
from coglance.perception.decode import box_iou

__all__ = [
    "BOUNDARY_TOL_PX",
    "TARGET_MATCH_IOU",
    "Annotation",
    "LabelledImage",
    "LabelledSet",
    "Sample",
    "Task",
    "load_image_bgr",
    "rasterise_polygons",
]


#: A box label and a metadata target are the same object when their boxes overlap this
#: much (both come from the same pixels; YOLO's 6-digit rounding moves them < 0.01 px).
TARGET_MATCH_IOU = 0.9


class Task(enum.Enum):
    """What a model (and the data it learns from) is for."""

    OCCLUSION = "occlusion"  # instance masks + platform label
    DETECTOR = "detector"  # boxes + person / distractor class


@dataclass(frozen=True, kw_only=True, eq=False)
class Annotation:
    """One labelled object, in normalised image coordinates.

    Parameters
    ----------
    class_id
        Index into the set's ``class_names``.
    polygons
        Outline(s) of the object, each ``(N, 2)`` with ``N ≥ 3``, normalised
        ``(x / W, y / H)``. Several polygons form one object (COCO allows that).
    rle
        A COCO run-length-encoded mask (``{"size": [h, w], "counts": …}``), instead
        of polygons.
    box
        ``(x0, y0, x1, y1)`` normalised; derived from the outline when not given.
    """

    class_id: int
    polygons: tuple[np.ndarray, ...] = ()
    rle: Mapping[str, Any] | None = None
    box: tuple[float, float, float, float] | None = None

    @property
    def has_mask(self) -> bool:
        return bool(self.polygons) or self.rle is not None


@dataclass(frozen=True, kw_only=True, eq=False)
class Sample:
    """A loaded image with its objects in pixels.

    Parameters
    ----------
    image_bgr
        ``(H, W, 3)`` uint8.
    class_ids
        ``(n,)`` int64.
    boxes_px
        ``(n, 4)`` float64, continuous pixel coordinates ``x0, y0, x1, y1``.
    masks
        ``(n, H, W)`` bool instance masks, or ``None`` for box-only data.
    meta
        Frame metadata, when the dataset has it.
    name
        The image's file stem.
    visible_fraction
        ``(n,)`` float64: for box objects, the visible share of the object from the
        frame metadata's targets (the target whose visible box matches, IoU ≥
        :data:`TARGET_MATCH_IOU`), ``-1.0`` where no target matches (unknown); ``None``
        when the metadata lists no targets at all.
    """

    image_bgr: np.ndarray = field(repr=False)
    class_ids: np.ndarray
    boxes_px: np.ndarray
    masks: np.ndarray | None = field(default=None, repr=False)
    meta: FrameMetadata | None = None
    name: str = ""
    visible_fraction: np.ndarray | None = None


def load_image_bgr(path: Path) -> np.ndarray:
    """Read an image as ``(H, W, 3)`` uint8 BGR; grey and RGBA are converted."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise PerceptionError(f"{path}: cannot read the image (missing or not an image)")
    return img


#: Pixel centres this close to a polygon's outline count as inside (see
#: :func:`rasterise_polygons`); covers the rounding of 6-decimal normalised labels.
BOUNDARY_TOL_PX = 0.01


def rasterise_polygons(polygons_px: Sequence[np.ndarray], height: int, width: int) -> np.ndarray:
    """Fill polygons given in continuous pixel coordinates: a pixel is in when its centre is
    inside the polygon or on its outline.

    Centre sampling (even-odd rule per polygon, polygons of one object OR-ed together),
    so a ``W × H`` box with integer corners covers exactly ``W·H`` pixels and polygons
    sharing an edge between pixel centres neither overlap nor leave a gap. Centres *on*
    the outline (within :data:`BOUNDARY_TOL_PX`) are inside: contour tracers — OpenCV's
    ``findContours``, ``coglance sim dataset``, most label converters — write outlines
    through the centres of the mask's boundary pixels, and those pixels belong to the
    mask (measured on simulator labels: dropping them shrank the median mask by 6 % and
    small masks by up to 30 %). The polygon is scanned four times, shifted by
    ``(±t, ±t)`` with ``t`` = the tolerance, and the results OR-ed: a centre within
    ``t`` of any edge, on either side, is inside at least one copy.

    Returns
    -------
    numpy.ndarray
        ``(height, width)`` bool.
    """
    mask = np.zeros((height, width), bool)
    t = BOUNDARY_TOL_PX
    for poly in polygons_px:
        p = np.asarray(poly, np.float64).reshape(-1, 2)
        if len(p) < 3:
            continue
        for shift in ((-t, -t), (t, -t), (-t, t), (t, t)):
            _fill_half_open(p + shift, mask)
    return mask


def _fill_half_open(p: np.ndarray, mask: np.ndarray) -> None:
    """OR into ``mask`` the pixels whose centres are inside ``p`` (half-open spans)."""
    height, width = mask.shape
    q = np.roll(p, -1, axis=0)
    x0, y0, x1, y1 = p[:, 0], p[:, 1], q[:, 0], q[:, 1]
    r_lo = max(int(np.floor(p[:, 1].min() - 0.5)), 0)
    r_hi = min(int(np.ceil(p[:, 1].max() - 0.5)) + 1, height)
    if r_hi <= r_lo:
        return
    yc = np.arange(r_lo, r_hi, dtype=np.float64)[:, None] + 0.5  # row centres (R, 1)
    # An edge crosses a row centre when y0 <= yc < y1 or y1 <= yc < y0 (half-open).
    crosses = ((y0 <= yc) & (yc < y1)) | ((y1 <= yc) & (yc < y0))
    dy = np.where(y1 != y0, y1 - y0, 1.0)
    xc = x0 + (yc - y0) * (x1 - x0) / dy
    rows, edges = np.nonzero(crosses)
    c_lo = max(int(np.floor(p[:, 0].min() - 0.5)), 0)
    c_hi = min(int(np.ceil(p[:, 0].max() - 0.5)) + 1, width)
    if c_hi <= c_lo or not len(rows):
        return
    # Pixel c is right of a crossing at x when c + 0.5 >= x, i.e. c >= ceil(x - 0.5).
    cols = np.clip(np.ceil(xc[rows, edges] - 0.5), c_lo, c_hi).astype(np.int64) - c_lo
    counts = np.zeros((r_hi - r_lo, c_hi - c_lo + 1), np.int32)
    np.add.at(counts, (rows, cols), 1)
    inside = (np.cumsum(counts[:, :-1], axis=1) % 2).astype(bool)
    mask[r_lo:r_hi, c_lo:c_hi] |= inside


@dataclass(frozen=True, kw_only=True, eq=False)
class LabelledImage:
    """One image of a dataset with its annotations (not loaded yet)."""

    image_path: Path
    annotations: tuple[Annotation, ...]
    meta_path: Path | None = None
    meta: FrameMetadata | None = None  # when the metadata came inline (COCO image entry)

    @property
    def name(self) -> str:
        return self.image_path.stem

    def load(self, *, with_masks: bool = True, with_meta: bool = True) -> Sample:
        """Read the image (and, with ``with_meta``, its metadata) and convert annotations
        to pixels."""

        img = load_image_bgr(self.image_path)
        h, w = img.shape[:2]
        scale = np.array([w, h], np.float64)
        ids, boxes, masks = [], [], []
        box_only: list[bool] = []
        for a in self.annotations:
            mask = None
            if with_masks and a.has_mask:
                if a.rle is not None:
                    mask = rle_decode(a.rle)
                    if mask.shape != (h, w):
                        raise PerceptionError(
                            f"{self.image_path}: RLE mask is {mask.shape[1]}x{mask.shape[0]} "
                            f"but the image is {w}x{h}"
                        )
                else:
                    mask = rasterise_polygons([p * scale for p in a.polygons], h, w)
            elif with_masks:
                raise PerceptionError(
                    f"{self.image_path}: an object of class {a.class_id} has only a box; "
                    "instance masks are needed here (polygons or RLE)"
                )
            if a.box is not None:
                box = np.array(a.box, np.float64) * np.tile(scale, 2)
            elif a.polygons:
                pts = np.concatenate(a.polygons) * scale
                box = np.array([*pts.min(0), *pts.max(0)])
            elif mask is not None and mask.any():
                rows, cols = np.nonzero(mask)
                box = np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], float)
            else:
                continue
            box = np.clip(box, 0, np.tile(scale, 2))
            if mask is not None and not mask.any():
                continue  # a sliver that covers no pixel centre: nothing to learn or score
            if box[2] - box[0] <= 0 or box[3] - box[1] <= 0:
                continue
            ids.append(a.class_id)
            boxes.append(box)
            box_only.append(not a.has_mask)
            if mask is not None:
                masks.append(mask)
        meta = self.meta if with_meta else None
        if with_meta and self.meta_path is not None:
            meta = read_metadata(self.meta_path, image_size=(w, h))
        boxes_px = np.array(boxes, np.float64).reshape(-1, 4)
        return Sample(
            image_bgr=img,
            class_ids=np.array(ids, np.int64),
            boxes_px=boxes_px,
            masks=np.array(masks, bool).reshape(-1, h, w) if with_masks else None,
            meta=meta,
            name=self.name,
            visible_fraction=_visible_fractions(boxes_px, box_only, meta),
        )


def _visible_fractions(
    boxes_px: np.ndarray, box_only: list[bool], meta: FrameMetadata | None
) -> np.ndarray | None:
    """Visible fraction per box object from the metadata's targets (see :class:`Sample`)."""
    if meta is None or meta.targets is None:
        return None
    known = [t for t in meta.targets if t.box_px is not None and t.visible_fraction is not None]
    out = np.full(len(boxes_px), -1.0)
    if not known or not len(boxes_px):
        return out
    iou = box_iou(boxes_px, np.array([t.box_px for t in known]))
    for i in range(len(boxes_px)):
        j = int(np.argmax(iou[i]))
        if box_only[i] and iou[i, j] >= TARGET_MATCH_IOU:
            out[i] = known[j].visible_fraction
    return out


@dataclass(frozen=True, kw_only=True, eq=False)
class LabelledSet:
    """One split of a dataset.

    Parameters
    ----------
    root
        Dataset root (the YAML's ``path`` or the COCO file's folder).
    split
        ``"train"``, ``"val"`` or ``"test"``.
    class_names
        Class names in index order (for occlusion data: the platform labels in
        :data:`coglance.labels.PLATFORM_LABELS` order after mapping).
    images
        The images in a stable (sorted) order.
    source
        ``"yolo"`` or ``"coco"`` and the file it came from, for messages.
    """

    root: Path
    split: str
    class_names: tuple[str, ...]
    images: tuple[LabelledImage, ...]
    source: str

    def __len__(self) -> int:
        return len(self.images)

    def class_counts(self) -> dict[str, int]:
        counts = dict.fromkeys(self.class_names, 0)
        for im in self.images:
            for a in im.annotations:
                counts[self.class_names[a.class_id]] += 1
        return counts
