"""The distillation experiment: teachers → pseudo-label datasets → students → one table.

What :func:`run_distillation` does with a labelled dataset ``DATA`` (the truth) and a
truth-objects lookup (:mod:`perception.teacher.truth_objects`):

1. optionally refits each teacher's noise settings on training frames
   (:func:`~perception.teacher.noise_fit.fit_noise`);
2. labels the training frames used, all validation frames and all test frames with
   each simulated teacher into ``OUT/pseudo/<teacher>/`` (images linked, not copied);
3. scores each teacher's pseudo-labels against the truth on the **test** split (held-out
   scenes) and on the training frames (where the fit was done), with the metric code
   of ``coglance eval``;
4. trains one student per teacher on that teacher's pseudo-labels only — training and
   validation (checkpoint and threshold choice) never see the truth —
   into ``OUT/students/<teacher>/``; optionally one more on the truth itself (``exact``,
   the same budget's ceiling);
5. scores every student on the test split against the truth (``score_model``, i.e.
   ``coglance eval`` at the model card's threshold) and times its inference;
6. adds scene-bootstrap intervals (:mod:`perception.teacher.intervals`) and returns
   the report (``distill_report.json``; Markdown by
   :mod:`perception.teacher.distill_markdown`).

Re-running with the same settings reuses what is already there: a pseudo-label dataset
whose ``teach_report.json`` has the same teacher settings, seed and frames; a student
whose finished run has the same training configuration (an unfinished one resumes).
"""

from __future__ import annotations

import json
import logging
import shutil
import statistics
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coglance.errors import PerceptionError
from coglance.perception.data.discover import open_dataset
from coglance.perception.data.samples import LabelledImage, LabelledSet, Sample, Task
from coglance.perception.evaluation import OcclusionEvaluator
from coglance.perception.teacher.intervals import frame_counts, metrics_from_counts, scene_bootstrap
from coglance.perception.teacher.noise_fit import fit_noise
from coglance.perception.teacher.presets import TARGETS
from coglance.perception.teacher.quality import (
    CLASS_NAMES,
    PAPER_DISTILLED,
    PAPER_NO_REVIEW,
    PAPER_SELF_REVIEW,
    QualityMeter,
)
from coglance.perception.teacher.simulated import NoiseSettings, TruthFrame
from coglance.perception.teacher.simulated_run import (
    WRITER_VERSION,
    SimulatedFrame,
    settings_digest,
    simulate_teach,
)
from coglance.perception.teacher.truth_objects import truth_frame

__all__ = [
    "REPORT_SCHEMA",
    "DistillConfig",
    "fit_teachers",
    "run_distillation",
    "train_images_of",
]

log = logging.getLogger("coglance.distill")

REPORT_SCHEMA = "coglance-distill-report/1"
#: The paper's pipeline per frame (Table pipeline timing; system comparison).
PAPER_TOKENS_PER_FRAME = 16_700
PAPER_SECONDS_PER_FRAME = 13.344
_EVAL_FLOOR = 0.05  # as perception.scoring: decode once down to this confidence


@dataclass(frozen=True, kw_only=True)
class DistillConfig:
    """One distillation experiment.

    Parameters
    ----------
    data
        The labelled dataset (truth): train, val and test splits.
    out
        Report folder (pseudo-label datasets, student runs, report files).
    teachers
        Simulated teachers; each gets a student.
    seed
        Teacher and training seed.
    epochs, batch, threads, arch, device, lr
        Student training budget (:class:`perception.training.trainer.TrainConfig`).
    train_frames
        Use the first N training frames in name order (whole scenes for simulator
        datasets, whose names start with the scene); ``None`` = all.
    exact_student
        Also train a student on the truth with the same budget.
    fit, fit_frames, fit_rounds
        Refit the teachers' settings first, on ``fit_frames`` training frames spread
        evenly over the ones used, in ``fit_rounds`` rounds.
    bootstrap
        Scene-bootstrap resamples for the intervals (0 = none).
    """

    data: Path
    out: Path
    teachers: tuple[NoiseSettings, ...]
    seed: int = 0
    epochs: int = 8
    batch: int = 16
    threads: int | None = 1
    arch: str = "nano"
    device: str = "cpu"
    lr: float = 1e-2
    train_frames: int | None = None
    exact_student: bool = False
    fit: bool = False
    fit_frames: int = 600
    fit_rounds: int = 16
    bootstrap: int = 1000
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [t.name for t in self.teachers]
        if not names or len(set(names)) != len(names) or "exact" in names:
            raise PerceptionError(
                f"teachers must be one or more distinct names other than 'exact', got {names}"
            )
        if self.train_frames is not None and self.train_frames < 1:
            raise PerceptionError(f"train_frames must be >= 1, got {self.train_frames}")
        if self.fit and (self.fit_frames < 1 or self.fit_rounds < 1):
            raise PerceptionError("fit_frames and fit_rounds must be >= 1")


