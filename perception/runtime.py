"""Onboard inference with onnxruntime: frames in, occlusions and detections out.

No PyTorch at run time: pre-processing (letterbox), decoding and georeferencing are
numpy/OpenCV/shapely. Two model kinds load from an ``.onnx`` path:

* ours (exported by ``coglance export``; the model card is in the ONNX metadata),
* Ultralytics YOLO-seg / YOLO detect exports (:mod:`perception.yolo_backend`).

:class:`OcclusionSegmenter` and :class:`PersonDetector` are what the mission controller
calls, once per frame::

    seg = OcclusionSegmenter("models/occlusion.onnx", threads=2)
    occlusions = seg.predict(frame)      # list[OcclusionPrediction], footprints in ENU

When the frame carries a pose and intrinsics, each occlusion gets its ENU footprint and
each detection its ENU ground point; a prediction that lies above the horizon keeps
``None`` there.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np

from coglance.errors import CoGlanceError, PerceptionError
from coglance.labels import PLATFORM_LABELS
from coglance.perception.data.samples import Task
from coglance.perception.decode import (
    RawPredictions,
    decode_centrenet,
    to_detections,
    to_occlusions,
)
from coglance.perception.georef import COVER_HEIGHT_M, Camera, locate_detection, locate_occlusion
from coglance.perception.letterbox import letterbox, to_input_tensor
from coglance.perception.model_card import ONNX_METADATA_KEY, ModelCard
from coglance.perception.types import Detection, Frame, OcclusionPrediction
from coglance.perception.yolo_backend import UltralyticsBackend, is_ultralytics

__all__ = [
    "Backend",
    "CentreNetBackend",
    "OcclusionSegmenter",
    "PersonDetector",
    "make_session",
    "open_backend",
]

log = logging.getLogger(__name__)


class Backend(Protocol):
    """Anything that turns a BGR frame into :class:`RawPredictions`."""

    task: Task
    class_names: tuple[str, ...]

    @property
    def input_hw(self) -> tuple[int, int]:
        """Network input ``(height, width)`` in pixels."""
        ...

    def infer(
        self, image_bgr: np.ndarray, *, threshold: float, max_det: int = 100
    ) -> RawPredictions: ...


def make_session(path: Path, *, threads: int = 2, spin: bool = False) -> Any:
    """An onnxruntime CPU session with ``threads`` intra-op threads (one inter-op).

    ``spin`` lets idle worker threads busy-wait for the next operator: slightly faster on
    a machine with cores to spare, but much slower when other processes compete for the
    cores (measured 2.3× slower with 2 threads on a busy 2-core machine), so off by default.
    """
    import onnxruntime as ort

    if threads < 1:
        raise PerceptionError(f"threads must be ≥ 1, got {threads}")
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    so.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
    try:
        return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except FileNotFoundError as exc:
        raise PerceptionError(f"{path}: no such model file") from exc
    except Exception as exc:  # onnxruntime raises its own exception types
        if not Path(path).is_file():
            raise PerceptionError(f"{path}: no such model file") from exc
        raise PerceptionError(f"{path}: onnxruntime cannot load it: {exc}") from exc


class CentreNetBackend:
    """Our own exported networks (:mod:`perception.models.centernet`)."""

    def __init__(self, session: Any, card: ModelCard) -> None:
        self.session = session
        self.card = card
        self.task = card.task
        self.class_names = card.class_names
        self._input = session.get_inputs()[0].name
        self._outputs = [o.name for o in session.get_outputs()]

    @property
    def input_hw(self) -> tuple[int, int]:
        return self.card.input_hw

    def infer(
        self, image_bgr: np.ndarray, *, threshold: float, max_det: int = 100
    ) -> RawPredictions:
        h, w = self.card.input_hw
        img, lb = letterbox(image_bgr, w, h, self.card.pad_value)
        outs = self.session.run(self._outputs, {self._input: to_input_tensor(img)})
        return decode_centrenet(
            dict(zip(self._outputs, outs, strict=True)),
            letterbox=lb,
            stride=self.card.stride,
            proto_stride=self.card.proto_stride,
            threshold=threshold,
            max_det=max_det,
        )


def open_backend(
    path: Path,
    *,
    threads: int = 2,
    spin: bool = False,
    task: Task | None = None,
    class_map: Mapping[str, str | None] | None = None,
) -> tuple[Backend, float]:
    """Load an ONNX model of either kind; returns the backend and its default threshold.

    Parameters
    ----------
    task
        If given, the model must be for this task.
    class_map
        For Ultralytics models: model class → our class (see :mod:`perception.yolo_backend`).
    """
    sess = make_session(path, threads=threads, spin=spin)
    meta = dict(sess.get_modelmeta().custom_metadata_map)
    backend: Backend
    if ONNX_METADATA_KEY in meta:
        card = ModelCard.from_json(meta[ONNX_METADATA_KEY])
        if class_map:
            raise PerceptionError(f"{path}: a class map applies only to Ultralytics models")
        backend, default = CentreNetBackend(sess, card), card.conf_threshold
    elif is_ultralytics(meta, sess.get_outputs()):
        target = None
        if (task or _guess_task(sess)) is Task.OCCLUSION:
            target = [lab.value for lab in PLATFORM_LABELS]
        backend, default = UltralyticsBackend(sess, target_names=target, class_map=class_map), 0.25
    else:
        raise PerceptionError(
            f"{path}: neither a Co-GLANCE model (no '{ONNX_METADATA_KEY}' metadata) nor an "
            "Ultralytics YOLO export (outputs (1, 4+nc[+nm], N) [+ prototypes])"
        )
    if task is not None and backend.task is not task:
        raise PerceptionError(f"{path}: is a {backend.task.value} model, not a {task.value} model")
    return backend, default


def _guess_task(sess: Any) -> Task:
    return Task.OCCLUSION if len(sess.get_outputs()) >= 2 else Task.DETECTOR


class _Runner:
    task: Task

    def __init__(
        self,
        model: Path | Backend,
        *,
        threads: int = 2,
        spin: bool = False,
        conf_threshold: float | None = None,
        max_det: int = 50,
        class_map: Mapping[str, str | None] | None = None,
    ) -> None:
        if isinstance(model, str | Path):
            self.backend, default = open_backend(
                Path(model), threads=threads, spin=spin, task=self.task, class_map=class_map
            )
        else:
            self.backend, default = model, 0.3
        self.conf_threshold = default if conf_threshold is None else float(conf_threshold)
        if not 0.0 <= self.conf_threshold <= 1.0:
            raise PerceptionError(f"conf_threshold must be in [0, 1], got {conf_threshold}")
        self.max_det = max_det

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.backend.class_names

    def predict_raw(self, image_bgr: np.ndarray) -> RawPredictions:
        return self.backend.infer(image_bgr, threshold=self.conf_threshold, max_det=self.max_det)


class OcclusionSegmenter(_Runner):
    """Occlusion instances with platform-label softmax, on board.

    Parameters
    ----------
    model
        ``.onnx`` path (ours or Ultralytics YOLO-seg) or a ready backend.
    threads
        onnxruntime intra-op threads.
    spin
        Let onnxruntime's threads busy-wait (see :func:`make_session`).
    conf_threshold
        Minimum confidence; default: the model card's (chosen on validation data), or
        0.25 for Ultralytics models.
    max_det
        At most this many occlusions per frame.
    class_map
        Ultralytics models only: model class → ``ground``/``either``/``both`` (or None).
    cover_height_m
        Where an overhead cover's mask is cast (:func:`perception.georef.occlusion_footprint`);
        0 casts every mask onto the ground.
    """

    task = Task.OCCLUSION

    def __init__(
        self, model: Path | Backend, *, cover_height_m: float = COVER_HEIGHT_M, **kw: Any
    ) -> None:
        super().__init__(model, **kw)
        if not cover_height_m >= 0.0:
            raise PerceptionError(f"cover_height_m must be >= 0 metres, got {cover_height_m}")
        self.cover_height_m = float(cover_height_m)

    def predict(self, frame: Frame, *, ground_up_m: float = 0.0) -> list[OcclusionPrediction]:
        """Occlusions in ``frame``; footprints filled when the frame has a camera."""
        preds = to_occlusions(self.predict_raw(frame.image_bgr))
        return _georeferenced(
            preds,
            frame,
            lambda p, cam: locate_occlusion(
                p, cam, ground_up_m=ground_up_m, cover_height_m=self.cover_height_m
            ),
        )


class PersonDetector(_Runner):
    """People and person-sized distractors with a class softmax, on board.

    Parameters are those of :class:`OcclusionSegmenter`; ``class_map`` maps an
    Ultralytics model's classes to ours (e.g. ``{"person": "person", "backpack": "bag"}``).
    """

    task = Task.DETECTOR

    def predict(self, frame: Frame, *, ground_up_m: float = 0.0) -> list[Detection]:
        """Detections in ``frame``; ground points filled when the frame has a camera."""
        dets = to_detections(self.predict_raw(frame.image_bgr), self.class_names)
        return _georeferenced(
            dets,
            frame,
            lambda d, cam: locate_detection(d, cam, ground_up_m=ground_up_m),
        )


_P = TypeVar("_P")


def _georeferenced(items: list[_P], frame: Frame, locate: Callable[[_P, Camera], _P]) -> list[_P]:
    """Each item located on the ground when the frame has a camera; an item whose pixels
    lie above the horizon stays as it is (its ENU field ``None``)."""
    if frame.pose is None or frame.intrinsics is None:
        return items
    cam = Camera.of(frame)
    out = []
    for item in items:
        try:
            out.append(locate(item, cam))
        except CoGlanceError as exc:
            log.debug("not georeferenced: %s", exc)
            out.append(item)
    return out
