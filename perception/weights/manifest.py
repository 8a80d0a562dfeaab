"""Write ``models.json``: what the shipped files are, where they came from, what they score.

Run by ``make models`` after training, export, evaluation and calibration::

    python -m perception.weights.manifest --root perception/weights \\
        --eval occlusion=perception/weights/eval/occlusion_test.json \\
        --eval detector=perception/weights/eval/detector_test.json --command "make models"

No PyTorch: model cards are read from the ONNX metadata (``onnx``), calibrations as
plain JSON.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path
from typing import Any

from coglance.errors import PerceptionError
from coglance.perception.model_card import ONNX_METADATA_KEY, ModelCard
from coglance.perception.weights import ALLOCATION_LEVELS, DETECTION_LEVELS, default_paths

__all__ = ["build_manifest", "main"]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _card(onnx_path: Path) -> ModelCard:
    import onnx

    model = onnx.load(str(onnx_path), load_external_data=False)
    meta = {p.key: p.value for p in model.metadata_props}
    if ONNX_METADATA_KEY not in meta:
        raise PerceptionError(f"{onnx_path}: no '{ONNX_METADATA_KEY}' model card in its metadata")
    return ModelCard.from_json(meta[ONNX_METADATA_KEY])


def _eval_summary(report: dict[str, Any]) -> dict[str, Any]:
    keep = (
        "split",
        "images",
        "conf_threshold",
        "precision",
        "recall",
        "f1",
        "allocation_accuracy",
        "accuracy",
        "joint_f1",
        "n_true",
        "n_predictions",
        "per_class",
        "by_view",
        "by_size",
        "visibility",
        "data",
    )
    return {k: report[k] for k in keep if k in report}


def _calibration_summary(path: Path) -> dict[str, Any]:
    d = json.loads(path.read_text())
    s1, s2 = d["stage1"], d["stage2"]
    return {
        "class_names": d["class_names"],
        "n": d["data"]["n"],
        "n_no_class": d["data"].get("n_no_class", 0),
        "alpha": s1["alpha"],
        "delta": s1["delta"],
        "epsilon": s2["epsilon"],
        "lambda_hat": s1["lambda_hat"],
        "empirical_risk": s1["empirical_risk"],
        "risk_upper_bound": s1["risk_upper_bound"],
        "n_retained": s1["n_retained"],
        "n_abstained": s1["n_abstained"],
        "q_hat": s2["q_hat"],
    }


def build_manifest(
    root: Path,
    *,
    evals: dict[str, Path] | None = None,
    commands: list[str] | None = None,
) -> dict[str, Any]:
    """The manifest of the files under ``root`` (which must all exist)."""
    paths = default_paths(root=root, check=False)
    files = {}
    for name, p in paths.files().items():
        if name == "manifest" or not p.is_file():
            continue
        files[name] = {
            "path": str(p.relative_to(root)),
            "bytes": p.stat().st_size,
            "sha256": _sha256(p),
        }
    models = {}
    for key, p in (("occlusion", paths.occlusion_onnx), ("detector", paths.detector_onnx)):
        if p.is_file():
            card = _card(p)
            models[key] = {
                "task": card.task.value,
                "class_names": list(card.class_names),
                "input_hw": list(card.input_hw),
                "stride": card.stride,
                "conf_threshold": card.conf_threshold,
                "architecture": dict(card.architecture),
                "trained_on": card.trained_on,
            }
    cal = {}
    for key, p, levels in (
        ("allocation", paths.allocation_calibration, ALLOCATION_LEVELS),
        ("detection", paths.detection_calibration, DETECTION_LEVELS),
    ):
        if p.is_file():
            cal[key] = {**_calibration_summary(p), "levels": levels}
    return {
        "format": "coglance-perception-weights",
        "version": 1,
        "files": files,
        "models": models,
        "calibration": cal,
        "evaluation": {
            k: _eval_summary(json.loads(Path(v).read_text())) for k, v in (evals or {}).items()
        },
        "commands": list(commands or []),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="write models.json for the shipped weights")
    ap.add_argument("--root", type=Path, required=True)
    ap.add_argument("--eval", action="append", default=[], metavar="NAME=REPORT.json")
    ap.add_argument("--command", action="append", default=[], help="a command that made them")
    args = ap.parse_args(argv)
    evals = {}
    for item in args.eval:
        name, _, path = item.partition("=")
        evals[name] = Path(path)
    doc = build_manifest(args.root, evals=evals, commands=args.command)
    out = args.root / "models.json"
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
