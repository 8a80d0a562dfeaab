"""Occlusions seen across frames, fused into one track per occluded area.

Each frame's occlusion predictions are georeferenced to ENU footprints by perception;
here they become :class:`OcclusionObservation` and are matched to existing
:class:`OcclusionTrack` by footprint overlap. A track's *decisive* observation is the
one taken from the closest camera (oblique views stretch a footprint away from the
camera; the nearest view distorts least) — chosen by geometry, never by confidence, so
picking it does not bias the certification towards confident frames. Its decision
(certified label, or abstention with a prediction set) is the track's.

Once a track has been handed to the planner it is *locked*: later observations are
recorded but do not change the footprint or decision the robots are acting on.
New tracks found while executing need ``confirmations`` observations from different
frames before they count, so one odd view does not send a robot anywhere.

Pure: no I/O, no clock (times are passed in).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from shapely.geometry import MultiPolygon, Polygon

from coglance.fleet.geo import Geofence
from coglance.labels import PlatformLabel
from coglance.mission.decisions import Decision

__all__ = ["FusionParams", "OcclusionMap", "OcclusionObservation", "OcclusionTrack"]


@dataclass(frozen=True, kw_only=True)
class OcclusionObservation:
    """One georeferenced occlusion prediction.

    Parameters
    ----------
    footprint
        ENU footprint polygon.
    probs
        Softmax over ``ground, either, both`` (``coglance.labels.PLATFORM_LABELS``).
    decision
        What the certifier made of ``probs``.
    camera_en
        Where the camera was, ENU (decides which observation is decisive).
    frame_id
        The frame it came from.
    robot_id
        Which robot's camera.
    time_s
        Mission time of the frame.
    """

    footprint: Polygon
    probs: tuple[float, ...]
    decision: Decision
    camera_en: tuple[float, float]
    frame_id: str
    robot_id: str
    time_s: float

    @property
    def view_distance_m(self) -> float:
        c = self.footprint.centroid
        return math.hypot(c.x - self.camera_en[0], c.y - self.camera_en[1])


@dataclass(kw_only=True)
class OcclusionTrack:
    """One occluded area and everything seen of it."""

    occlusion_id: str
    decisive: OcclusionObservation
    observations: list[OcclusionObservation] = field(default_factory=list)
    locked: bool = False
    first_seen_s: float = 0.0

    @property
    def footprint(self) -> Polygon:
        return self.decisive.footprint

    @property
    def centroid_en(self) -> tuple[float, float]:
        c = self.footprint.centroid
        return (float(c.x), float(c.y))

    @property
    def decision(self) -> Decision:
        return self.decisive.decision

    @property
    def label(self) -> PlatformLabel | None:
        """The certified (or raw/exact) label the planner routes by; ``None``: abstained."""
        d = self.decision
        return None if d.label is None else PlatformLabel(d.label)

    @property
    def prediction_set(self) -> frozenset[PlatformLabel]:
        return frozenset(PlatformLabel(x) for x in self.decision.prediction_set)

    @property
    def frames(self) -> int:
        return len({o.frame_id for o in self.observations})


@dataclass(frozen=True, kw_only=True)
class FusionParams:
    """Matching and sanity limits.

    Parameters
    ----------
    match_iou
        Footprints with at least this IoU are the same occlusion …
    match_cover
        … or when this share of the smaller one lies inside the larger …
    match_centroid_m
        … or when their centroids are this close (oblique views of one object give
        footprints that differ a lot in shape but not in where they are).
    new_clearance_m
        While executing, a footprint that comes this close to a track already handed
        to the planner is taken for another view of it, never a new occlusion.
    min_area_m2, max_area_m2
        Footprints outside this range are not occlusions a robot can resolve (a speck,
        or a mask that reached the horizon).
    max_view_distance_m
        Observations farther from the camera are too distorted to use.
    confirmations
        Distinct frames a track found while executing needs before it counts.
    """

    match_iou: float = 0.15
    match_cover: float = 0.3
    match_centroid_m: float = 3.0
    new_clearance_m: float = 1.5
    min_area_m2: float = 1.0
    max_area_m2: float = 600.0
    max_view_distance_m: float = 40.0
    confirmations: int = 2


def _polygon(g: Polygon | MultiPolygon) -> Polygon:
    if isinstance(g, MultiPolygon):
        return max(g.geoms, key=lambda p: p.area)
    return g


class OcclusionMap:
    """The controller's fused view of the occlusions in the site.

    Parameters
    ----------
    fence
        Tracks whose centroid lies outside are discarded (no robot may go there).
    params
        Matching and sanity limits.
    """

    def __init__(self, fence: Geofence, params: FusionParams | None = None) -> None:
        self.fence = fence
        self.params = params or FusionParams()
        self.tracks: dict[str, OcclusionTrack] = {}
        self.rejected: list[tuple[str, str]] = []  # (frame_id, reason)
        self._next = 1

    def usable(self, obs: OcclusionObservation) -> str | None:
        """Why an observation is not usable, or ``None`` when it is."""
        p = self.params
        area = obs.footprint.area
        if not obs.footprint.is_valid or area < p.min_area_m2:
            return f"footprint {area:.1f} m² below {p.min_area_m2} m²"
        if area > p.max_area_m2:
            return f"footprint {area:.0f} m² above {p.max_area_m2} m²"
        if obs.view_distance_m > p.max_view_distance_m:
            return f"seen {obs.view_distance_m:.0f} m away (limit {p.max_view_distance_m} m)"
        c = obs.footprint.centroid
        if not self.fence.contains((c.x, c.y)):
            return "centroid outside the geofence"
        return None

    def _match(self, fp: Polygon) -> OcclusionTrack | None:
        best: tuple[float, OcclusionTrack] | None = None
        for t in self.tracks.values():
            other = t.footprint
            if (
                not fp.intersects(other)
                and fp.centroid.distance(other.centroid) > self.params.match_centroid_m
            ):
                continue
            inter = fp.intersection(other).area
            union = fp.union(other).area
            iou = inter / union if union > 0 else 0.0
            cover = inter / min(fp.area, other.area) if min(fp.area, other.area) > 0 else 0.0
            dc = fp.centroid.distance(other.centroid)
            if (
                iou >= self.params.match_iou
                or cover >= self.params.match_cover
                or dc <= self.params.match_centroid_m
            ):
                score = max(iou, cover)
                if best is None or score > best[0]:
                    best = (score, t)
        return None if best is None else best[1]

    def add(
        self, observations: Iterable[OcclusionObservation], *, executing: bool = False
    ) -> tuple[list[str], list[str]]:
        """Fuse a frame's observations (``executing``: after the first plan).

        Returns
        -------
        tuple
            ``(new_track_ids, updated_track_ids)``.
        """
        new: list[str] = []
        updated: list[str] = []
        for obs in observations:
            obs = OcclusionObservation(
                footprint=_polygon(obs.footprint),
                probs=obs.probs,
                decision=obs.decision,
                camera_en=obs.camera_en,
                frame_id=obs.frame_id,
                robot_id=obs.robot_id,
                time_s=obs.time_s,
            )
            why = self.usable(obs)
            if why is not None:
                self.rejected.append((obs.frame_id, why))
                continue
            track = self._match(obs.footprint)
            if track is None and executing:
                near = self._near_locked(obs.footprint)
                if near is not None:
                    near.observations.append(obs)
                    continue
            if track is None:
                oid = f"o{self._next}"
                self._next += 1
                self.tracks[oid] = OcclusionTrack(
                    occlusion_id=oid, decisive=obs, observations=[obs], first_seen_s=obs.time_s
                )
                new.append(oid)
                continue
            track.observations.append(obs)
            if not track.locked and obs.view_distance_m < track.decisive.view_distance_m:
                track.decisive = obs
            if track.occlusion_id not in updated and track.occlusion_id not in new:
                updated.append(track.occlusion_id)
        return new, updated

    def _near_locked(self, fp: Polygon) -> OcclusionTrack | None:
        grown = fp.buffer(self.params.new_clearance_m)
        for t in self.tracks.values():
            if t.locked and grown.intersects(t.footprint):
                return t
        return None

    def ready(self, *, require_confirmation: bool) -> list[OcclusionTrack]:
        """Tracks not yet handed to the planner that may be now."""
        need = self.params.confirmations if require_confirmation else 1
        return [t for t in self.tracks.values() if not t.locked and t.frames >= need]

    def lock(self, occlusion_ids: Iterable[str]) -> None:
        for oid in occlusion_ids:
            self.tracks[oid].locked = True

    def locked(self) -> list[OcclusionTrack]:
        return [t for t in self.tracks.values() if t.locked]

    def label_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for t in self.locked():
            key = t.label.value if t.label is not None else "abstained"
            out[key] = out.get(key, 0) + 1
        return out


def mean_probs(track: OcclusionTrack) -> np.ndarray:
    """Average softmax over all observations (reported, not used to decide)."""
    return np.mean(np.array([o.probs for o in track.observations], dtype=float), axis=0)
