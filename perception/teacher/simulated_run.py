"""Labelling a dataset's frames with the simulated teacher: the same dataset as ``teach``.

:func:`simulate_teach` writes exactly the layout ``coglance teach`` writes
(:mod:`perception.teacher.dataset`: ``data.yaml``, ``images/``, ``labels/``,
``annotations/``, ``provenance/``, ``teach_report.json``), so the training command reads
it the same way. Images are hard links to the source dataset's files where the file
system allows (else symbolic links, else copies); ``data.yaml`` points ``metadata:`` at
the source's per-frame metadata when given.

Per-frame provenance (schema ``coglance-simulated-teacher-provenance/1``): the source
image, split, teacher name, the SHA-256 of its settings, the seed, where the negatives
came from, one event per true occlusion (merged with, missed, distortion, pseudo-label)
and per spurious mask, the written instances (``keyword`` is the origin, e.g.
``truth/shift``, ``negative``), and the cost. A simulated teacher makes no VLM calls,
so tokens are ``null``; ``elapsed_s`` is the time the noise model took.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coglance.perception.teacher.dataset import DatasetWriter, Instance
from coglance.perception.teacher.run import TeachReport
from coglance.perception.teacher.simulated import NoiseSettings, TruthFrame, simulate_frame

__all__ = [
    "SIM_PROVENANCE_SCHEMA",
    "WRITER_VERSION",
    "SimulatedFrame",
    "settings_digest",
    "simulate_teach",
]

SIM_PROVENANCE_SCHEMA = "coglance-simulated-teacher-provenance/1"
#: Bumped whenever what is written for the same settings and seed changes.
WRITER_VERSION = 2


@dataclass(frozen=True, kw_only=True, eq=False)
class SimulatedFrame:
    """A frame to label: its split, image file and truth."""

    split: str
    image_path: Path
    truth: TruthFrame


def settings_digest(settings: NoiseSettings) -> str:
    """SHA-256 of the settings' canonical JSON (what the provenance records)."""
    return hashlib.sha256(json.dumps(settings.to_dict(), sort_keys=True).encode()).hexdigest()


def _no_vlm_cost(elapsed_s: float) -> dict[str, Any]:
    return {
        "vlm_calls": 0,
        "corrective_asks": 0,
        "review_turns": None,
        "segmenter_calls": 0,
        "prompt_tokens": None,
        "completion_tokens": None,
        "total_tokens": None,
        "vlm_time_s": None,
        "segmenter_time_s": None,
        "elapsed_s": round(elapsed_s, 6),
    }


def simulate_teach(
    frames: Iterable[SimulatedFrame],
    out_dir: Path,
    settings: NoiseSettings,
    *,
    seed: int,
    truth_source: str,
    link: bool = True,
    metadata: Path | None = None,
    epsilon_px: float = 0.2,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, Any]:
    """Label ``frames`` with the simulated teacher into ``out_dir``.

    Parameters
    ----------
    frames
        What to label (any order; COCO ids follow split and file name).
    out_dir
        The pseudo-label dataset (created).
    settings, seed
        The noise model and its seed.
    truth_source
        How the negatives were obtained (``rendered``, ``metadata``, ``none``), recorded.
    link
        Link images instead of copying them.
    metadata
        Source per-frame metadata folder for ``data.yaml``.
    epsilon_px
        Polygon simplification tolerance, pixels.

    Returns
    -------
    dict
        ``teach_report.json``, with the simulated teacher's counts of what happened
        (``simulated.fates``, ``simulated.origins``).
    """
    writer = DatasetWriter(Path(out_dir))
    writer.prepare()
    digest = settings_digest(settings)
    report = TeachReport()
    fates: dict[str, int] = {}
    origins: dict[str, int] = {}
    coco_frames: list[dict[str, Any]] = []
    for f in frames:
        report.frames += 1
        t0 = clock()
        out = simulate_frame(f.truth, settings, seed=seed)
        elapsed = clock() - t0
        instances = []
        for lab in out.labels:
            keyword = lab.origin.value + (f"/{lab.distortion.value}" if lab.distortion else "")
            # Every piece is kept: the noise model already dropped what it finds too small.
            inst = Instance.from_mask(
                lab.mask,
                label=lab.label,
                keyword=keyword,
                score=1.0,
                turn=0,
                epsilon_px=epsilon_px,
                min_area_px=1,
            )
            if inst is not None:
                instances.append(inst)
                report.instances[inst.label.value] += 1
                origins[lab.origin.value] = origins.get(lab.origin.value, 0) + 1
        for ev in out.events:
            if ev["origin"] in ("truth", "merged"):
                fates[ev["fate"]] = fates.get(ev["fate"], 0) + 1
        writer.write_frame(
            split=f.split,
            source=f.image_path,
            width_px=f.truth.width_px,
            height_px=f.truth.height_px,
            instances=instances,
            link=link,
        )
        cost = _no_vlm_cost(elapsed)
        report.costs.append(cost)
        report.labelled += 1
        record = {
            "schema": SIM_PROVENANCE_SCHEMA,
            "frame": f.image_path.name,
            "source": str(f.image_path.resolve()),
            "split": f.split,
            "width_px": f.truth.width_px,
            "height_px": f.truth.height_px,
            "status": "labelled",
            "teacher": {"name": settings.name, "settings_sha256": digest, "seed": seed},
            "truth_source": truth_source,
            "events": list(out.events),
            "instances": [i.as_dict() for i in instances],
            "cost": cost,
        }
        prov = writer.root / "provenance" / f"{f.image_path.stem}.json"
        prov.write_text(json.dumps(record), encoding="utf-8")
        coco_frames.append(
            {
                "split": f.split,
                "file_name": f.image_path.name,
                "width_px": f.truth.width_px,
                "height_px": f.truth.height_px,
                "instances": instances,
            }
        )
    coco_frames.sort(key=lambda r: (r["split"], r["file_name"]))
    writer.write_data_yaml(
        comment=f"Written by coglance distill-report: simulated teacher {settings.name!r}.",
        metadata=metadata,
    )
    writer.write_coco(coco_frames)
    doc = report.as_dict()
    doc["simulated"] = {
        "teacher": settings.name,
        "settings": settings.to_dict(),
        "settings_sha256": digest,
        "seed": seed,
        "writer_version": WRITER_VERSION,
        "epsilon_px": epsilon_px,
        "truth_source": truth_source,
        "fates": dict(sorted(fates.items())),
        "origins": dict(sorted(origins.items())),
    }
    (writer.root / "teach_report.json").write_text(json.dumps(doc, indent=2), encoding="utf-8")
    return doc
