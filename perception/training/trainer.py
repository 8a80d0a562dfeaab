"""Training the occlusion model or the person detector from a labelled dataset.

``train(config)`` reads the ``train`` and ``val`` splits (:func:`perception.data.open_dataset`),
and for each epoch: shuffles, augments (:mod:`perception.training.augment`), builds
targets, steps AdamW (linear warm-up, cosine decay), then validates on ``val`` (loss and
the :mod:`perception.evaluation` metrics at the best confidence threshold). The run
folder gets:

* ``last.pt`` — weights, optimizer state, history: resume from here (``resume=True``);
* ``best.pt`` — weights of the epoch with the best validation *joint F1* (a match needs
  the mask/box at IoU ≥ 0.5 and the right label); its model card carries the
  confidence threshold that achieved it;
* ``metrics.csv`` (one row per epoch), ``curves.png``, ``config.json``.

Determinism: every random choice of epoch ``e`` comes from
``numpy.random.default_rng([seed, e])`` and the initial weights from
``torch.manual_seed(seed)``, so on CPU (same thread count) the same seed gives the same
weights bit for bit — and an interrupted run resumed from ``last.pt`` ends exactly where
the uninterrupted run would have.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from coglance.errors import PerceptionError
from coglance.perception.data.discover import open_dataset
from coglance.perception.data.samples import LabelledSet, Sample, Task
from coglance.perception.decode import decode_centrenet
from coglance.perception.evaluation import DetectionEvaluator, OcclusionEvaluator, make_evaluator
from coglance.perception.letterbox import Letterbox
from coglance.perception.model_card import ModelCard
from coglance.perception.models.centernet import Architecture, CentreNet, build_model
from coglance.perception.models.losses import LossWeights, collate_targets, compute_loss
from coglance.perception.models.targets import build_targets
from coglance.perception.training.augment import AugmentConfig, prepare_sample
from coglance.perception.training.checkpoint import load_checkpoint, save_checkpoint
from coglance.perception.training.curves import plot_curves

__all__ = [
    "ARCHITECTURES",
    "TrainConfig",
    "TrainResult",
    "input_size_for",
    "train",
]

log = logging.getLogger(__name__)

#: Named network sizes. ``nano`` is the onboard default; ``tiny`` is for smoke tests.
ARCHITECTURES: dict[str, Architecture] = {
    "nano": Architecture(),
    "small": Architecture(widths=(16, 32, 64, 128, 160), depths=(1, 2, 3, 2), neck=80, head=80),
    "tiny": Architecture(
        widths=(8, 16, 24, 32, 48), depths=(1, 1, 1, 1), neck=24, head=24, protos=8
    ),
    # nano with its heads at stride 4: for small objects (the person detector).
    "nano-s4": Architecture(head_stride=4),
}

_FINAL_LR_FRACTION = 0.05
_GRAD_CLIP = 10.0
_VAL_FLOOR = 0.05  # decode validation predictions down to this confidence


def input_size_for(width_px: int, height_px: int) -> tuple[int, int]:
    """Network input ``(H, W)``: the frame size rounded up to multiples of 32."""
    return (int(math.ceil(height_px / 32) * 32), int(math.ceil(width_px / 32) * 32))


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Everything that defines a training run (saved as ``config.json``).

    Parameters
    ----------
    task
        Which model.
    data
        Dataset path (see :mod:`perception.data.discover`).
    out
        Run folder.
    epochs, batch
        Schedule length and batch size.
    imgsz
        ``(width, height)`` of the frames the model is for; the network input is this
        rounded up to multiples of 32 (320×240 → 320×256), frames are letterboxed.
    seed
        Seeds initial weights, shuffling and augmentation.
    device
        ``"cpu"``, ``"cuda"`` …; determinism is guaranteed on CPU only.
    arch
        A key of :data:`ARCHITECTURES`.
    lr, weight_decay, warmup_epochs
        AdamW settings and linear warm-up length.
    augment
        Off for debugging or tiny smoke runs.
    threads
        torch CPU threads (``None``: torch's default).
    bf16
        Run the forward pass under bfloat16 autocast (weights, optimiser and losses stay
        float32; validation runs in float32). On CPUs with AMX/AVX-512 BF16 this made the
        stride-4 detector's training step 2–4× faster here; deterministic like float32.
    """

    task: Task
    data: Path
    out: Path
    epochs: int = 12
    batch: int = 16
    imgsz: tuple[int, int] = (320, 240)
    seed: int = 0
    device: str = "cpu"
    arch: str = "nano"
    lr: float = 1e-2
    weight_decay: float = 1e-4
    warmup_epochs: float = 1.0
    augment: bool = True
    threads: int | None = None
    bf16: bool = False

    def __post_init__(self) -> None:
        if self.arch not in ARCHITECTURES:
            raise PerceptionError(
                f"unknown arch {self.arch!r}; choose one of {list(ARCHITECTURES)}"
            )
        if self.epochs < 1 or self.batch < 1:
            raise PerceptionError(f"epochs and batch must be ≥ 1, got {self.epochs}, {self.batch}")
        if min(self.imgsz) < 32:
            raise PerceptionError(f"imgsz must be at least 32x32, got {self.imgsz}")

    @property
    def input_hw(self) -> tuple[int, int]:
        return input_size_for(*self.imgsz)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.update(
            task=self.task.value, data=str(self.data), out=str(self.out), imgsz=list(self.imgsz)
        )
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrainConfig:
        f = dict(d)
        f.update(
            task=Task(f["task"]), data=Path(f["data"]), out=Path(f["out"]), imgsz=tuple(f["imgsz"])
        )
        return cls(**f)


