"""``coglance train occlusion|detector``: train the onboard occlusion model or person detector."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

__all__ = ["passive_openmp", "register"]


def _imgsz(text: str) -> tuple[int, int]:
    try:
        if "x" in text.lower():
            w, h = (int(v) for v in text.lower().split("x"))
        else:
            w = h = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT or one number, got {text!r}"
        ) from None
    return (w, h)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "train",
        help="train the occlusion model or the person detector",
        description=(
            "Train a model from a labelled dataset (YOLO data.yaml or COCO instances; see "
            "docs/perception.md) with augmentation, validation every epoch, best/last checkpoints, "
            "metrics.csv and curves.png in RUN_DIR. Interrupt with Ctrl-C and continue "
            "with --resume. The same --seed gives the same weights on CPU (same --threads)."
        ),
    )
    p.add_argument("task", choices=["occlusion", "detector"])
    p.add_argument("--data", type=Path, help="dataset folder or file (not needed with --resume)")
    p.add_argument("--out", type=Path, required=True, metavar="RUN_DIR")
    p.add_argument("--epochs", type=int, default=None, help="number of epochs (default 12)")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument(
        "--imgsz", type=_imgsz, default=(320, 240), help="frame size WxH (default 320x240)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:1 …")
    p.add_argument(
        "--arch",
        default="nano",
        choices=["nano", "nano-s4", "small", "tiny"],
        help="network size (default nano; nano-s4: heads at stride 4, for small objects)",
    )
    p.add_argument("--lr", type=float, default=1e-2)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--no-augment", action="store_true", help="train without augmentation")
    p.add_argument(
        "--bf16",
        action="store_true",
        help="bfloat16 autocast for the forward pass (faster on CPUs with AMX/AVX-512 BF16)",
    )
    p.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def passive_openmp() -> None:
    """Make idle OpenMP threads sleep instead of spin (set before torch loads).

    With spinning threads, PyTorch on a 2-core machine that other processes also use
    ran 5-7x slower with 2 threads than with 1; passive waiting removes that penalty
    and costs nothing measurable on an idle machine. A value the user set wins.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def run(args: argparse.Namespace) -> int:
    passive_openmp()
    from coglance.errors import PerceptionError
    from coglance.perception.data.samples import Task
    from coglance.perception.training.trainer import TrainConfig, train

    task = Task(args.task)
    if args.resume:
        from coglance.perception.training.checkpoint import load_checkpoint

        stored = (
            load_checkpoint(args.out / "last.pt")["config"]
            if (args.out / "last.pt").is_file()
            else None
        )
        if stored is None:
            raise PerceptionError(f"{args.out}: nothing to resume (no last.pt)")
        cfg = TrainConfig.from_dict(
            {
                **stored,
                "out": str(args.out),
                "epochs": args.epochs or stored["epochs"],
                "device": args.device,
                "threads": args.threads or stored.get("threads"),
            }
        )
        if cfg.task is not task:
            raise PerceptionError(
                f"{args.out}: the run trains the {cfg.task.value} model, not {task.value}"
            )
    else:
        if args.data is None:
            raise PerceptionError("--data is required (unless --resume)")
        cfg = TrainConfig(
            task=task,
            data=args.data,
            out=args.out,
            epochs=args.epochs or 12,
            batch=args.batch,
            imgsz=args.imgsz,
            seed=args.seed,
            device=args.device,
            arch=args.arch,
            lr=args.lr,
            augment=not args.no_augment,
            threads=args.threads,
            bf16=args.bf16,
        )
    try:
        result = train(cfg, resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        last = cfg.out / "last.pt"
        if last.is_file():
            print(
                f"interrupted: {last} holds the last finished epoch; continue with "
                f"'coglance train {task.value} --out {cfg.out} --resume'",
                file=sys.stderr,
            )
        raise
    print(
        f"best epoch {result.best_epoch} (val joint F1 {result.best_fitness:.3f}): {result.best}\n"
        f"last: {result.last}\nmetrics: {cfg.out / 'metrics.csv'}, curves: {cfg.out / 'curves.png'}"
    )
    return 0
