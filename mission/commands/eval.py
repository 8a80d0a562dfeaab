"""``coglance eval``: score a model on a labelled dataset split; export calibration scores."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "eval",
        help="score a model: P/R/F1 @ IoU 0.5, allocation accuracy, per-class, by view",
        description=(
            "Run a model (.pt checkpoint, our .onnx, or an Ultralytics YOLO .onnx) on a "
            "dataset split and print the paper's metrics: precision, recall, F1 at IoU 0.5, "
            "allocation accuracy on matched masks and the per-class table for occlusions; "
            "per-class precision/recall and accuracy by aerial/ground view for detections. "
            "--export-scores writes the .npz that 'coglance calibrate' reads."
        ),
    )
    p.add_argument("--model", type=Path, required=True, metavar="M")
    p.add_argument("--data", type=Path, required=True, metavar="DIR")
    p.add_argument("--split", default="test", help="dataset split (default test)")
    p.add_argument(
        "--conf", type=float, default=None, help="confidence threshold (default: the model's)"
    )
    p.add_argument("--iou", type=float, default=0.5, help="match IoU (default 0.5)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads for .onnx models")
    p.add_argument("--device", default="cpu", help="torch device for .pt checkpoints")
    p.add_argument(
        "--class-map",
        default=None,
        help="Ultralytics models: 'model_class=our_class,…' (empty target drops a class)",
    )
    p.add_argument("--export-scores", type=Path, default=None, metavar="FILE.npz")
    add_json_flag(p)
    p.set_defaults(func=run)


def _f(v: Any) -> str:
    return "   —  " if v is None else f"{v:6.3f}"


def _text(r: dict[str, Any]) -> str:
    lines = [
        f"{r['task']} model {r['model']} on {r['data']} [{r['split']}]: {r['images']} images, "
        f"conf ≥ {r['conf_threshold']:.3f}, IoU ≥ {r['iou_threshold']}",
        f"  predictions {r['n_predictions']}, true {r['n_true']}, matched {r['n_matched']}",
    ]
    key = "allocation_accuracy" if r["task"] == "occlusion" else "accuracy"
    label = "alloc acc" if r["task"] == "occlusion" else "accuracy"
    lines.append(
        f"  precision {_f(r['precision'])}  recall {_f(r['recall'])}  F1 {_f(r['f1'])}  "
        f"{label} {_f(r[key])}  joint F1 {_f(r['joint_f1'])}"
    )
    lines.append(
        f"  {'class':<12} {'n_true':>6} {'P':>6} {'R':>6} {'F1':>6}"
        + (f" {'alloc':>6}" if r["task"] == "occlusion" else "")
    )
    for name, row in r["per_class"].items():
        extra = f" {_f(row['allocation_accuracy'])}" if r["task"] == "occlusion" else ""
        lines.append(
            f"  {name:<12} {row['n_true']:>6} {_f(row['precision'])} {_f(row['recall'])} "
            f"{_f(row['f1'])}{extra}"
        )
    for view, row in r.get("by_view", {}).items():
        lines.append(
            f"  view {view:<7} true {row['n_true']:>5}  P {_f(row['precision'])} "
            f"R {_f(row['recall'])} accuracy {_f(row['accuracy'])}"
        )
    vis = r.get("visibility")
    if vis:
        share = f"{vis['min_fraction']:.0%}"
        for name, row in vis["per_class"].items():
            per_view = ", ".join(
                f"{v} {_f(t[name]['recall']).strip()} of {t[name]['n_true']}"
                for v, t in vis["by_view"].items()
            )
            lines.append(
                f"  {name} ≥ {share} visible: recall {_f(row['recall'])} of {row['n_true']}"
                + (f" ({per_view})" if per_view else "")
            )
    if r.get("by_size"):
        bands = ", ".join(
            f"{b} {_f(row['recall']).strip()} of {row['n_true']}" for b, row in r["by_size"].items()
        )
        lines.append(f"  recall by size (√area px): {bands}")
    lines.append(
        f"  best joint F1 {r['best_joint_f1']:.3f} at conf {r['best_joint_f1_threshold']:.3f}"
    )
    if "scores_file" in r:
        lines.append(f"  calibration scores: {r['scores_units']} units → {r['scores_file']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from coglance.mission.commands.train import passive_openmp

    passive_openmp()
    from coglance.perception.predictors import load_model, parse_class_map
    from coglance.perception.scoring import score_model, write_scores_npz

    model = load_model(
        args.model,
        threads=args.threads,
        device=args.device,
        class_map=parse_class_map(args.class_map),
    )
    scored = score_model(
        model,
        args.data,
        split=args.split,
        conf_threshold=args.conf,
        iou_threshold=args.iou,
        progress=not args.json,
    )
    report = scored.report
    if args.export_scores is not None:
        report["scores_units"] = write_scores_npz(scored, args.export_scores)
        report["scores_file"] = str(args.export_scores)
    emit(args, report, _text(report))
    return 0
