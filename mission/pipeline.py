"""Frame → georeferenced, decided observations (the PERCEIVE step for one frame).

A :class:`Pipeline` runs an occlusion source and a person detector on a frame (both
georeference through the frame's pose and intrinsics), asks the certifiers for a
decision on every output, and returns the observations the occlusion map and the
sighting ledger take. Which sources and certifiers it holds decides which system runs:
the onboard models with the two-stage scheme (this system), the same models with raw
argmax labels ("no UQ"), or ground-truth masks and labels ("Expert").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

from shapely.geometry import MultiPolygon, Polygon

from coglance.mission.decisions import Certifier
from coglance.mission.occlusion_map import OcclusionObservation
from coglance.mission.sightings import SightingObservation
from coglance.perception.types import Detection, Frame, OcclusionPrediction, View

__all__ = ["DetectionSource", "FrameResult", "OcclusionSource", "Pipeline"]


class OcclusionSource(Protocol):
    """Occlusion instances with ENU footprints (``perception.runtime.OcclusionSegmenter``)."""

    def predict(self, frame: Frame) -> list[OcclusionPrediction]: ...


class DetectionSource(Protocol):
    """Person/distractor detections with ENU ground points (``PersonDetector``)."""

    def predict(self, frame: Frame) -> list[Detection]: ...


@dataclass(frozen=True, kw_only=True)
class FrameResult:
    """What one frame yielded, with its timings (milliseconds of wall time)."""

    frame_id: str
    robot_id: str
    view: str
    occlusions: tuple[OcclusionObservation, ...]
    sightings: tuple[SightingObservation, ...]
    occlusion_ms: float
    detection_ms: float
    raw_occlusions: int
    raw_detections: int
    camera_en: tuple[float, float]

    @property
    def perception_ms(self) -> float:
        return self.occlusion_ms + self.detection_ms


@dataclass(kw_only=True)
class Pipeline:
    """Models + certifiers for one system.

    Parameters
    ----------
    occlusions
        Occlusion source, or ``None`` to skip occlusions.
    detections
        Person detector, or ``None``.
    allocation, detection
        Certifiers for the platform label and the detector's classes.
    occlusions_from_ground
        Also run the (aerial-trained) occlusion source on ground frames.
    box_edge_error_px
        How many pixels a detection box's bottom edge is taken to be off. Times the
        detection's metres per pixel it is the sighting's ``position_error_m``, which the
        sighting ledger gates on. 2 px: on the held-out detector split the measured ground
        error of person detections is about 1–2 px of that sensitivity (median), more where
        feet are hidden (docs/mission.md, "Where a sighting is").
    """

    occlusions: OcclusionSource | None
    detections: DetectionSource | None
    allocation: Certifier
    detection: Certifier
    occlusions_from_ground: bool = False
    box_edge_error_px: float = 2.0
    frames: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if not self.box_edge_error_px >= 0.0:
            raise ValueError(f"box_edge_error_px must be >= 0 pixels, got {self.box_edge_error_px}")

    def process(self, frame: Frame, *, robot_id: str, time_s: float) -> FrameResult:
        if frame.pose is None or frame.intrinsics is None:
            raise ValueError(f"frame {frame.frame_id} has no pose/intrinsics to georeference")
        self.frames += 1
        fid = frame.frame_id or f"frame{self.frames}"
        cam_en = (float(frame.pose.east_m), float(frame.pose.north_m))
        view = frame.view.value if frame.view is not None else View.AERIAL.value
        occ: list[OcclusionObservation] = []
        raw_occ = raw_det = 0
        t0 = time.perf_counter()
        if self.occlusions is not None and (view == "aerial" or self.occlusions_from_ground):
            preds = self.occlusions.predict(frame)
            raw_occ = len(preds)
            for p in preds:
                fp = p.footprint_enu
                if fp is None or fp.is_empty:
                    continue
                if isinstance(fp, MultiPolygon):
                    fp = max(fp.geoms, key=lambda g: g.area)
                assert isinstance(fp, Polygon)
                probs = tuple(float(x) for x in p.probs)
                occ.append(
                    OcclusionObservation(
                        footprint=fp,
                        probs=probs,
                        decision=self.allocation.decide(probs, p.confidence),
                        camera_en=cam_en,
                        frame_id=fid,
                        robot_id=robot_id,
                        time_s=time_s,
                    )
                )
        t1 = time.perf_counter()
        sights: list[SightingObservation] = []
        if self.detections is not None:
            dets = self.detections.predict(frame)
            raw_det = len(dets)
            for d in dets:
                if d.ground_point_enu is None:
                    continue
                mpp = 0.0 if d.ground_m_per_px is None else d.ground_m_per_px
                sights.append(
                    SightingObservation(
                        point_en=(float(d.ground_point_enu[0]), float(d.ground_point_enu[1])),
                        decision=self.detection.decide(d.probs, d.confidence),
                        robot_id=robot_id,
                        view=view,
                        frame_id=fid,
                        time_s=time_s,
                        camera_en=cam_en,
                        position_error_m=mpp * self.box_edge_error_px,
                    )
                )
        t2 = time.perf_counter()
        return FrameResult(
            frame_id=fid,
            robot_id=robot_id,
            view=view,
            occlusions=tuple(occ),
            sightings=tuple(sights),
            occlusion_ms=(t1 - t0) * 1e3,
            detection_ms=(t2 - t1) * 1e3,
            raw_occlusions=raw_occ,
            raw_detections=raw_det,
            camera_en=cam_en,
        )