TruthLookup = Callable[[str, str], Mapping[str, Any] | None]


def _scene(sample: Sample) -> str:
    if sample.meta is not None and sample.meta.scene_id:
        return sample.meta.scene_id
    return sample.name


def _frames(
    images: Sequence[LabelledImage], split: str, lookup: TruthLookup
) -> Iterator[tuple[LabelledImage, Sample, TruthFrame]]:
    for im in images:
        s = im.load(with_masks=True)
        yield im, s, truth_frame(s, lookup(split, im.name))


def _pseudo_reusable(root: Path, settings: NoiseSettings, seed: int, n: int) -> bool:
    p = root / "teach_report.json"
    if not p.is_file():
        return False
    try:
        doc = json.loads(p.read_text())
        sim = doc["simulated"]
        return (
            sim["settings_sha256"] == settings_digest(settings)
            and sim["seed"] == seed
            and sim.get("writer_version") == WRITER_VERSION
            and doc["labelled"] == n
        )
    except (OSError, ValueError, KeyError, TypeError):
        return False


def _score_teacher(
    pseudo: Path, truth_set: LabelledSet, names: set[str] | None, bootstrap: int, seed: int
) -> dict[str, Any]:
    """Teacher vs truth on one split (optionally a subset of its frames), with intervals."""
    pseudo_set = open_dataset(pseudo, Task.OCCLUSION, truth_set.split)
    by_name = {im.name: im for im in pseudo_set.images}
    total = QualityMeter()
    scenes, counts = [], []
    for im in truth_set.images:
        if names is not None and im.name not in names:
            continue
        t = im.load(with_masks=True)
        p = by_name[im.name].load(with_masks=True) if im.name in by_name else None
        total.add_sample(t, p)
        one = QualityMeter()
        one.add_sample(t, p)
        scenes.append(_scene(t))
        counts.append(frame_counts(one.report()))
    report = total.report()
    report["split"] = truth_set.split
    if bootstrap:
        report["interval"] = scene_bootstrap(scenes, counts, resamples=bootstrap, seed=seed)
    return report


def _train_student(cfg: DistillConfig, data: Path, run: Path, imgsz: tuple[int, int]) -> Path:
    from coglance.perception.training.checkpoint import load_checkpoint
    from coglance.perception.training.trainer import TrainConfig, train

    tc = TrainConfig(
        task=Task.OCCLUSION,
        data=data,
        out=run,
        epochs=cfg.epochs,
        batch=cfg.batch,
        imgsz=imgsz,
        seed=cfg.seed,
        device=cfg.device,
        arch=cfg.arch,
        lr=cfg.lr,
        threads=cfg.threads,
    )
    last = run / "last.pt"
    if last.is_file():
        ck = load_checkpoint(last)
        same = {**ck["config"], "epochs": tc.epochs} == {**tc.to_dict(), "epochs": tc.epochs}
        if same and int(ck["epoch"]) >= tc.epochs and (run / "best.pt").is_file():
            log.info("%s: finished run with the same configuration; reused", run)
            return run / "best.pt"
        if same and int(ck["epoch"]) < tc.epochs:
            log.info("%s: resuming after epoch %d", run, int(ck["epoch"]))
            return train(tc, resume=True, progress=False).best
        log.info("%s: holds a different run; replaced", run)
        shutil.rmtree(run)
    return train(tc, progress=False).best