@dataclass(frozen=True, kw_only=True)
class TrainResult:
    best: Path
    last: Path
    best_epoch: int
    best_fitness: float
    history: list[dict[str, Any]] = field(default_factory=list)


def _lr_at(cfg: TrainConfig, step: int, steps_per_epoch: int) -> float:
    total = cfg.epochs * steps_per_epoch
    warm = max(1, int(cfg.warmup_epochs * steps_per_epoch))
    if step < warm:
        return cfg.lr * (step + 1) / warm
    prog = (step - warm) / max(1, total - warm)
    return cfg.lr * (
        _FINAL_LR_FRACTION + (1 - _FINAL_LR_FRACTION) * 0.5 * (1 + math.cos(math.pi * prog))
    )


def _param_groups(net: torch.nn.Module, wd: float) -> list[dict[str, Any]]:
    decay: list[torch.nn.Parameter] = []
    no_decay: list[torch.nn.Parameter] = []
    for p in net.parameters():
        (decay if p.ndim > 1 else no_decay).append(p)  # no decay on biases and norms
    return [{"params": decay, "weight_decay": wd}, {"params": no_decay, "weight_decay": 0.0}]


class _SampleCache:
    """Decoded training samples kept in memory (up to a byte budget), masks bit-packed.

    Decoding a noisy 320×240 PNG and rasterising its polygons cost more than the
    augmentation; every epoch needs the same decoded pixels, so they are kept. Metadata
    is not loaded for training (nothing in the loss or the fitness needs it).
    """

    def __init__(self, with_masks: bool, budget_bytes: int) -> None:
        self.with_masks = with_masks
        self.budget = budget_bytes
        self.used = 0
        self._items: dict[tuple[int, int], tuple[Any, ...]] = {}

    def get(self, data: LabelledSet, i: int) -> Sample:
        key = (id(data), i)
        hit = self._items.get(key)
        if hit is not None:
            img, ids, boxes, packed, name = hit
            masks = None
            if packed is not None:
                h, w = img.shape[:2]
                masks = np.unpackbits(packed, axis=-1, count=w).astype(bool).reshape(-1, h, w)
            return Sample(image_bgr=img, class_ids=ids, boxes_px=boxes, masks=masks, name=name)
        s = data.images[i].load(with_masks=self.with_masks, with_meta=False)
        packed = None if s.masks is None else np.packbits(s.masks, axis=-1)
        size = s.image_bgr.nbytes + (0 if packed is None else packed.nbytes)
        if self.used + size <= self.budget:
            self._items[key] = (s.image_bgr, s.class_ids, s.boxes_px, packed, s.name)
            self.used += size
        return s


