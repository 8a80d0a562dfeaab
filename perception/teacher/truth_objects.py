"""The simulated teacher's view of the truth: occlusion masks, object identities, negatives.

A labelled dataset (what ``coglance eval`` scores against) has the true occlusion
masks and labels but neither the objects' identities across frames nor the visible
non-occluders a VLM might wrongly flag. Those come from a **truth-objects file**,
JSON lines, one record per frame (schema ``coglance-truth-objects/1``)::

    {"schema": "coglance-truth-objects/1", "split": "train", "frame": "s00012_003",
     "width_px": 320, "height_px": 240, "approximate": false,
     "objects": [{"key": "s00012/tree-05", "kind": "tree", "is_occlusion": true,
                  "label": "ground", "pixels": 2108,
                  "rle": {"size": [240, 320], "counts": "..."}}, ...]}

``rle`` is a COCO compressed RLE of the object's visible mask; ``approximate`` says
the masks are stand-ins (e.g. ellipses in boxes) rather than rendered ones. The
simulator's wiring writes it by re-rendering a dataset's scenes; any other producer
with instance masks can write the same.

:func:`truth_frame` combines one dataset sample with its record: the occlusions are
the **sample's** masks and labels (exactly what evaluation scores against), each keyed
by the recorded occlusion it overlaps most (IoU ≥ 0.5; otherwise a per-frame key, so
nothing persists across frames for it); the negatives are the recorded non-occlusions.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from coglance.labels import PLATFORM_LABELS, PlatformLabel
from coglance.perception.data.rle import rle_decode, rle_encode
from coglance.perception.data.samples import Sample
from coglance.perception.decode import mask_iou
from coglance.perception.teacher.errors import TeacherError
from coglance.perception.teacher.simulated import TruthFrame, TruthObject

__all__ = [
    "TRUTH_SCHEMA",
    "object_record",
    "read_truth_objects",
    "truth_frame",
    "write_truth_objects",
]

TRUTH_SCHEMA = "coglance-truth-objects/1"
_KEY_IOU = 0.5
_LABELS = {p.value for p in PLATFORM_LABELS}


def object_record(
    *, key: str, kind: str, mask: np.ndarray, label: PlatformLabel | None
) -> dict[str, Any]:
    """One entry of a record's ``objects`` list."""
    return {
        "key": key,
        "kind": kind,
        "is_occlusion": label is not None,
        "label": None if label is None else label.value,
        "pixels": int(mask.sum()),
        "rle": rle_encode(mask),
    }


def write_truth_objects(path: Path, records: Iterable[Mapping[str, Any]]) -> int:
    """Write records (dicts with split, frame, width_px, height_px, objects) as JSON lines."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    n = 0
    with tmp.open("w", encoding="utf-8") as f:
        for r in records:
            f.write(json.dumps({"schema": TRUTH_SCHEMA, **r}) + "\n")
            n += 1
    tmp.replace(path)
    return n


def read_truth_objects(path: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """Read a truth-objects file: ``(split, frame) → record``.

    Raises
    ------
    TeacherError
        Unreadable file, a line that is not a record of this schema (named by line).
    """
    path = Path(path)
    out: dict[tuple[str, str], dict[str, Any]] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise TeacherError(f"{path}: cannot read the truth-objects file: {exc}") from exc
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            r = json.loads(line)
            if r.get("schema") != TRUTH_SCHEMA:
                raise ValueError(f"schema is {r.get('schema')!r}, expected {TRUTH_SCHEMA!r}")
            key = (str(r["split"]), str(r["frame"]))
            for o in r["objects"]:
                if o["label"] is not None and o["label"] not in _LABELS:
                    raise ValueError(f"unknown label {o['label']!r}")
                if not isinstance(o["key"], str) or "size" not in o["rle"]:
                    raise ValueError("objects need a string 'key' and an 'rle' with 'size'")
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise TeacherError(f"{path}:{n}: not a truth-objects record: {exc}") from exc
        out[key] = r
    return out


def truth_frame(
    sample: Sample, record: Mapping[str, Any] | None, *, min_negative_px: int = 1
) -> TruthFrame:
    """The simulated teacher's input for one dataset sample (see the module docstring).

    Parameters
    ----------
    sample
        A loaded occlusion sample (masks needed).
    record
        Its truth-objects record, or ``None`` (then no negatives, per-frame keys).
    min_negative_px
        Negatives smaller than this are left out.
    """
    if sample.masks is None:
        raise TeacherError(f"{sample.name}: the simulated teacher needs instance masks")
    h, w = sample.image_bgr.shape[:2]
    occ_keys = [f"{sample.name}#{i}" for i in range(len(sample.class_ids))]
    negatives: list[TruthObject] = []
    if record is not None:
        if (int(record["height_px"]), int(record["width_px"])) != (h, w):
            raise TeacherError(
                f"{sample.name}: truth-objects record is {record['width_px']}x"
                f"{record['height_px']} but the image is {w}x{h}"
            )
        occ_rec = [o for o in record["objects"] if o["is_occlusion"]]
        if occ_rec and len(sample.class_ids):
            rec_masks = np.stack([rle_decode(o["rle"]) for o in occ_rec])
            iou = mask_iou(sample.masks, rec_masks)
            taken = np.zeros(len(occ_rec), bool)
            for i in np.argsort(-iou.max(1), kind="stable"):
                row = np.where(taken, -1.0, iou[i])
                j = int(np.argmax(row))
                if row[j] >= _KEY_IOU:
                    taken[j] = True
                    occ_keys[int(i)] = str(occ_rec[j]["key"])
        for o in record["objects"]:
            if o["is_occlusion"] or int(o["pixels"]) < min_negative_px:
                continue
            negatives.append(
                TruthObject(
                    key=str(o["key"]), mask=rle_decode(o["rle"]), label=None, kind=str(o["kind"])
                )
            )
    occlusions = tuple(
        TruthObject(key=k, mask=m, label=PLATFORM_LABELS[int(c)])
        for k, m, c in zip(occ_keys, sample.masks, sample.class_ids, strict=True)
    )
    return TruthFrame(
        name=sample.name,
        height_px=h,
        width_px=w,
        occlusions=occlusions,
        negatives=tuple(negatives),
    )
