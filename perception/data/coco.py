"""COCO instance annotations (``instances_<split>.json``): polygons and RLE masks.

Read: ``images`` (``id``, ``file_name``, ``width``, ``height``; any extra keys such as
``view``, ``pose``, ``intrinsics`` are parsed as frame metadata), ``annotations``
(``image_id``, ``category_id``, ``segmentation`` as a list of polygons
``[x1, y1, x2, y2, …]`` in pixels or an RLE ``{"size": [h, w], "counts": …}`` with
compressed-string or list counts, ``bbox`` ``[x, y, w, h]``), ``categories``
(``id``, ``name``). Crowd annotations (``iscrowd: 1``) are skipped. Classes are
indexed in ascending category-id order.

Image files are looked for at ``file_name`` relative to, in turn: the JSON's folder,
its parent, ``<parent>/images/<split>``, ``<parent>/images``, ``<parent>/<split>``.
A per-frame metadata file found as for YOLO data (``<parent>/meta|metadata/<split>/
<stem>.json`` or beside the image) takes precedence over the metadata inline in the
image entry (``coglance sim dataset`` writes only ``scene`` and ``view`` inline).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from coglance.errors import PerceptionError
from coglance.perception.data.metadata import find_metadata, parse_metadata
from coglance.perception.data.samples import Annotation, LabelledImage, LabelledSet

__all__ = ["read_coco"]

_IMAGE_KEYS = {"id", "file_name", "width", "height", "license", "flickr_url", "coco_url"}


def _find_image(json_path: Path, split: str, file_name: str) -> Path | None:
    here = json_path.parent
    up = here.parent
    for base in (here, up, up / "images" / split, up / "images", up / split):
        p = base / file_name
        if p.is_file():
            return p
    return None


def read_coco(json_path: Path, split: str) -> LabelledSet:
    """Read a COCO instances file as one split.

    Raises
    ------
    PerceptionError
        Unreadable JSON, missing keys, unknown image or category ids, missing image
        files (the message names the annotation or image).
    """
    json_path = Path(json_path)
    try:
        doc = json.loads(json_path.read_text())
        cats = sorted(doc["categories"], key=lambda c: int(c["id"]))
        img_entries = doc["images"]
        ann_entries = doc.get("annotations", [])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise PerceptionError(
            f"{json_path}: not a COCO instances file (needs images, annotations, categories): {exc}"
        ) from exc
    cat_index = {int(c["id"]): i for i, c in enumerate(cats)}
    names = tuple(str(c["name"]) for c in cats)
    if len(set(names)) != len(names):
        raise PerceptionError(f"{json_path}: categories: names must be distinct, got {names}")
    sizes: dict[int, tuple[int, int]] = {}
    per_image: dict[int, list[Annotation]] = {}
    entries: dict[int, Mapping[str, Any]] = {}
    for im in img_entries:
        iid = int(im["id"])
        sizes[iid] = (int(im["width"]), int(im["height"]))
        entries[iid] = im
        per_image[iid] = []
    for k, a in enumerate(ann_entries):
        where = f"{json_path}: annotations[{k}]"
        if a.get("iscrowd", 0):
            continue
        iid = int(a.get("image_id", -1))
        if iid not in sizes:
            raise PerceptionError(f"{where}: image_id {iid} is not in images")
        cid = int(a.get("category_id", -1))
        if cid not in cat_index:
            raise PerceptionError(f"{where}: category_id {cid} is not in categories")
        w, h = sizes[iid]
        scale = np.array([w, h], np.float64)
        seg = a.get("segmentation")
        polys: tuple[np.ndarray, ...] = ()
        rle = None
        if isinstance(seg, list):
            polys = tuple(
                np.asarray(p, np.float64).reshape(-1, 2) / scale for p in seg if len(p) >= 6
            )
        elif isinstance(seg, dict):
            rle = seg
        box = None
        if a.get("bbox") is not None:
            x, y, bw, bh = (float(v) for v in a["bbox"])
            box = (x / w, y / h, (x + bw) / w, (y + bh) / h)
        if not polys and rle is None and box is None:
            raise PerceptionError(f"{where}: has neither segmentation nor bbox")
        per_image[iid].append(Annotation(class_id=cat_index[cid], polygons=polys, rle=rle, box=box))
    root = json_path.parent.parent if json_path.parent.name == "annotations" else json_path.parent
    images = []
    for iid in sorted(entries, key=lambda i: str(entries[i]["file_name"])):
        im = entries[iid]
        path = _find_image(json_path, split, str(im["file_name"]))
        if path is None:
            raise PerceptionError(
                f"{json_path}: image {im['file_name']!r} (id {iid}) not found beside the "
                f"JSON, in its parent, or in images/{split}"
            )
        extra = {k: v for k, v in im.items() if k not in _IMAGE_KEYS}
        meta = parse_metadata(extra, image_size=sizes[iid]) if extra else None
        images.append(
            LabelledImage(
                image_path=path,
                annotations=tuple(per_image[iid]),
                meta=meta,
                meta_path=find_metadata(root, split, path, None),
            )
        )
    return LabelledSet(
        root=json_path.parent,
        split=split,
        class_names=names,
        images=tuple(images),
        source=f"coco:{json_path}",
    )