#: Memory for decoded training and validation samples (~0.3 MB per 320×240 frame).
_CACHE_BUDGET_BYTES = 3 * 2**30


class _Batcher:
    """Loads, augments and collates batches for one network input size."""

    def __init__(self, cfg: TrainConfig, card: ModelCard) -> None:
        self.cfg = cfg
        self.card = card
        self.h, self.w = card.input_hw
        self.with_masks = card.task is Task.OCCLUSION
        rot = 5.0 if self.with_masks else 0.0  # boxes of rotated objects grow; keep them tight
        self.aug = AugmentConfig(rotate_deg=rot) if cfg.augment else None
        self.cache = _SampleCache(self.with_masks, _CACHE_BUDGET_BYTES)

    def make(self, data: LabelledSet, idx, rng: np.random.Generator | None):
        samples, prepared, targets = [], [], []
        for i in idx:
            s = self.cache.get(data, int(i))
            p = prepare_sample(
                s,
                in_w=self.w,
                in_h=self.h,
                rng=rng,
                cfg=self.aug if rng is not None else None,
                pad_value=self.card.pad_value,
            )
            samples.append(s)
            prepared.append(p)
            targets.append(
                build_targets(
                    input_hw=(self.h, self.w),
                    class_ids=p.class_ids,
                    boxes=p.boxes,
                    masks=p.masks,
                    stride=self.card.stride,
                    proto_stride=self.card.proto_stride,
                )
            )
        imgs = np.stack([p.image[:, :, ::-1] for p in prepared]).astype(np.float32) / 255.0
        x = torch.from_numpy(imgs).permute(0, 3, 1, 2)
        return samples, x, collate_targets(targets)


def _check_classes(train_set: LabelledSet, val_set: LabelledSet) -> None:
    if train_set.class_names != val_set.class_names:
        raise PerceptionError(
            f"train and val splits name different classes: {list(train_set.class_names)} vs "
            f"{list(val_set.class_names)}"
        )
    if len(train_set) == 0 or len(val_set) == 0:
        raise PerceptionError(
            f"the dataset needs images in both train and val (found {len(train_set)} and "
            f"{len(val_set)})"
        )


def _validate(
    net: CentreNet, card: ModelCard, data: LabelledSet, batcher: _Batcher, device: torch.device
) -> tuple[dict[str, float], OcclusionEvaluator | DetectionEvaluator]:
    net.eval()
    ev = make_evaluator(card.task, card.class_names)
    sums: dict[str, float] = {}
    n = 0
    bs = batcher.cfg.batch
    with torch.no_grad():
        for start in range(0, len(data), bs):
            idx = range(start, min(start + bs, len(data)))
            samples, x, tgt = batcher.make(data, idx, None)
            out = net(x.to(device).contiguous(memory_format=torch.channels_last))
            out = {k: v.float().cpu() for k, v in out.items()}
            _, parts = compute_loss(
                out, tgt, stride=card.stride, proto_stride=card.proto_stride, weights=LossWeights()
            )
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v * len(idx)
            n += len(idx)
            arrays = {
                "heat": torch.sigmoid(out["heat_logit"]).numpy(),
                "cls": torch.softmax(out["cls_logit"], 1).numpy(),
                "box": out["box"].numpy(),
            }
            if "coef" in out:
                arrays["coef"] = out["coef"].numpy()
                arrays["protos"] = out["protos"].numpy()
            for j, s in enumerate(samples):
                sh, sw = s.image_bgr.shape[:2]
                lb = Letterbox.fit(sw, sh, batcher.w, batcher.h)
                raw = decode_centrenet(
                    {k: v[j : j + 1] for k, v in arrays.items()},
                    letterbox=lb,
                    stride=card.stride,
                    proto_stride=card.proto_stride,
                    threshold=_VAL_FLOOR,
                )
                ev.add_sample(raw, s)
    w = LossWeights()
    losses = {k: v / max(n, 1) for k, v in sums.items()}
    losses["loss"] = sum(getattr(w, k) * v for k, v in losses.items())
    return losses, ev


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if v is None else v) for k, v in r.items()})
    tmp.replace(path)


