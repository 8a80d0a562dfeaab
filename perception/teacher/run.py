"""Labelling a directory of frames into a dataset, with provenance and cost accounting.

:func:`teach` is what ``coglance teach`` calls once it has built the VLM client, the
segmenter, the prompts and the platform context. For every frame it runs
:func:`~perception.teacher.loop.label_frame`, writes the image and its YOLO label
file, and writes ``provenance/<frame>.json`` with everything that produced the labels:
prompts (images by SHA-256 and size), answers, parse errors, corrective re-asks,
segmenter calls, tokens and times. At the end it writes ``data.yaml``, the COCO files
and ``teach_report.json`` (totals, per-frame means, failures).

Re-running on the same output resumes: a frame whose provenance says it was labelled
from the same image bytes, in the same mode, by the same model and prompt wording is
not sent again (its files are rewritten from the record); failed frames are retried.

Splits: frames in ``FRAMES/train``, ``FRAMES/val``, ``FRAMES/test`` keep their split;
other frames (directly in ``FRAMES``) are assigned by a seeded hash of the file name,
so adding frames later never moves existing ones between splits.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from coglance.labels import PLATFORM_LABELS
from coglance.perception.teacher.dataset import SPLITS, DatasetWriter, Instance
from coglance.perception.teacher.errors import TeacherError, VlmRejected
from coglance.perception.teacher.loop import (
    ChatCompleter,
    FrameLabelError,
    FrameTrace,
    LoopSettings,
    label_frame,
)
from coglance.perception.teacher.prompts import PlatformContext, PromptSet
from coglance.perception.teacher.segmenter import OpenVocabSegmenter

__all__ = [
    "IMAGE_SUFFIXES",
    "PROVENANCE_SCHEMA",
    "FrameSource",
    "TeachReport",
    "assign_split",
    "discover_frames",
    "teach",
]

log = logging.getLogger("coglance.teacher")

PROVENANCE_SCHEMA = "coglance-teacher-provenance/1"
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True, kw_only=True)
class FrameSource:
    """A frame to label and the split it goes to."""

    path: Path
    split: str


def assign_split(name: str, *, val_fraction: float, test_fraction: float, seed: int) -> str:
    """``train``/``val``/``test`` from a seeded hash of ``name`` (stable, order-free)."""
    h = hashlib.sha256(f"{seed}:{name}".encode()).digest()
    u = int.from_bytes(h[:8], "big") / 2**64
    if u < test_fraction:
        return "test"
    if u < test_fraction + val_fraction:
        return "val"
    return "train"


def _images_in(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def discover_frames(
    frames_dir: Path, *, val_fraction: float = 0.1, test_fraction: float = 0.0, seed: int = 0
) -> list[FrameSource]:
    """The frames under ``frames_dir`` with their splits.

    Raises
    ------
    TeacherError
        The directory is missing or has no images, the fractions are out of range, or
        two frames share a file stem (their label files would collide).
    """
    frames_dir = Path(frames_dir)
    if not frames_dir.is_dir():
        raise TeacherError(f"frames directory {str(frames_dir)!r} does not exist")
    if not (0 <= val_fraction < 1 and 0 <= test_fraction < 1 and val_fraction + test_fraction < 1):
        raise TeacherError(
            f"val fraction {val_fraction} and test fraction {test_fraction} must be in [0, 1) "
            "and leave some frames for training"
        )
    out = [
        FrameSource(
            path=p,
            split=assign_split(
                p.name, val_fraction=val_fraction, test_fraction=test_fraction, seed=seed
            ),
        )
        for p in _images_in(frames_dir)
    ]
    for split in SPLITS:
        sub = frames_dir / split
        if sub.is_dir():
            out.extend(FrameSource(path=p, split=split) for p in _images_in(sub))
    if not out:
        raise TeacherError(
            f"no images in {str(frames_dir)!r} (looked for {', '.join(IMAGE_SUFFIXES)} directly "
            "inside it and in train/, val/, test/)"
        )
    stems: dict[str, Path] = {}
    for f in out:
        if f.path.stem in stems:
            raise TeacherError(
                f"frames {str(stems[f.path.stem])!r} and {str(f.path)!r} share the name "
                f"{f.path.stem!r}; label files are named by stem, so rename one"
            )
        stems[f.path.stem] = f.path
    return out


@dataclass(kw_only=True)
class TeachReport:
    """Totals of one ``teach`` run (``as_dict`` is ``teach_report.json``)."""

    frames: int = 0
    labelled: int = 0
    reused: int = 0
    failed: int = 0
    failures: list[dict[str, str]] = field(default_factory=list)
    instances: dict[str, int] = field(default_factory=lambda: {p.value: 0 for p in PLATFORM_LABELS})
    costs: list[dict[str, Any]] = field(default_factory=list)
    stopped: str | None = None

    def cost_summary(self) -> dict[str, Any]:
        """Labelling cost over the frames sent to the VLM in this run (labelled or failed)."""
        n = len(self.costs)

        def total(key: str) -> float:
            return float(sum(c[key] for c in self.costs if c[key] is not None))

        def mean(key: str) -> float | None:
            vals = [c[key] for c in self.costs if c[key] is not None]
            return round(float(np.mean(vals)), 4) if vals else None

        return {
            "frames_sent": n,
            "vlm_calls": int(total("vlm_calls")),
            "corrective_asks": int(total("corrective_asks")),
            "prompt_tokens": int(total("prompt_tokens")),
            "completion_tokens": int(total("completion_tokens")),
            "total_tokens": int(total("total_tokens")),
            "frames_without_token_counts": sum(c["total_tokens"] is None for c in self.costs),
            "tokens_per_frame": mean("total_tokens"),
            "seconds_per_frame": mean("elapsed_s"),
            "vlm_seconds_per_frame": mean("vlm_time_s"),
            "segmenter_seconds_per_frame": mean("segmenter_time_s"),
            "review_turns_per_frame": mean("review_turns"),
            "segmenter_calls_per_frame": mean("segmenter_calls"),
            "vlm_calls_per_frame": mean("vlm_calls"),
        }

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "labelled": self.labelled,
            "reused": self.reused,
            "failed": self.failed,
            "failures": self.failures,
            "instances": self.instances,
            "cost": self.cost_summary(),
            "stopped": self.stopped,
        }


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _instances(trace: FrameTrace, epsilon_px: float) -> list[Instance]:
    out = []
    for lab in trace.labels:
        inst = Instance.from_mask(
            lab.mask,
            label=lab.label,
            keyword=lab.keyword,
            score=lab.score,
            turn=lab.turn,
            epsilon_px=epsilon_px,
        )
        if inst is None:
            log.info("accepted mask for %r is too small to polygonise; dropped", lab.keyword)
            continue
        out.append(inst)
    return out


def teach(
    frames: Sequence[FrameSource],
    out_dir: Path,
    *,
    client: ChatCompleter,
    segmenter: OpenVocabSegmenter,
    prompts: PromptSet,
    context: PlatformContext,
    settings: LoopSettings | None = None,
    run_info: Mapping[str, Any] | None = None,
    resume: bool = True,
    epsilon_px: float = 0.2,
    clock: Callable[[], float] = time.monotonic,
    now: Callable[[], _dt.datetime] = lambda: _dt.datetime.now(_dt.UTC),
    progress: bool = False,
) -> TeachReport:
    """Label ``frames`` into the dataset at ``out_dir``.

    Parameters
    ----------
    frames
        From :func:`discover_frames`.
    out_dir
        Dataset root (created; existing labelled frames are reused when ``resume``).
    client, segmenter, prompts, context, settings
        As for :func:`~perception.teacher.loop.label_frame`.
    run_info
        Recorded in every provenance record (endpoint, model …); also the resume key
        together with the prompt fingerprint and the mode.
    epsilon_px
        Polygon simplification tolerance, pixels.
    clock, now
        Monotonic seconds; wall-clock UTC time for the records.
    progress
        Show a progress bar on stderr.

    Raises
    ------
    TeacherError
        The endpoint refused with 401/403/404 (every frame would fail alike) or the
        segmenter broke its contract: the run stops after writing what it has.
    """
    settings = settings or LoopSettings()
    run_info = dict(run_info or {})
    writer = DatasetWriter(Path(out_dir))
    writer.prepare()
    report = TeachReport(frames=len(frames))
    coco_frames: list[dict[str, Any]] = []
    mode = "review" if settings.review else "single_pass"
    fingerprint = prompts.fingerprint
    common = {
        "mode": mode,
        "vlm": run_info,
        "segmenter": getattr(segmenter, "name", type(segmenter).__name__),
        "prompts": {"version": prompts.version, "source": prompts.source, "sha256": fingerprint},
        "platform_context": context.as_dict(),
        "settings": asdict(settings),
    }

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(frames), unit="frame", desc="teach", dynamic_ncols=True)
    try:
        for src in frames:
            rec = _one_frame(
                src,
                writer,
                client=client,
                segmenter=segmenter,
                prompts=prompts,
                context=context,
                settings=settings,
                common=common,
                resume=resume,
                epsilon_px=epsilon_px,
                clock=clock,
                now=now,
                report=report,
            )
            if rec is not None:
                coco_frames.append(rec)
            if bar is not None:
                cost = report.cost_summary()
                bar.set_postfix(failed=report.failed, tokens=cost["total_tokens"], refresh=False)
                bar.update(1)
            if report.stopped is not None:
                break
    finally:
        if bar is not None:
            bar.close()
        coco_frames.sort(key=lambda f: (f["split"], f["file_name"]))
        writer.write_data_yaml()
        writer.write_coco(coco_frames)
        (writer.root / "teach_report.json").write_text(
            json.dumps(report.as_dict(), indent=2), encoding="utf-8"
        )
    if report.stopped is not None:
        raise TeacherError(report.stopped)
    return report


def _one_frame(
    src: FrameSource,
    writer: DatasetWriter,
    *,
    client: ChatCompleter,
    segmenter: OpenVocabSegmenter,
    prompts: PromptSet,
    context: PlatformContext,
    settings: LoopSettings,
    common: Mapping[str, Any],
    resume: bool,
    epsilon_px: float,
    clock: Callable[[], float],
    now: Callable[[], _dt.datetime],
    report: TeachReport,
) -> dict[str, Any] | None:
    """Label (or reuse) one frame; returns its COCO record, or ``None`` if it failed."""
    name = src.path.name
    prov_path = writer.root / "provenance" / f"{src.path.stem}.json"
    digest = _sha256(src.path)
    image = cv2.imread(str(src.path), cv2.IMREAD_COLOR)
    base: dict[str, Any] = {
        "schema": PROVENANCE_SCHEMA,
        "frame": name,
        "source": str(src.path.resolve()),
        "sha256": digest,
        "split": src.split,
        "width_px": None if image is None else int(image.shape[1]),
        "height_px": None if image is None else int(image.shape[0]),
        **common,
    }

    if resume and prov_path.is_file():
        old = _read_json(prov_path)
        if old is not None and _reusable(old, base):
            instances = [Instance.from_dict(d) for d in old["instances"]]
            writer.remove_frame(split=src.split, name=name)
            writer.write_frame(
                split=src.split,
                source=src.path,
                width_px=old["width_px"],
                height_px=old["height_px"],
                instances=instances,
            )
            if old["split"] != src.split:
                old["split"] = src.split
                _write_json(prov_path, old)
            report.reused += 1
            for inst in instances:
                report.instances[inst.label.value] += 1
            log.info("%s: reused the labels in %s", name, prov_path)
            return {
                "split": src.split,
                "file_name": name,
                "width_px": old["width_px"],
                "height_px": old["height_px"],
                "instances": instances,
            }

    writer.remove_frame(split=src.split, name=name)
    if image is None:
        msg = f"cannot read {str(src.path)!r} as an image"
        _write_json(prov_path, {**base, "status": "failed", "error": msg, "created_utc": _ts(now)})
        report.failed += 1
        report.failures.append({"frame": name, "error": msg})
        log.error("%s: %s", name, msg)
        return None

    try:
        trace = label_frame(
            image,
            client=client,
            segmenter=segmenter,
            prompts=prompts,
            context=context,
            settings=settings,
            clock=clock,
        )
    except FrameLabelError as exc:
        trace = exc.trace
        failed = {**base, **_trace_record(trace), "status": "failed", "error": str(exc)}
        _write_json(prov_path, {**failed, "instances": [], "created_utc": _ts(now)})
        report.failed += 1
        report.failures.append({"frame": name, "error": str(exc)})
        report.costs.append(trace.cost())
        log.error("%s: not labelled: %s", name, exc)
        cause = exc.__cause__
        if isinstance(cause, VlmRejected) and cause.fatal:
            report.stopped = f"stopped after {name}: {cause}"
        return None
    except TeacherError as exc:
        report.stopped = f"stopped at {name}: {exc}"
        return None

    instances = _instances(trace, epsilon_px)
    writer.write_frame(
        split=src.split,
        source=src.path,
        width_px=image.shape[1],
        height_px=image.shape[0],
        instances=instances,
    )
    record = {
        **base,
        **_trace_record(trace),
        "status": "labelled",
        "error": None,
        "instances": [i.as_dict() for i in instances],
        "created_utc": _ts(now),
    }
    _write_json(prov_path, record)
    report.labelled += 1
    report.costs.append(trace.cost())
    for inst in instances:
        report.instances[inst.label.value] += 1
    return {
        "split": src.split,
        "file_name": name,
        "width_px": int(image.shape[1]),
        "height_px": int(image.shape[0]),
        "instances": instances,
    }


def _trace_record(trace: FrameTrace) -> dict[str, Any]:
    return {
        "cost": trace.cost(),
        "calls": [c.as_dict() for c in trace.vlm_calls],
        "segmenter_calls": [s.as_dict() for s in trace.segmenter_calls],
        "unreviewed_keywords": list(trace.unreviewed_keywords),
    }


def _reusable(old: Mapping[str, Any], base: Mapping[str, Any]) -> bool:
    return (
        old.get("schema") == PROVENANCE_SCHEMA
        and old.get("status") == "labelled"
        and old.get("sha256") == base["sha256"]
        and old.get("mode") == base["mode"]
        and old.get("vlm", {}).get("model") == base["vlm"].get("model")
        and old.get("prompts", {}).get("sha256") == base["prompts"]["sha256"]
        and isinstance(old.get("instances"), list)
        and isinstance(old.get("width_px"), int)
    )


def _read_json(p: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        log.warning("ignoring unreadable provenance record %s", p)
        return None
    return data if isinstance(data, dict) else None


def _write_json(p: Path, data: Mapping[str, Any]) -> None:
    tmp = p.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, ensure_ascii=False), encoding="utf-8")
    tmp.replace(p)


def _ts(now: Callable[[], _dt.datetime]) -> str:
    return now().isoformat(timespec="seconds")
