"""The Ultralytics YOLO dataset layout.

``data.yaml``::

    path: .                 # dataset root; relative = relative to this file's folder
    train: images/train     # a folder of images, a .txt list of image paths, or a list
    val: images/val
    test: images/test       # optional
    names: [ground, either, both]      # or {0: ground, 1: either, 2: both}
    labels: labels          # optional (ours): name of the label folder, default labels
    metadata: metadata      # optional (ours): folder of per-frame JSON, see below

Each image ``…/images/<split>/<stem>.png|jpg`` has ``…/labels/<split>/<stem>.txt`` (the
last ``images`` folder of its path replaced by ``labels``, or by the YAML's ``labels``
folder name; a missing file = no objects) with one object per line, coordinates
normalised by the image size:

* segmentation: ``cls x1 y1 x2 y2 … xn yn`` (a polygon, n ≥ 3),
* detection: ``cls cx cy w h``.

``coglance sim dataset`` writes ``dataset.yaml`` (occlusions, ``labels/``) and
``detect.yaml`` (``labels: labels_detect``, people and distractors) over the same images.

Per-frame metadata JSON (:mod:`perception.data.metadata`) is looked up, first found
wins, at ``<metadata>/<split>/<stem>.json``, ``<metadata>/<stem>.json`` for
``<metadata>`` = the YAML's ``metadata`` key, ``metadata`` and ``meta`` under the root,
then beside the image (``<stem>.json``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from coglance.errors import PerceptionError
from coglance.perception.data.metadata import find_metadata
from coglance.perception.data.samples import Annotation, LabelledImage, LabelledSet

__all__ = ["IMAGE_SUFFIXES", "label_path_for", "read_yolo_split", "read_yolo_yaml"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def read_yolo_yaml(path: Path) -> dict[str, Any]:
    """Load and check a ``data.yaml``; returns it with ``path`` resolved and ``names`` a list."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise PerceptionError(f"{path}: cannot read the dataset YAML: {exc}") from exc
    if not isinstance(doc, dict):
        raise PerceptionError(f"{path}: a dataset YAML must be a mapping with train/val/names")
    root = Path(doc.get("path") or ".")
    if not root.is_absolute():
        root = (path.parent / root).resolve()
    names = doc.get("names")
    if isinstance(names, dict):
        try:
            keys = sorted(int(k) for k in names)
        except (TypeError, ValueError) as exc:
            raise PerceptionError(f"{path}: names: keys must be class indices 0..n-1") from exc
        if keys != list(range(len(keys))):
            raise PerceptionError(f"{path}: names: class indices must be 0..{len(keys) - 1}")
        names = [str(names[k] if k in names else names[str(k)]) for k in keys]
    if not isinstance(names, list) or not names or len(set(map(str, names))) != len(names):
        raise PerceptionError(
            f"{path}: names: give the class names as a list or an index mapping, "
            f"all distinct (got {doc.get('names')!r})"
        )
    nc = doc.get("nc")
    if nc is not None and nc != len(names):
        raise PerceptionError(f"{path}: nc is {nc} but names lists {len(names)} classes")
    return {**doc, "path": root, "names": [str(n) for n in names], "_file": path}


def label_path_for(image: Path, labels_dir: str = "labels") -> Path:
    """Ultralytics' rule: the last ``images`` folder → ``labels_dir``, suffix → ``.txt``."""
    parts = list(image.parts)
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "images":
            parts[i] = labels_dir
            return Path(*parts).with_suffix(".txt")
    return image.with_suffix(".txt")


def _list_images(root: Path, entry: Any, yaml_path: Path, split: str) -> list[Path]:
    entries = entry if isinstance(entry, list) else [entry]
    out: list[Path] = []
    for e in entries:
        p = Path(str(e))
        p = p if p.is_absolute() else root / p
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*") if q.suffix.lower() in IMAGE_SUFFIXES))
        elif p.suffix == ".txt" and p.is_file():
            for line in p.read_text().splitlines():
                line = line.strip()
                if line:
                    q = Path(line)
                    out.append(q if q.is_absolute() else (p.parent / q).resolve())
        else:
            raise PerceptionError(
                f"{yaml_path}: {split}: {p} is neither an image folder nor a .txt image list"
            )
    return out


def _parse_label_file(path: Path, n_classes: int) -> list[Annotation]:
    out: list[Annotation] = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        toks = line.split()
        if not toks:
            continue
        where = f"{path}:{lineno}"
        try:
            cls = int(toks[0])
            vals = np.array([float(t) for t in toks[1:]], np.float64)
        except ValueError as exc:
            raise PerceptionError(f"{where}: expected 'cls x y …' numbers, got {line!r}") from exc
        if not 0 <= cls < n_classes:
            raise PerceptionError(f"{where}: class {cls} is not in 0..{n_classes - 1}")
        if not np.all(np.isfinite(vals)):
            raise PerceptionError(f"{where}: coordinates must be finite numbers")
        if len(vals) == 4:
            cx, cy, w, h = vals
            if w <= 0 or h <= 0:
                raise PerceptionError(f"{where}: box width and height must be > 0")
            box = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
            out.append(Annotation(class_id=cls, box=box))
        elif len(vals) >= 6 and len(vals) % 2 == 0:
            out.append(Annotation(class_id=cls, polygons=(vals.reshape(-1, 2),)))
        else:
            raise PerceptionError(
                f"{where}: a line is 'cls cx cy w h' (box) or 'cls x1 y1 … xn yn' with n ≥ 3 "
                f"(polygon); got {len(vals)} coordinates"
            )
    return out


def read_yolo_split(yaml_path: Path, split: str) -> LabelledSet:
    """Read one split (``train``/``val``/``test``) of a YOLO dataset.

    Raises
    ------
    PerceptionError
        The YAML lacks the split, a listed folder is missing, or a label line is bad
        (the message names file and line).
    """
    doc = read_yolo_yaml(yaml_path)
    entry = doc.get(split)
    if not entry:
        have = [s for s in ("train", "val", "test") if doc.get(s)]
        raise PerceptionError(f"{yaml_path}: has no '{split}' split (it has {have})")
    root: Path = doc["path"]
    names: Sequence[str] = doc["names"]
    meta_dir = doc.get("metadata")
    labels_dir = doc.get("labels") or "labels"
    if not isinstance(labels_dir, str) or "/" in labels_dir or "\\" in labels_dir:
        raise PerceptionError(
            f"{yaml_path}: labels: must be a folder name (e.g. labels_detect), got {labels_dir!r}"
        )
    images = []
    for img in _list_images(root, entry, Path(yaml_path), split):
        lbl = label_path_for(img, labels_dir)
        anns = _parse_label_file(lbl, len(names)) if lbl.is_file() else []
        images.append(
            LabelledImage(
                image_path=img,
                annotations=tuple(anns),
                meta_path=find_metadata(root, split, img, meta_dir),
            )
        )
    return LabelledSet(
        root=root,
        split=split,
        class_names=tuple(names),
        images=tuple(images),
        source=f"yolo:{yaml_path}",
    )