def _resume_state(cfg: TrainConfig) -> tuple[TrainConfig, dict[str, Any]]:
    last = cfg.out / "last.pt"
    if not last.is_file():
        raise PerceptionError(f"{cfg.out}: nothing to resume (no last.pt)")
    ck = load_checkpoint(last)
    stored = TrainConfig.from_dict(ck["config"])
    if stored.task is not cfg.task:
        raise PerceptionError(
            f"{cfg.out}: the run trains the {stored.task.value} model, not {cfg.task.value}"
        )
    if cfg.epochs != stored.epochs:
        log.info(
            "resuming with %d epochs instead of %d (schedule stretched)", cfg.epochs, stored.epochs
        )
    return replace(
        stored, epochs=cfg.epochs, out=cfg.out, device=cfg.device, threads=cfg.threads
    ), ck


def train(
    cfg: TrainConfig,
    *,
    resume: bool = False,
    progress: bool = True,
    on_epoch_end: Callable[[dict[str, Any]], None] | None = None,
) -> TrainResult:
    """Train (or resume) a model; see the module docstring for what is written.

    Parameters
    ----------
    cfg
        The run. With ``resume``, only ``out``, ``task``, ``epochs``, ``device`` and
        ``threads`` are taken from it; the rest comes from the run's ``last.pt``.
    resume
        Continue the run in ``cfg.out`` from its ``last.pt``.
    progress
        Show a tqdm bar (loss, epoch, ETA for the whole run).
    on_epoch_end
        Called with each epoch's metrics row after its checkpoints are written.

    Raises
    ------
    PerceptionError
        Bad dataset, an existing run without ``resume``, a run that cannot be resumed.
    """
    ck: dict[str, Any] | None = None
    if resume:
        cfg, ck = _resume_state(cfg)
    elif (cfg.out / "last.pt").exists():
        raise PerceptionError(
            f"{cfg.out}: already holds a training run (last.pt); pass --resume to continue "
            "it or choose another --out"
        )
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = torch.device(cfg.device)
    train_set = open_dataset(cfg.data, cfg.task, "train")
    val_set = open_dataset(cfg.data, cfg.task, "val")
    _check_classes(train_set, val_set)
    card = ModelCard(
        task=cfg.task,
        class_names=train_set.class_names,
        input_hw=cfg.input_hw,
        architecture=ARCHITECTURES[cfg.arch].to_dict(),
        stride=ARCHITECTURES[cfg.arch].head_stride,
        trained_on=str(cfg.data),
    )
    torch.manual_seed(cfg.seed)
    net = build_model(cfg.task, card.class_names, ARCHITECTURES[cfg.arch])
    net = net.to(device).to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    opt = torch.optim.AdamW(_param_groups(net, cfg.weight_decay), lr=cfg.lr)
    history: list[dict[str, Any]] = []
    start_epoch, best_fitness, best_epoch = 0, -1.0, 0
    if ck is not None:
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        start_epoch = int(ck["epoch"])
        history = list(ck["history"])
        best_fitness = float(ck["best_fitness"])
        best_epoch = int(ck["best_epoch"])
        if start_epoch >= cfg.epochs:
            raise PerceptionError(
                f"{cfg.out}: the run already finished {start_epoch} epochs; pass a larger "
                "--epochs to train further"
            )
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")
    batcher = _Batcher(cfg, card)
    steps = math.ceil(len(train_set) / cfg.batch)
    bar = tqdm(
        total=cfg.epochs * steps,
        initial=start_epoch * steps,
        disable=not progress,
        unit="batch",
        dynamic_ncols=True,
        desc=f"train {cfg.task.value}",
    )
    log.info(
        "training %s on %d images (val %d), %d epochs from epoch %d, input %dx%d, %s",
        cfg.task.value,
        len(train_set),
        len(val_set),
        cfg.epochs,
        start_epoch + 1,
        card.input_hw[1],
        card.input_hw[0],
        cfg.device,
    )
    try:
        for epoch in range(start_epoch, cfg.epochs):
            t0 = time.perf_counter()
            rng = np.random.default_rng([cfg.seed, epoch])
            order = rng.permutation(len(train_set))
            net.train()
            sums: dict[str, float] = {}
            seen = 0
            for it in range(steps):
                idx = order[it * cfg.batch : (it + 1) * cfg.batch]
                lr = _lr_at(cfg, epoch * steps + it, steps)
                for g in opt.param_groups:
                    g["lr"] = lr
                _, x, tgt = batcher.make(train_set, idx, rng)
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
                    out = net(x.to(device).contiguous(memory_format=torch.channels_last))
                if device.type != "cpu":
                    out = {k: v.cpu() for k, v in out.items()}
                loss, parts = compute_loss(
                    out, tgt, stride=card.stride, proto_stride=card.proto_stride
                )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), _GRAD_CLIP)
                opt.step()
                for k, v in parts.items():
                    sums[k] = sums.get(k, 0.0) + v * len(idx)
                sums["loss"] = sums.get("loss", 0.0) + float(loss.detach()) * len(idx)
                seen += len(idx)
                bar.update(1)
                bar.set_postfix(
                    epoch=f"{epoch + 1}/{cfg.epochs}", loss=f"{sums['loss'] / seen:.3f}"
                )
            train_time = time.perf_counter() - t0
            val_losses, ev = _validate(net, card, val_set, batcher, device)
            conf, fitness = ev.best_threshold("joint_f1")
            rep = ev.report(conf)
            row: dict[str, Any] = {"epoch": epoch + 1, "lr": round(lr, 8)}
            row.update({f"train_{k}": round(v / seen, 6) for k, v in sorted(sums.items())})
            row.update({f"val_{k}": round(v, 6) for k, v in sorted(val_losses.items())})
            row["val_precision"] = rep["precision"]
            row["val_recall"] = rep["recall"]
            row["val_f1"] = rep["f1"]
            key = "allocation_accuracy" if cfg.task is Task.OCCLUSION else "accuracy"
            row[f"val_{key}"] = rep[key]
            row["val_joint_f1"] = rep["joint_f1"]
            row["val_conf"] = conf
            row["train_time_s"] = round(train_time, 2)
            row["val_time_s"] = round(time.perf_counter() - t0 - train_time, 2)
            history.append(row)
            epoch_card = replace(card, conf_threshold=conf)
            if fitness > best_fitness:
                best_fitness, best_epoch = fitness, epoch + 1
                save_checkpoint(
                    cfg.out / "best.pt",
                    {
                        "card": epoch_card.to_dict(),
                        "model": net.state_dict(),
                        "epoch": epoch + 1,
                        "config": cfg.to_dict(),
                        "metrics": row,
                    },
                )
            save_checkpoint(
                cfg.out / "last.pt",
                {
                    "card": epoch_card.to_dict(),
                    "model": net.state_dict(),
                    "optimizer": opt.state_dict(),
                    "epoch": epoch + 1,
                    "history": history,
                    "best_fitness": best_fitness,
                    "best_epoch": best_epoch,
                    "config": cfg.to_dict(),
                },
            )
            _write_csv(cfg.out / "metrics.csv", history)
            bar.write(
                f"epoch {epoch + 1}/{cfg.epochs}: train loss {row['train_loss']:.3f}, val loss "
                f"{row['val_loss']:.3f}, P {_fmt(rep['precision'])} R {_fmt(rep['recall'])} "
                f"F1 {_fmt(rep['f1'])} {key.replace('_', ' ')} {_fmt(rep[key])} @ conf {conf:.3f}"
                + (" (best)" if best_epoch == epoch + 1 else "")
            )
            if on_epoch_end is not None:
                on_epoch_end(row)
    finally:
        bar.close()
        if history:  # also after an interruption: the curve of what was done
            plot_curves(history, cfg.out / "curves.png", title=f"{cfg.task.value}: {cfg.out.name}")
    return TrainResult(
        best=cfg.out / "best.pt",
        last=cfg.out / "last.pt",
        best_epoch=best_epoch,
        best_fitness=best_fitness,
        history=history,
    )


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.3f}"
