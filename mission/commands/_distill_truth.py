"""Truth objects of a simulated dataset, for the simulated teacher (CLI wiring, imports sim).

The dataset's label files hold the true occlusions only. The simulated teacher also
needs every visible negative's mask and each object's identity across frames; this
module gets them by re-rendering the dataset's scenes — the generator is
deterministic in its seed, so the frames come back bit for bit (checked: every
occluder's pixel count must equal the one in the frame's metadata) — and writes the
truth-objects file :mod:`perception.teacher.truth_objects` reads.

Datasets without the generator's ``summary.json`` fall back to the per-frame metadata:
negatives become ellipses inscribed in their boxes (``approximate: true``).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coglance.errors import SimulationError
from coglance.labels import PlatformLabel

__all__ = ["truth_records"]

log = logging.getLogger("coglance.distill")


def _config(data: Path) -> Any | None:
    from coglance.mission.spec import Scenario
    from coglance.sim.dataset import DatasetConfig

    p = data / "summary.json"
    if not p.is_file():
        return None
    try:
        c = json.loads(p.read_text())["config"]
        return DatasetConfig(
            scenario=None if c["scenario"] == "mixed" else Scenario(c["scenario"]),
            frames=int(c["frames"]),
            seed=int(c["seed"]),
            width_px=int(c["width_px"]),
            height_px=int(c["height_px"]),
            frames_per_scene=int(c["frames_per_scene"]),
            ground_fraction=float(c["ground_fraction"]),
            split=(float(c["split"][0]), float(c["split"][1]), float(c["split"][2])),
            min_mask_px=int(c["min_mask_px"]),
            min_box_px=int(c["min_box_px"]),
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SimulationError(f"{p}: not a simulator dataset summary: {exc}") from exc


def _record(split: str, name: str, h: int, w: int, objects: list[dict[str, Any]], approx: bool):
    return {
        "split": split,
        "frame": name,
        "width_px": w,
        "height_px": h,
        "approximate": approx,
        "objects": objects,
    }


def _rendered(
    data: Path, cfg: Any, wanted: Mapping[str, set[str]], progress: bool
) -> Iterator[dict[str, Any]]:
    from coglance.perception.teacher.truth_objects import object_record
    from coglance.sim.dataset import plan_scenes, scene_frames

    jobs = [
        j
        for j in plan_scenes(cfg)
        if any(n.startswith(f"{j.scene_id}_") for n in wanted.get(j.split, ()))
    ]
    from tqdm import tqdm

    bar = tqdm(
        total=sum(j.frames for j in jobs), unit="frame", desc="re-rendering", disable=not progress
    )
    try:
        for job in jobs:
            for sf in scene_frames(job, cfg):
                bar.update(1)
                if sf.name not in wanted[job.split]:
                    continue
                meta_path = data / "meta" / job.split / f"{sf.name}.json"
                if meta_path.is_file():
                    meta = json.loads(meta_path.read_text())
                    stored = {o["occluder_id"]: o["pixels"] for o in meta["occluders"]}
                    now = {o.occluder_id: o.pixels for o in sf.truth.occluders}
                    if stored != now:
                        raise SimulationError(
                            f"{meta_path}: re-rendering frame {sf.name} does not reproduce its "
                            "occluders (the dataset was made by another simulator version); "
                            "regenerate the dataset"
                        )
                objects = [
                    object_record(
                        key=f"{job.scene_id}/{o.occluder_id}",
                        kind=o.kind,
                        mask=o.mask,
                        label=o.label if o.is_occlusion else None,
                    )
                    for o in sf.truth.occluders
                ]
                h, w = sf.frame.instance.shape
                yield _record(job.split, sf.name, h, w, objects, False)
    finally:
        bar.close()


def _from_meta(data: Path, wanted: Mapping[str, set[str]]) -> Iterator[dict[str, Any]]:
    from coglance.perception.teacher.truth_objects import object_record

    for split, names in wanted.items():
        for name in sorted(names):
            p = data / "meta" / split / f"{name}.json"
            if not p.is_file():
                continue
            meta = json.loads(p.read_text())
            intr = meta["camera"]["intrinsics"]
            h, w = int(intr["height_px"]), int(intr["width_px"])
            scene = meta.get("scene", name)
            objects = []
            for o in meta["occluders"]:
                x0, y0, x1, y1 = (float(v) for v in o["box_px"])
                img = np.zeros((h, w), np.uint8)
                centre = ((x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5)
                cv2.ellipse(img, (centre, (max(x1 - x0, 1.0), max(y1 - y0, 1.0)), 0.0), 1, -1)
                label = PlatformLabel(o["label"]) if o["is_occlusion"] and o["label"] else None
                objects.append(
                    object_record(
                        key=f"{scene}/{o['occluder_id']}",
                        kind=o["kind"],
                        mask=img.astype(bool),
                        label=label,
                    )
                )
            yield _record(split, name, h, w, objects, True)


def truth_records(
    data: Path, wanted: Mapping[str, Sequence[str]], *, progress: bool = False
) -> tuple[Iterator[dict[str, Any]], str]:
    """Truth-objects records for the frames ``wanted`` (split → frame names).

    Returns
    -------
    tuple
        The records (lazily produced) and how they were made: ``"rendered"`` (from the
        simulator), ``"metadata"`` (ellipses in the metadata's boxes) or ``"none"``.
    """
    data = Path(data)
    sets = {s: set(v) for s, v in wanted.items()}
    cfg = _config(data)
    if cfg is not None and (data / "scenes").is_dir():
        return _rendered(data, cfg, sets, progress), "rendered"
    if (data / "meta").is_dir():
        log.warning("%s: no simulator summary; negatives approximated from metadata boxes", data)
        return _from_meta(data, sets), "metadata"
    log.warning("%s: neither simulator summary nor metadata; the teacher sees no negatives", data)
    return iter(()), "none"
