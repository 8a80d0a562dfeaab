"""``coglance distill-report``: the paper's distillation table for the simulated world."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import shlex
import sys
from pathlib import Path
from typing import Any

from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register"]

log = logging.getLogger("coglance.distill")

_TRUTH_FILE = "truth_objects.jsonl"
_TRUTH_SIDECAR = "truth_objects.source.json"


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "distill-report",
        help="simulated VLM teachers → pseudo-labels → students; the model-level table",
        description=(
            "Reproduce the paper's distillation table on a labelled simulated dataset: label "
            "its frames with simulated VLM teachers (a seeded noise model of the real "
            "pipeline's errors, with and without self-review), train the onboard occlusion "
            "model on each teacher's pseudo-labels only, and score teachers and students "
            "against the truth on the held-out test scenes (P/R/F1 @ IoU 0.5, allocation "
            "accuracy, per class, scene-bootstrap intervals). Writes REPORT_DIR/"
            "distill_report.md and .json, the pseudo-label datasets (pseudo/<teacher>/) and "
            "the student runs (students/<teacher>/). Re-running reuses finished parts."
        ),
    )
    p.add_argument("--data", type=Path, required=True, metavar="DIR", help="simulated dataset")
    p.add_argument("--out", type=Path, required=True, metavar="REPORT_DIR")
    p.add_argument("--seed", type=int, default=0, help="teacher and training seed (default 0)")
    p.add_argument("--epochs", type=int, default=8, help="student epochs (default 8)")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--arch", default="nano", choices=["nano", "small", "tiny"])
    p.add_argument("--device", default="cpu")
    p.add_argument("--lr", type=float, default=1e-2)
    p.add_argument(
        "--train-frames",
        type=int,
        default=None,
        metavar="N",
        help="use the first N training frames in name order (whole scenes); default all",
    )
    p.add_argument(
        "--teachers",
        default="no-review,self-review",
        help="comma-separated teacher names: presets, or names from --teacher-settings",
    )
    p.add_argument(
        "--teacher-settings",
        type=Path,
        metavar="FILE.json",
        help="noise settings to use instead of the presets: a JSON list of settings objects "
        "(as in the report's teachers.<name>.settings)",
    )
    p.add_argument(
        "--exact-student",
        action="store_true",
        help="also train a student on the truth itself with the same budget (a ceiling)",
    )
    p.add_argument(
        "--fit",
        action="store_true",
        help="refit the teachers' noise settings to the paper's teacher figures first",
    )
    p.add_argument(
        "--fit-only",
        action="store_true",
        help="only fit: write REPORT_DIR/fitted_teachers.json (for --teacher-settings) and stop",
    )
    p.add_argument("--fit-frames", type=int, default=600, metavar="N")
    p.add_argument("--fit-rounds", type=int, default=16, metavar="N")
    p.add_argument(
        "--bootstrap", type=int, default=1000, metavar="N", help="scene-bootstrap resamples"
    )
    p.add_argument(
        "--truth-objects",
        type=Path,
        metavar="FILE.jsonl",
        help="truth-objects file to use instead of re-rendering the dataset's scenes",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    add_json_flag(p)
    p.set_defaults(func=run)


def _teachers(names: str, settings_file: Path | None) -> tuple[Any, ...]:
    from coglance.errors import PerceptionError
    from coglance.perception.teacher.presets import PRESETS
    from coglance.perception.teacher.simulated import NoiseSettings

    known = dict(PRESETS)
    if settings_file is not None:
        try:
            doc = json.loads(settings_file.read_text())
        except (OSError, ValueError) as exc:
            raise PerceptionError(f"{settings_file}: cannot read noise settings: {exc}") from exc
        items = doc if isinstance(doc, list) else [doc]
        for d in items:
            s = NoiseSettings.from_dict(d)
            known[s.name] = s
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    missing = [n for n in wanted if n not in known]
    if missing or not wanted:
        raise PerceptionError(
            f"--teachers: unknown teacher(s) {missing or names!r}; known: {sorted(known)}"
        )
    return tuple(known[n] for n in wanted)


def _truth(args: argparse.Namespace, wanted: dict[str, list[str]], progress: bool):
    """The truth-objects lookup and how it was made (cached in REPORT_DIR)."""
    from coglance.mission.commands._distill_truth import truth_records
    from coglance.perception.teacher.truth_objects import read_truth_objects, write_truth_objects

    if args.truth_objects is not None:
        recs = read_truth_objects(args.truth_objects)
        return recs, f"file {args.truth_objects}"
    path = args.out / _TRUTH_FILE
    sidecar = args.out / _TRUTH_SIDECAR
    key = {"data": str(args.data.resolve()), "frames": wanted}
    if path.is_file() and sidecar.is_file():
        try:
            side = json.loads(sidecar.read_text())
        except ValueError:
            side = {}
        if side.get("key") == key:
            return read_truth_objects(path), side["how"]
    records, how = truth_records(args.data, wanted, progress=progress)
    write_truth_objects(path, records)
    sidecar.write_text(json.dumps({"key": key, "how": how}) + "\n")
    return read_truth_objects(path), how


def _command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (every option spelled out)."""
    words = ["coglance", "distill-report", "--data", str(args.data), "--out", str(args.out)]
    for opt in ("seed", "epochs", "batch", "threads", "arch", "device", "lr", "train_frames"):
        v = getattr(args, opt)
        if v is not None:
            words += [f"--{opt.replace('_', '-')}", str(v)]
    words += ["--teachers", args.teachers]
    if args.teacher_settings is not None:
        words += ["--teacher-settings", str(args.teacher_settings)]
    if args.exact_student:
        words.append("--exact-student")
    if args.fit:
        words += [
            "--fit",
            "--fit-frames",
            str(args.fit_frames),
            "--fit-rounds",
            str(args.fit_rounds),
        ]
    words += ["--bootstrap", str(args.bootstrap)]
    if args.truth_objects is not None:
        words += ["--truth-objects", str(args.truth_objects)]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    from coglance.mission.commands.train import passive_openmp

    passive_openmp()
    from coglance.perception.data.discover import open_dataset
    from coglance.perception.data.samples import Task
    from coglance.perception.teacher.distill import (
        DistillConfig,
        fit_teachers,
        run_distillation,
        train_images_of,
    )
    from coglance.perception.teacher.distill_markdown import render_markdown

    progress = not args.no_progress and not args.json
    args.out = args.out.resolve()
    args.data = args.data.resolve()
    teachers = _teachers(args.teachers, args.teacher_settings)
    cfg = DistillConfig(
        data=args.data,
        out=args.out,
        teachers=teachers,
        seed=args.seed,
        epochs=args.epochs,
        batch=args.batch,
        threads=args.threads,
        arch=args.arch,
        device=args.device,
        lr=args.lr,
        train_frames=args.train_frames,
        exact_student=args.exact_student,
        fit=args.fit or args.fit_only,
        fit_frames=args.fit_frames,
        fit_rounds=args.fit_rounds,
        bootstrap=args.bootstrap,
        extra={"command": _command(args)},
    )
    wanted = {
        s: [im.name for im in open_dataset(args.data, Task.OCCLUSION, s).images]
        for s in ("train", "val", "test")
    }
    wanted["train"] = wanted["train"][: args.train_frames]
    args.out.mkdir(parents=True, exist_ok=True)

    def step(msg: str) -> None:
        log.info("%s", msg)
        if progress:
            print(f"distill-report: {msg}", file=sys.stderr, flush=True)

    step("collecting the truth objects (negatives, identities)")
    records, how = _truth(args, wanted, progress)

    def lookup(split: str, name: str) -> Any:
        return records.get((split, name))

    if args.fit_only:
        train_set = open_dataset(args.data, Task.OCCLUSION, "train")
        fitted, fits = fit_teachers(cfg, train_images_of(cfg, train_set), lookup, step)
        path = args.out / "fitted_teachers.json"
        path.write_text(json.dumps([s.to_dict() for s in fitted], indent=2) + "\n")
        summary = {
            name: {"settings": f["settings"], "measured": f["rounds"][-1]["measured"]}
            for name, f in fits.items()
        }
        lines = [f"fitted settings: {path}"]
        for name, f in summary.items():
            m = f["measured"]
            lines.append(
                f"  {name}: P {m['precision']} R {m['recall']} F1 {m['f1']} "
                f"alloc {m['allocation_accuracy']} on {fits[name]['frames']} fitting frames"
            )
        emit(args, {"file": str(path), "fits": fits}, "\n".join(lines))
        return 0
    # The trainer writes one line per epoch to stdout; stdout is for the report here.
    with contextlib.redirect_stdout(sys.stderr):
        report = run_distillation(cfg, lookup, truth_source=how, on_step=step)
    md = render_markdown(report)
    (args.out / "distill_report.json").write_text(json.dumps(report, indent=2) + "\n")
    (args.out / "distill_report.md").write_text(md)
    emit(args, report, md)
    return 0
