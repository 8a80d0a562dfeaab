"""One way to run any model file on frames, for evaluation and tools.

``.pt`` checkpoints run through PyTorch (:mod:`perception.training.torch_predict`,
imported only then); ``.onnx`` files — ours or Ultralytics — through onnxruntime
(:mod:`perception.runtime`). Both use the same letterbox and decoding, so an exported
model scores like its checkpoint.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coglance.errors import PerceptionError
from coglance.perception.data.samples import Task
from coglance.perception.decode import RawPredictions

__all__ = ["LoadedModel", "load_model", "parse_class_map"]


@dataclass(frozen=True, kw_only=True, eq=False)
class LoadedModel:
    """A model ready to predict: its task, classes and default threshold."""

    path: Path
    task: Task
    class_names: tuple[str, ...]
    conf_threshold: float
    kind: str  # "checkpoint" | "onnx" | "ultralytics"
    _run: Any

    def predict_raw(
        self, image_bgr: np.ndarray, *, threshold: float, max_det: int = 100
    ) -> RawPredictions:
        return self._run(image_bgr, threshold, max_det)


def parse_class_map(text: str | None) -> dict[str, str | None] | None:
    """``"tree=ground,bush=both,sign="`` → mapping (empty target = drop that class)."""
    if not text:
        return None
    out: dict[str, str | None] = {}
    for item in text.split(","):
        if "=" not in item:
            raise PerceptionError(f"class map item {item!r} must look like 'model_class=our_class'")
        k, v = (s.strip() for s in item.split("=", 1))
        out[k] = v or None
    return out


def load_model(
    path: Path,
    *,
    threads: int = 2,
    device: str = "cpu",
    class_map: Mapping[str, str | None] | None = None,
) -> LoadedModel:
    """Open a ``.pt`` checkpoint or an ``.onnx`` model."""
    path = Path(path)
    if path.suffix == ".pt":
        from coglance.perception.training.checkpoint import load_network
        from coglance.perception.training.torch_predict import TorchPredictor

        net, card = load_network(path)
        pred = TorchPredictor(net.to(device), card, device=device)
        return LoadedModel(
            path=path,
            task=card.task,
            class_names=card.class_names,
            conf_threshold=card.conf_threshold,
            kind="checkpoint",
            _run=lambda im, t, m: pred.predict_raw([im], threshold=t, max_det=m)[0],
        )
    if path.suffix == ".onnx":
        from coglance.perception.runtime import CentreNetBackend, open_backend

        backend, default = open_backend(path, threads=threads, class_map=class_map)
        return LoadedModel(
            path=path,
            task=backend.task,
            class_names=backend.class_names,
            conf_threshold=default,
            kind="onnx" if isinstance(backend, CentreNetBackend) else "ultralytics",
            _run=lambda im, t, m: backend.infer(im, threshold=t, max_det=m),
        )
    raise PerceptionError(f"{path}: a model is a .pt checkpoint or an .onnx file")
