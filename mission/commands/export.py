"""``coglance export``: a trained checkpoint → ONNX for the onboard runtime, checked."""

from __future__ import annotations

import argparse
from pathlib import Path

from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "export",
        help="export a checkpoint to ONNX and check it against PyTorch",
        description=(
            "Write an ONNX model (opset 17, model card in its metadata) from a .pt checkpoint "
            "and run PyTorch and onnxruntime on the same inputs: every output must agree "
            "within --tolerance (relative to 1 + |value|), else nothing is written."
        ),
    )
    p.add_argument("--model", type=Path, required=True, metavar="M", help="checkpoint (best.pt)")
    p.add_argument("--onnx", type=Path, required=True, metavar="OUT")
    p.add_argument("--tolerance", type=float, default=1e-3)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from coglance.perception.export import export_onnx

    rep = export_onnx(args.model, args.onnx, tolerance=args.tolerance)
    data = {
        "onnx": str(rep.path),
        "size_bytes": rep.size_bytes,
        "max_abs_diff": rep.max_abs_diff,
        "tolerance": rep.tolerance,
        "inputs_checked": rep.inputs_checked,
    }
    diffs = ", ".join(f"{k} {v:.1e}" for k, v in rep.max_abs_diff.items())
    text = (
        f"wrote {rep.path} ({rep.size_bytes / 1024:.0f} KiB); ONNX = torch within "
        f"{rep.tolerance:g} (max |Δ|: {diffs})"
    )
    emit(args, data, text)
    return 0
