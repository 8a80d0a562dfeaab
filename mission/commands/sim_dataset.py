"""``coglance sim dataset``: render a labelled training dataset from simulated scenes."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from coglance.errors import SimulationError
from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["parse_size", "register"]


def parse_size(text: str) -> tuple[int, int]:
    """``"320x240"`` → ``(320, 240)``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT such as 320x240, got {text!r}"
        ) from None
    return w, h


def _split(text: str) -> tuple[float, float, float]:
    try:
        a, b, c = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected three shares such as 0.8,0.1,0.1, got {text!r}"
        ) from None
    return a, b, c


def add_scene_options(p: argparse.ArgumentParser, *, frames_default: int | None) -> None:
    """Options shared with ``coglance sim preview``."""
    p.add_argument(
        "--scenario",
        choices=["construction", "brush", "mixed"],
        default="mixed",
        help="scenario of every scene, or mixed (alternating; default)",
    )
    p.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    if frames_default is None:
        p.add_argument("--frames", type=int, required=True, help="number of frames")
    else:
        p.add_argument(
            "--frames",
            type=int,
            default=frames_default,
            help=f"number of frames (default {frames_default})",
        )
    p.add_argument(
        "--size",
        type=parse_size,
        default=(320, 240),
        metavar="WxH",
        help="image size (default 320x240)",
    )
    p.add_argument(
        "--frames-per-scene", type=int, default=16, help="frames rendered per scene (default 16)"
    )
    p.add_argument(
        "--ground-fraction",
        type=float,
        default=0.0,
        help="share of frames from the ground robot's camera (default 0: all aerial)",
    )


def config_from(args: argparse.Namespace) -> Any:
    from coglance.mission.spec import Scenario
    from coglance.sim.dataset import SCENE_PEOPLE_PER_HA, DatasetConfig

    return DatasetConfig(
        scenario=None if args.scenario == "mixed" else Scenario(args.scenario),
        frames=args.frames,
        seed=args.seed,
        width_px=args.size[0],
        height_px=args.size[1],
        frames_per_scene=args.frames_per_scene,
        ground_fraction=args.ground_fraction,
        split=getattr(args, "split", (0.8, 0.1, 0.1)),
        people_per_ha=getattr(args, "people_per_ha", None) or SCENE_PEOPLE_PER_HA,
    )


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "dataset",
        help="render a labelled dataset (YOLO-seg, COCO, YOLO detection, metadata)",
        description=(
            "Generate seeded simulated scenes and render them from drone viewpoints (10 m "
            "up, camera ~45 deg down; optionally from the ground robot's camera). Writes "
            "images/, labels/ (YOLO segmentation of occlusions: ground/either/both), "
            "annotations/ (COCO instances), labels_detect/ (YOLO boxes: person/distractor), "
            "meta/ (per-frame pose, intrinsics, ENU ground truth), scenes/, dataset.yaml, "
            "detect.yaml and summary.json. Splits are by scene. The same seed gives "
            "byte-identical files whatever the number of workers."
        ),
    )
    add_scene_options(p, frames_default=None)
    p.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="output directory (new or empty)"
    )
    p.add_argument(
        "--split",
        type=_split,
        default=(0.8, 0.1, 0.1),
        metavar="TRAIN,VAL,TEST",
        help="scene shares of the splits (default 0.8,0.1,0.1)",
    )
    p.add_argument(
        "--people-per-ha",
        type=float,
        default=None,
        help="people per hectare in each scene (default 30; distractors keep their density)",
    )
    p.add_argument(
        "--workers", type=int, default=None, help="render processes (default: one per CPU core)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from coglance.sim.dataset import generate_dataset

    if args.workers is not None and args.workers < 1:
        raise SimulationError(f"--workers must be >= 1, got {args.workers}")
    cfg = config_from(args)
    t0 = time.perf_counter()
    summary = generate_dataset(cfg, args.out, workers=args.workers, progress=not args.no_progress)
    elapsed = time.perf_counter() - t0
    data = {
        "out": str(args.out),
        "elapsed_s": round(elapsed, 2),
        "frames_per_s": round(cfg.frames / elapsed, 2),
        **summary,
    }
    splits = summary["splits"]
    mix = summary["label_mix_frames"]
    lines = [
        f"wrote {cfg.frames} frames to {args.out} in {elapsed:.1f} s "
        f"({cfg.frames / elapsed:.1f} frames/s)",
        *(
            f"  {s:5s} {v['scenes']:4d} scenes {v['frames']:6d} frames  "
            + " ".join(f"{k}={n}" for k, n in v["instances"].items())
            + f"  boxes={v['boxes']}"
            for s, v in splits.items()
        ),
        "  label mix (masks) " + " ".join(f"{k} {100 * v:.1f} %" for k, v in mix.items()),
    ]
    emit(args, data, "\n".join(lines))
    return 0