def _score_student(
    best: Path, cfg: DistillConfig, truth_set: LabelledSet
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``coglance eval`` on the test split, intervals, and inference timing."""
    from coglance.perception.predictors import load_model
    from coglance.perception.scoring import score_model

    model = load_model(best, device=cfg.device, threads=cfg.threads or 1)
    scored = score_model(model, cfg.data, split=truth_set.split)
    report = scored.report
    thr = scored.threshold
    scenes, counts, times = [], [], []
    for im in truth_set.images:
        s = im.load(with_masks=True)
        t0 = time.perf_counter()
        raw = model.predict_raw(s.image_bgr, threshold=min(_EVAL_FLOOR, thr))
        times.append(time.perf_counter() - t0)
        ev = OcclusionEvaluator(CLASS_NAMES)
        ev.add_sample(raw, s)
        scenes.append(_scene(s))
        counts.append(frame_counts(ev.report(thr)))
    summed = metrics_from_counts(sum(counts))  # type: ignore[arg-type]
    for k in ("precision", "recall", "allocation_accuracy"):
        a, b = summed[k], report[k]
        if (a is None) != (b is None) or (a is not None and abs(a - b) > 1e-9):
            raise PerceptionError(f"per-frame counts disagree with the evaluator on {k}: {a} {b}")
    if cfg.bootstrap:
        report["interval"] = scene_bootstrap(scenes, counts, resamples=cfg.bootstrap, seed=cfg.seed)
    timing = {
        "frames": len(times),
        "median_ms": round(statistics.median(times) * 1000, 2) if times else None,
        "backend": f"PyTorch checkpoint, {cfg.device}, {cfg.threads or 'default'} thread(s)",
    }
    return report, timing


def _history(run: Path) -> dict[str, Any]:
    from coglance.perception.training.checkpoint import load_checkpoint

    ck = load_checkpoint(run / "last.pt")
    hist = ck["history"]
    best = next((h for h in hist if h["epoch"] == ck["best_epoch"]), hist[-1])
    return {
        "epochs": len(hist),
        "best_epoch": int(ck["best_epoch"]),
        "train_time_s": round(sum(float(h["train_time_s"]) for h in hist), 1),
        "val_time_s": round(sum(float(h["val_time_s"]) for h in hist), 1),
        "pseudo_val": {
            k: best.get(f"val_{k}")
            for k in ("precision", "recall", "f1", "allocation_accuracy", "joint_f1", "conf")
        },
    }


def fit_teachers(
    cfg: DistillConfig,
    train_images: Sequence[LabelledImage],
    lookup: TruthLookup,
    step: Callable[[str], None] = lambda _msg: None,
) -> tuple[tuple[NoiseSettings, ...], dict[str, Any]]:
    """Refit each of ``cfg.teachers`` to its targets (:data:`~perception.teacher.presets.TARGETS`).

    The fitting frames are ``cfg.fit_frames`` of ``train_images``, evenly spread.

    Returns
    -------
    tuple
        The fitted settings and, per teacher, the fit's record (frames, rounds, settings).
    """
    stride = max(1, len(train_images) // cfg.fit_frames)
    fit_images = train_images[::stride][: cfg.fit_frames]
    step(f"loading {len(fit_images)} fitting frames")
    fit_frames = [tf for _, _, tf in _frames(fit_images, "train", lookup)]
    out, records = [], {}
    for t in cfg.teachers:
        if t.name not in TARGETS:
            raise PerceptionError(
                f"teacher {t.name!r} has no quality targets to fit to; known: {sorted(TARGETS)}"
            )
        step(f"fitting teacher {t.name} ({cfg.fit_rounds} rounds)")
        res = fit_noise(fit_frames, TARGETS[t.name], t, seed=cfg.seed, rounds=cfg.fit_rounds)
        out.append(res.settings)
        records[t.name] = {
            "frames": len(fit_frames),
            "targets": TARGETS[t.name].to_dict(),
            "rounds": res.rounds,
            "settings": res.settings.to_dict(),
        }
    return tuple(out), records


def train_images_of(cfg: DistillConfig, train_set: LabelledSet) -> tuple[LabelledImage, ...]:
    """The training frames an experiment uses: the first ``train_frames`` by name."""
    return train_set.images[: cfg.train_frames]


def run_distillation(
    cfg: DistillConfig,
    lookup: TruthLookup,
    *,
    truth_source: str,
    on_step: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the experiment (see the module docstring) and return the report.

    Parameters
    ----------
    cfg
        The experiment.
    lookup
        ``(split, frame name) → truth-objects record`` (or ``None``).
    truth_source
        How the records were made, for the report.
    on_step
        Called with a line describing each step as it starts.
    """
    step = on_step or (lambda _msg: None)
    cfg.out.mkdir(parents=True, exist_ok=True)
    sets = {s: open_dataset(cfg.data, Task.OCCLUSION, s) for s in ("train", "val", "test")}
    for s, d in sets.items():
        if not len(d):
            raise PerceptionError(f"{cfg.data}: the {s} split has no images")
    train_images = train_images_of(cfg, sets["train"])
    first = train_images[0].load(with_masks=False).image_bgr
    imgsz = (int(first.shape[1]), int(first.shape[0]))
    used = {
        "train": [im.name for im in train_images],
        "val": [im.name for im in sets["val"].images],
        "test": [im.name for im in sets["test"].images],
    }
    meta_dir = next((cfg.data / d for d in ("meta", "metadata") if (cfg.data / d).is_dir()), None)

    teachers = list(cfg.teachers)
    fits: dict[str, Any] = {}
    if cfg.fit:
        fitted, fits = fit_teachers(cfg, train_images, lookup, step)
        teachers = list(fitted)

    runs: list[tuple[str, NoiseSettings]] = [(t.name, t) for t in teachers]
    if cfg.exact_student:
        runs.append(("exact", NoiseSettings.exact()))
    n_frames = sum(len(v) for v in used.values())
    teacher_rows: dict[str, Any] = {}
    for name, settings in runs:
        root = cfg.out / "pseudo" / name
        if _pseudo_reusable(root, settings, cfg.seed, n_frames):
            step(f"teacher {name}: pseudo-labels already in {root}")
            teach_doc = json.loads((root / "teach_report.json").read_text())
        else:
            step(f"teacher {name}: labelling {n_frames} frames into {root}")
            if root.exists():
                shutil.rmtree(root)

            def frames(settings_name: str = name) -> Iterator[SimulatedFrame]:
                for split in ("train", "val", "test"):
                    images = train_images if split == "train" else sets[split].images
                    for im, _, tf in _frames(images, split, lookup):
                        yield SimulatedFrame(split=split, image_path=im.image_path, truth=tf)

            teach_doc = simulate_teach(
                frames(),
                root,
                settings,
                seed=cfg.seed,
                truth_source=truth_source,
                metadata=meta_dir,
            )
        step(f"teacher {name}: scoring pseudo-labels against the truth")
        teacher_rows[name] = {
            "settings": settings.to_dict(),
            "dataset": str(root),
            "teach_report": {k: teach_doc[k] for k in ("frames", "instances", "cost", "simulated")},
            "test": _score_teacher(root, sets["test"], None, cfg.bootstrap, cfg.seed),
            "train": _score_teacher(root, sets["train"], set(used["train"]), 0, cfg.seed),
        }

    students: dict[str, Any] = {}
    for name, _ in runs:
        run = cfg.out / "students" / name
        step(
            f"student of {name}: {cfg.epochs} epochs on {len(train_images)} frames "
            f"({cfg.arch}, {cfg.threads or 'default'} thread(s)) in {run} (trained unless done)"
        )
        t0 = time.perf_counter()
        best = _train_student(cfg, cfg.out / "pseudo" / name, run, imgsz)
        wall = time.perf_counter() - t0
        step(f"student of {name}: scoring on the test split")
        test, timing = _score_student(best, cfg, sets["test"])
        students[name] = {
            "teacher": name,
            "run": str(run),
            "checkpoint": str(best),
            "training": {**_history(run), "wall_time_s_this_call": round(wall, 1)},
            "test": test,
            "inference": timing,
        }

    return {
        "schema": REPORT_SCHEMA,
        "config": {
            "data": str(cfg.data),
            "out": str(cfg.out),
            "seed": cfg.seed,
            "epochs": cfg.epochs,
            "batch": cfg.batch,
            "threads": cfg.threads,
            "arch": cfg.arch,
            "device": cfg.device,
            "lr": cfg.lr,
            "image_size": list(imgsz),
            "train_frames": len(train_images),
            "fit": cfg.fit,
            "bootstrap_resamples": cfg.bootstrap,
            **dict(cfg.extra),
        },
        "truth_source": truth_source,
        "frames": {s: len(v) for s, v in used.items()},
        "test_masks": sets["test"].class_counts(),
        "fits": fits,
        "teachers": teacher_rows,
        "students": students,
        "paper": {
            "no-review": PAPER_NO_REVIEW.to_dict(),
            "self-review": PAPER_SELF_REVIEW.to_dict(),
            "distilled": PAPER_DISTILLED.to_dict(),
        },
        "labelling_cost": {
            "frames_labelled": n_frames,
            "paper_tokens_per_frame": PAPER_TOKENS_PER_FRAME,
            "paper_seconds_per_frame": PAPER_SECONDS_PER_FRAME,
            "paper_pipeline_tokens_for_these_frames": PAPER_TOKENS_PER_FRAME * n_frames,
            "paper_pipeline_hours_for_these_frames": round(
                PAPER_SECONDS_PER_FRAME * n_frames / 3600, 2
            ),
        },
    }
