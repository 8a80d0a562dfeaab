"""Bring-your-own YOLO: run ONNX models exported by Ultralytics with onnxruntime.

A user's own YOLO-seg (for occlusions — e.g. the paper's distilled YOLO-seg-nano) or
YOLO detect model (for people) drops in by path. Supported output layouts (Ultralytics
``model.export(format="onnx")`` with default NMS-free raw heads):

* segment: ``output0`` ``(1, 4 + nc + nm, N)`` — per candidate ``cx, cy, w, h`` in input
  pixels, ``nc`` class scores (sigmoid, already applied), ``nm`` mask coefficients —
  and ``output1`` ``(1, nm, H/4, W/4)`` mask prototypes;
* detect: ``output0`` ``(1, 4 + nc, N)``.

Pre-processing is Ultralytics': letterbox (centred, grey 114), RGB, ``/255``. Decoding is
numpy/OpenCV: score = max class score, class-agnostic greedy NMS, masks =
``sigmoid(coef · protos)`` cropped to the box and resampled into the frame.

Class mapping: each model class name maps to one of *our* class names (or is
dropped). A candidate's score for one of our classes is the max over the model classes
mapped to it; its probabilities are those scores renormalised to sum to 1 (Ultralytics
heads score each class independently, so this is the closest thing to a softmax they
have), its confidence the largest mapped score. Class names come from the model's
metadata (``names``), which Ultralytics writes as a Python dict literal.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coglance.errors import PerceptionError
from coglance.perception.data.samples import Task
from coglance.perception.decode import RawPredictions, box_iou, nms
from coglance.perception.letterbox import letterbox, to_input_tensor

__all__ = ["UltralyticsBackend", "UltralyticsInfo", "is_ultralytics", "read_ultralytics_info"]

_PAD = 114


@dataclass(frozen=True, kw_only=True)
class UltralyticsInfo:
    """What the ONNX file says about itself."""

    task: Task
    names: tuple[str, ...]
    input_hw: tuple[int, int]
    num_masks: int


def _parse_names(text: str | None, nc: int | None) -> tuple[str, ...]:
    if not text:
        return tuple(f"class{i}" for i in range(nc or 0))
    try:
        value = ast.literal_eval(text)  # a literal only: no code is evaluated
    except (ValueError, SyntaxError) as exc:
        raise PerceptionError(
            f"Ultralytics metadata 'names' is not a literal: {text[:80]!r}"
        ) from exc
    if isinstance(value, dict):
        names = tuple(str(value[k]) for k in sorted(value, key=int))
    elif isinstance(value, list | tuple):
        names = tuple(str(v) for v in value)
    else:
        raise PerceptionError(
            f"Ultralytics metadata 'names' must be a dict or list, got {text[:80]!r}"
        )
    if nc is not None and len(names) != nc:
        raise PerceptionError(f"metadata names {len(names)} classes but the head has {nc}")
    return names


def is_ultralytics(meta: Mapping[str, str], outputs: Sequence[Any]) -> bool:
    """Whether a session looks like an Ultralytics export (metadata or output layout)."""
    if "names" in meta and ("stride" in meta or "task" in meta):
        return True
    shapes = [tuple(o.shape) for o in outputs]
    return (
        len(shapes) in (1, 2) and len(shapes[0]) == 3 and (len(shapes) == 1 or len(shapes[1]) == 4)
    )


def read_ultralytics_info(
    meta: Mapping[str, str], inputs: Sequence[Any], outputs: Sequence[Any]
) -> UltralyticsInfo:
    """Task, class names, input size and mask count from an Ultralytics ONNX session."""
    shape_in = inputs[0].shape
    try:
        in_h, in_w = int(shape_in[2]), int(shape_in[3])
    except (TypeError, ValueError, IndexError) as exc:
        raise PerceptionError(
            f"the model's input shape {shape_in} is not fixed; export it with a fixed imgsz"
        ) from exc
    o0 = outputs[0].shape
    if len(o0) != 3 or not isinstance(o0[1], int):
        raise PerceptionError(
            f"output0 has shape {o0}; expected (1, 4+nc[+nm], N) (raw head, no built-in NMS)"
        )
    if len(outputs) >= 2:
        o1 = outputs[1].shape
        if len(o1) != 4 or not isinstance(o1[1], int):
            raise PerceptionError(f"output1 has shape {o1}; expected prototypes (1, nm, H/4, W/4)")
        nm = int(o1[1])
        task = Task.OCCLUSION
    else:
        nm = 0
        task = Task.DETECTOR
    nc = int(o0[1]) - 4 - nm
    declared_names = _parse_names(meta.get("names"), None) if meta.get("names") else None
    if o0[2] == 6 + nm and (declared_names is None or len(declared_names) != nc):
        raise PerceptionError(
            f"output0 has shape {o0}: the end-to-end layout (1, N, 6) with NMS inside the "
            "model; export the raw head instead (Ultralytics: nms=False, end2end=False), "
            "expected (1, 4+nc[+nm], N)"
        )
    if nc < 1:
        raise PerceptionError(
            f"output0 has {o0[1]} rows: too few for 4 box rows, classes and {nm} masks"
        )
    declared = meta.get("task")
    if declared in ("segment", "detect") and (declared == "segment") != (task is Task.OCCLUSION):
        raise PerceptionError(f"metadata says task={declared} but the outputs say otherwise")
    return UltralyticsInfo(
        task=task, names=_parse_names(meta.get("names"), nc), input_hw=(in_h, in_w), num_masks=nm
    )


def _resolve_map(
    model_names: Sequence[str],
    target: Sequence[str] | None,
    class_map: Mapping[str, str | None] | None,
) -> tuple[tuple[str, ...], np.ndarray]:
    """Our class names and, per model class, the index of ours it maps to (-1 = dropped)."""
    if class_map is None:
        if target is None:
            return tuple(model_names), np.arange(len(model_names))
        lower = {t.lower(): i for i, t in enumerate(target)}
        idx = np.array([lower.get(n.lower(), -1) for n in model_names])
        missing = [t for t in target if t.lower() not in {n.lower() for n in model_names}]
        if missing:
            raise PerceptionError(
                f"the model's classes {list(model_names)} do not include {missing}; give a class "
                "map (model class → ours) such as 'tree=ground,wall=either'"
            )
        return tuple(target), idx
    unknown = [k for k in class_map if k not in model_names]
    if unknown:
        raise PerceptionError(
            f"class map names {unknown}, which the model does not have {list(model_names)}"
        )
    if target is None:
        ours: list[str] = []
        for v in class_map.values():
            if v is not None and v not in ours:
                ours.append(v)
        target = ours
    bad = [v for v in class_map.values() if v is not None and v not in target]
    if bad:
        raise PerceptionError(f"class map targets {bad} are not among {list(target)}")
    idx = np.array([target.index(class_map[n]) if class_map.get(n) else -1 for n in model_names])
    if (idx < 0).all():
        raise PerceptionError("the class map drops every model class")
    return tuple(target), idx


class UltralyticsBackend:
    """Decode an Ultralytics YOLO(-seg) ONNX session into :class:`RawPredictions`.

    Parameters
    ----------
    session
        An ``onnxruntime.InferenceSession``.
    target_names
        Our class names in order (occlusion: the platform labels); ``None`` keeps the
        model's (or the class map's targets).
    class_map
        Model class name → our class name, or ``None`` to drop it. Default: by name.
    nms_iou
        IoU above which a lower-scored candidate is suppressed (Ultralytics' default 0.7).
    """

    def __init__(
        self,
        session: Any,
        *,
        target_names: Sequence[str] | None = None,
        class_map: Mapping[str, str | None] | None = None,
        nms_iou: float = 0.7,
    ) -> None:
        self.session = session
        meta = dict(session.get_modelmeta().custom_metadata_map)
        self.info = read_ultralytics_info(meta, session.get_inputs(), session.get_outputs())
        self.class_names, self._map = _resolve_map(self.info.names, target_names, class_map)
        self.task = self.info.task
        self.nms_iou = nms_iou
        self._input = session.get_inputs()[0].name
        self._outputs = [o.name for o in session.get_outputs()]

    @property
    def input_hw(self) -> tuple[int, int]:
        return self.info.input_hw

    def infer(
        self, image_bgr: np.ndarray, *, threshold: float, max_det: int = 100
    ) -> RawPredictions:
        """Run and decode one frame; boxes and masks in frame pixels."""
        h, w = self.info.input_hw
        img, lb = letterbox(image_bgr, w, h, _PAD)
        outs = self.session.run(self._outputs, {self._input: to_input_tensor(img)})
        pred = np.asarray(outs[0])[0].T.astype(np.float64)  # (N, 4 + nc + nm)
        nc = len(self.info.names)
        cls_scores = pred[:, 4 : 4 + nc]
        k = len(self.class_names)
        mapped = np.zeros((len(pred), k))
        for j in range(k):
            cols = np.flatnonzero(self._map == j)
            if len(cols):
                mapped[:, j] = cls_scores[:, cols].max(1)
        conf = mapped.max(1) if k else np.zeros(len(pred))
        keep = np.flatnonzero(conf >= threshold)
        keep = keep[np.argsort(-conf[keep], kind="stable")][: max(max_det * 10, 300)]
        xywh = pred[keep, :4]
        boxes_in = np.column_stack(
            [
                xywh[:, 0] - xywh[:, 2] / 2,
                xywh[:, 1] - xywh[:, 3] / 2,
                xywh[:, 0] + xywh[:, 2] / 2,
                xywh[:, 1] + xywh[:, 3] / 2,
            ]
        )
        sel = nms(box_iou(boxes_in, boxes_in), self.nms_iou)[:max_det]
        keep, boxes_in = keep[sel], boxes_in[sel]
        scores = conf[keep]
        probs = mapped[keep] / np.maximum(mapped[keep].sum(1, keepdims=True), 1e-12)
        boxes = lb.boxes_to_frame(boxes_in)
        if self.task is Task.DETECTOR:
            return RawPredictions(boxes=boxes, scores=scores, probs=probs)
        protos = np.asarray(outs[1])[0]
        nm, ph, pw = protos.shape
        if not len(keep):
            masks0 = np.zeros((0, lb.src_h, lb.src_w), bool)
            return RawPredictions(boxes=boxes, scores=scores, probs=probs, masks=masks0)
        coef = pred[keep, 4 + nc : 4 + nc + nm]
        logits = (coef @ protos.reshape(nm, -1)).reshape(-1, ph, pw)
        stride = h / ph
        masks = np.zeros((len(keep), lb.src_h, lb.src_w), bool)
        ok = np.array(
            [
                lb.proto_to_frame_mask(logits[i], stride, boxes[i], masks[i]) is not None
                for i in range(len(keep))
            ],
            bool,
        ).reshape(-1)
        return RawPredictions(boxes=boxes[ok], scores=scores[ok], probs=probs[ok], masks=masks[ok])
