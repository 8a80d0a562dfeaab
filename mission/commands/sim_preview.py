"""``coglance sim preview``: a contact sheet of frames with their labels drawn on."""

from __future__ import annotations

import argparse
from pathlib import Path

from coglance.errors import SimulationError
from coglance.mission.commands._output import add_json_flag, emit
from coglance.mission.commands.sim_dataset import add_scene_options, config_from

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "preview",
        help="contact sheet PNG of frames with masks, labels and boxes",
        description=(
            "Render frames the way 'coglance sim dataset' does (same options, same seeds) "
            "and draw their occlusion masks (ground cyan, either yellow, both magenta), "
            "person (red) and distractor (blue) boxes with visible fractions; or, with "
            "--dataset, draw frames of an existing dataset from its label files."
        ),
    )
    add_scene_options(p, frames_default=12)
    p.add_argument(
        "--dataset", type=Path, default=None, metavar="DIR", help="draw from this dataset instead"
    )
    p.add_argument(
        "--dataset-split",
        default="train",
        choices=["train", "val", "test"],
        help="with --dataset: which split (default train)",
    )
    p.add_argument(
        "--out", type=Path, required=True, metavar="PNG", help="where to write the sheet"
    )
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import cv2

    from coglance.sim.preview import dataset_sheet, render_sheet

    if args.frames < 1:
        raise SimulationError(f"--frames must be >= 1, got {args.frames}")
    if args.dataset is not None:
        img = dataset_sheet(args.dataset, count=args.frames, split=args.dataset_split)
    else:
        img = render_sheet(config_from(args), count=args.frames)
    if not cv2.imwrite(str(args.out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise SimulationError(
            f"cannot write {args.out}; check the directory exists and is writable"
        )
    h, w = img.shape[:2]
    emit(args, {"out": str(args.out), "width_px": w, "height_px": h}, f"wrote {args.out} ({w}x{h})")
    return 0
