"""What a trained model is and how to feed it: stored in checkpoints and ONNX metadata.

The card travels with the weights (``.pt`` checkpoint entry ``card``, ONNX metadata key
``coglance``) so the runtime needs nothing but the file: which task, which classes in
which order, the input size, the output strides and the operating threshold chosen on
validation data. No torch here: the onboard runtime reads cards too.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from coglance.errors import PerceptionError
from coglance.labels import PLATFORM_LABELS
from coglance.perception.data.samples import Task

__all__ = ["CARD_FORMAT", "ONNX_METADATA_KEY", "ModelCard"]

CARD_FORMAT = "coglance-centernet"
ONNX_METADATA_KEY = "coglance"


@dataclass(frozen=True, kw_only=True)
class ModelCard:
    """Description of one of our models.

    Parameters
    ----------
    task
        Occlusion segmentation or person detection.
    class_names
        Output classes in index order (occlusion: ``ground, either, both``).
    input_hw
        Network input ``(height, width)`` in pixels, multiples of 32.
    stride
        Output stride of the centre/class/box maps.
    proto_stride
        Output stride of the mask prototypes (occlusion only).
    conf_threshold
        Default confidence threshold (chosen on validation data to maximise F1).
    pad_value
        Grey level of letterbox padding.
    architecture
        Constructor arguments of the network (widths, depths …), for rebuilding it.
    """

    task: Task
    class_names: tuple[str, ...]
    input_hw: tuple[int, int]
    stride: int = 8
    proto_stride: int = 4
    conf_threshold: float = 0.3
    pad_value: int = 114
    architecture: Mapping[str, Any] = field(default_factory=dict)
    trained_on: str | None = None
    format: str = CARD_FORMAT
    version: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "class_names", tuple(str(n) for n in self.class_names))
        object.__setattr__(self, "input_hw", (int(self.input_hw[0]), int(self.input_hw[1])))
        h, w = self.input_hw
        if h <= 0 or w <= 0 or h % 32 or w % 32:
            raise PerceptionError(f"model input size must be positive multiples of 32, got {w}x{h}")
        if not self.class_names or len(set(self.class_names)) != len(self.class_names):
            raise PerceptionError(f"model class names must be distinct, got {self.class_names}")
        if self.task is Task.OCCLUSION and self.class_names != tuple(
            lab.value for lab in PLATFORM_LABELS
        ):
            raise PerceptionError(
                f"an occlusion model's classes must be {[lab.value for lab in PLATFORM_LABELS]}, "
                f"got {list(self.class_names)}"
            )
        if not 0.0 <= self.conf_threshold <= 1.0:
            raise PerceptionError(f"conf_threshold must be in [0, 1], got {self.conf_threshold}")

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["task"] = self.task.value
        d["class_names"] = list(self.class_names)
        d["input_hw"] = list(self.input_hw)
        d["architecture"] = dict(self.architecture)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ModelCard:
        try:
            if d.get("format") != CARD_FORMAT:
                raise PerceptionError(f"not a {CARD_FORMAT} model card (format={d.get('format')})")
            fields = dict(d)
            fields["task"] = Task(fields["task"])
            return cls(**fields)
        except (KeyError, TypeError, ValueError) as exc:
            raise PerceptionError(f"model card is malformed: {exc}") from exc

    @classmethod
    def from_json(cls, text: str) -> ModelCard:
        try:
            return cls.from_dict(json.loads(text))
        except ValueError as exc:
            raise PerceptionError(f"model card is not JSON: {exc}") from exc
