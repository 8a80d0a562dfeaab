"""The shipped models and calibrations: what runs when a mission names no model files.

Trained by ``make models`` (datasets from ``coglance sim dataset``, ``coglance train``,
``coglance export``, ``coglance eval``, ``coglance calibrate``; docs/perception.md gives
the commands and the figures they produced). Files, all in this folder:

``occlusion.onnx``, ``detector.onnx``
    The onboard models (model card with class names and operating threshold in the
    ONNX metadata; :class:`~perception.runtime.OcclusionSegmenter` /
    :class:`~perception.runtime.PersonDetector` load them).
``occlusion.pt``, ``detector.pt``
    The PyTorch checkpoints they were exported from (weights + card, no optimiser).
``calibration/allocation.json``, ``calibration/detection.json``
    ``uq`` calibration artifacts for the platform allocation (classes ground, either,
    both; α = 0.15, δ = 0.1, ε = 0.15) and the person detector (its class names;
    α = 0.20, δ = 0.1, ε = 0.20); ``calibration/<name>/report.md`` and ``risk.png``.
``eval/*.json``
    ``coglance eval --json`` reports of both models on the held-out test scenes.
``models.json``
    Manifest: file sizes and SHA-256, class names, thresholds, the commands that made
    them.

Nothing here imports PyTorch or ``uq``: the controller loads the calibrations itself
(``uq.load(paths.allocation_calibration, class_names=...)``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from coglance.errors import PerceptionError

if TYPE_CHECKING:
    from coglance.perception.runtime import OcclusionSegmenter, PersonDetector

__all__ = [
    "ALLOCATION_LEVELS",
    "DETECTION_LEVELS",
    "WEIGHTS_DIR",
    "DefaultModels",
    "default_detector",
    "default_paths",
    "default_segmenter",
    "manifest",
]

WEIGHTS_DIR = Path(__file__).resolve().parent

#: The calibration levels the shipped artifacts were made with (α, δ, ε).
ALLOCATION_LEVELS = {"alpha": 0.15, "delta": 0.1, "epsilon": 0.15}
DETECTION_LEVELS = {"alpha": 0.20, "delta": 0.1, "epsilon": 0.20}


@dataclass(frozen=True, kw_only=True)
class DefaultModels:
    """Paths of the shipped files (see the module docstring)."""

    occlusion_onnx: Path
    detector_onnx: Path
    occlusion_checkpoint: Path
    detector_checkpoint: Path
    allocation_calibration: Path
    detection_calibration: Path
    allocation_report: Path
    detection_report: Path
    manifest: Path

    def files(self) -> dict[str, Path]:
        return {k: v for k, v in self.__dict__.items() if isinstance(v, Path)}


def default_paths(*, check: bool = True, root: Path | None = None) -> DefaultModels:
    """Where the shipped models and calibrations are.

    Parameters
    ----------
    check
        Raise if any file is missing (e.g. a checkout without the weights).
    root
        Another folder laid out the same way (``make models WEIGHTS=…`` writes one).

    Raises
    ------
    PerceptionError
        ``check`` and a file is missing; the message names it and how to make it.
    """
    d = WEIGHTS_DIR if root is None else Path(root)
    paths = DefaultModels(
        occlusion_onnx=d / "occlusion.onnx",
        detector_onnx=d / "detector.onnx",
        occlusion_checkpoint=d / "occlusion.pt",
        detector_checkpoint=d / "detector.pt",
        allocation_calibration=d / "calibration" / "allocation.json",
        detection_calibration=d / "calibration" / "detection.json",
        allocation_report=d / "calibration" / "allocation" / "report.md",
        detection_report=d / "calibration" / "detection" / "report.md",
        manifest=d / "models.json",
    )
    if check:
        missing = [str(p) for p in paths.files().values() if not p.is_file()]
        if missing:
            raise PerceptionError(
                f"shipped perception files missing: {', '.join(missing)}; run 'make models' "
                "to train, export and calibrate them"
            )
    return paths


def manifest(root: Path | None = None) -> dict[str, Any]:
    """The parsed ``models.json`` (sizes, hashes, class names, commands, figures)."""
    path = default_paths(check=False, root=root).manifest
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise PerceptionError(f"{path}: cannot read the model manifest: {exc}") from exc
    if not isinstance(doc, dict):
        raise PerceptionError(f"{path}: the model manifest must be a JSON object")
    return doc


def default_segmenter(*, threads: int = 2, **kwargs: Any) -> OcclusionSegmenter:
    """The shipped occlusion model, ready for :meth:`OcclusionSegmenter.predict`."""
    from coglance.perception.runtime import OcclusionSegmenter

    return OcclusionSegmenter(default_paths().occlusion_onnx, threads=threads, **kwargs)


def default_detector(*, threads: int = 2, **kwargs: Any) -> PersonDetector:
    """The shipped person detector, ready for :meth:`PersonDetector.predict`."""
    from coglance.perception.runtime import PersonDetector

    return PersonDetector(default_paths().detector_onnx, threads=threads, **kwargs)
