"""Per-frame ground truth, read off the renderer's instance images.

For every occluder in view: its visible mask (the pixels where it is the nearest
surface), pixel count, box and its ground truth (occlusion flag, platform label, the
rule that gave it). For every person and distractor in view: the visible box and pixel
count, the unoccluded (amodal) box and pixel count from the people-only image, and the
visible fraction ``visible_px / full_px``. Pixel boxes are ``(x0, y0, x1, y1)`` in
continuous pixel coordinates (:mod:`sim.camera`): a box over columns ``c0 … c1`` is
``(c0, …, c1 + 1, …)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from coglance.labels import PlatformLabel
from coglance.sim.appearance import FrameLook
from coglance.sim.camera import Camera
from coglance.sim.scene_render import Rendered, render
from coglance.sim.world import Distractor, Occluder, Person, World

__all__ = ["FrameTruth", "OccluderView", "TargetView", "frame_truth", "observe"]

Box = tuple[float, float, float, float]


def _box(sl: tuple[slice, slice]) -> Box:
    rows, cols = sl
    return (float(cols.start), float(rows.start), float(cols.stop), float(rows.stop))


@dataclass(frozen=True, kw_only=True)
class OccluderView:
    """An occluder as seen in one frame. ``mask`` is ``(h, w)`` bool (not serialised)."""

    occluder_id: str
    instance_id: int
    kind: str
    is_occlusion: bool
    label: PlatformLabel | None
    rule: str
    pixels: int
    box_px: Box
    mask: np.ndarray = field(repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "occluder_id": self.occluder_id,
            "instance_id": self.instance_id,
            "kind": self.kind,
            "is_occlusion": self.is_occlusion,
            "label": None if self.label is None else self.label.value,
            "rule": self.rule,
            "pixels": self.pixels,
            "box_px": list(self.box_px),
        }


@dataclass(frozen=True, kw_only=True)
class TargetView:
    """A person or distractor as seen in one frame.

    ``visible_px`` counts the pixels where it is drawn in the scene, ``full_px`` those
    it covers with nothing in front (inside the image); ``box_px`` bounds the visible
    pixels (``None`` when fully hidden), ``full_box_px`` the unoccluded ones.
    ``ground_uv`` is where its ENU ground point projects, ``distance_m`` the camera's
    distance to that point.
    """

    object_id: str
    instance_id: int
    category: str  # "person" | "distractor"
    kind: str  # posture+clothing for people, the distractor kind otherwise
    visible_px: int
    full_px: int
    box_px: Box | None
    full_box_px: Box
    position_enu: tuple[float, float, float]
    ground_uv: tuple[float, float]
    distance_m: float
    placement: str | None = None
    host_id: str | None = None

    @property
    def visible_fraction(self) -> float:
        return self.visible_px / self.full_px if self.full_px else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "object_id": self.object_id,
            "instance_id": self.instance_id,
            "category": self.category,
            "kind": self.kind,
            "visible_px": self.visible_px,
            "full_px": self.full_px,
            "visible_fraction": round(self.visible_fraction, 4),
            "box_px": None if self.box_px is None else list(self.box_px),
            "full_box_px": list(self.full_box_px),
            "position_enu": [round(v, 3) for v in self.position_enu],
            "ground_uv": [round(v, 2) for v in self.ground_uv],
            "distance_m": round(self.distance_m, 3),
            "placement": self.placement,
            "host_id": self.host_id,
        }


@dataclass(frozen=True, kw_only=True)
class FrameTruth:
    """Everything a frame shows, with the camera that took it."""

    camera: Camera
    occluders: tuple[OccluderView, ...]
    targets: tuple[TargetView, ...]

    @property
    def occlusions(self) -> tuple[OccluderView, ...]:
        return tuple(o for o in self.occluders if o.is_occlusion)

    @property
    def people(self) -> tuple[TargetView, ...]:
        return tuple(t for t in self.targets if t.category == "person")

    def to_json(self) -> dict[str, Any]:
        return {
            "camera": self.camera.to_json(),
            "occluders": [o.to_json() for o in self.occluders],
            "targets": [t.to_json() for t in self.targets],
        }


def frame_truth(world: World, frame: Rendered) -> FrameTruth:
    """Ground truth of a frame rendered from ``world`` (see the module docstring)."""
    inst = frame.instance
    n = world.max_instance_id + 1
    counts = np.bincount(inst.ravel(), minlength=n)
    boxes = ndimage.find_objects(inst, max_label=n - 1)
    occ: list[OccluderView] = []
    for iid in np.nonzero(counts[1:])[0] + 1:
        obj = world.by_instance(int(iid))
        if not isinstance(obj, Occluder):
            continue
        sl = boxes[iid - 1]
        assert sl is not None
        mask = np.zeros(inst.shape, dtype=bool)
        mask[sl] = inst[sl] == iid
        occ.append(
            OccluderView(
                occluder_id=obj.occluder_id,
                instance_id=int(iid),
                kind=obj.kind.value,
                is_occlusion=obj.is_occlusion,
                label=obj.label,
                rule=obj.rule,
                pixels=int(counts[iid]),
                box_px=_box(sl),
                mask=mask,
            )
        )
    targets: list[TargetView] = []
    if frame.amodal is not None:
        full = np.bincount(frame.amodal.ravel(), minlength=n)
        full_boxes = ndimage.find_objects(frame.amodal, max_label=n - 1)
        cam = frame.camera
        for iid in np.nonzero(full[1:])[0] + 1:
            obj = world.by_instance(int(iid))
            if not isinstance(obj, Person | Distractor):
                continue
            fsl = full_boxes[iid - 1]
            assert fsl is not None
            sl = boxes[iid - 1] if counts[iid] else None
            uv, _ = cam.project(obj.position[None, :])
            dist = float(np.linalg.norm(obj.position - cam.pose.position))
            if isinstance(obj, Person):
                oid, cat = obj.person_id, "person"
                kind = f"{obj.posture.value}/{obj.clothing.value}"
                placement, host = obj.placement.value, obj.host_id
            else:
                oid, cat, kind, placement, host = (
                    obj.distractor_id,
                    "distractor",
                    obj.kind.value,
                    None,
                    None,
                )
            targets.append(
                TargetView(
                    object_id=oid,
                    instance_id=int(iid),
                    category=cat,
                    kind=kind,
                    visible_px=int(min(counts[iid], full[iid])),
                    full_px=int(full[iid]),
                    box_px=None if sl is None else _box(sl),
                    full_box_px=_box(fsl),
                    position_enu=(float(obj.east_m), float(obj.north_m), 0.0),
                    ground_uv=(float(uv[0, 0]), float(uv[0, 1])),
                    distance_m=dist,
                    placement=placement,
                    host_id=host,
                )
            )
    return FrameTruth(camera=frame.camera, occluders=tuple(occ), targets=tuple(targets))


def observe(
    world: World, camera: Camera, look: FrameLook | None = None
) -> tuple[Rendered, FrameTruth]:
    """Render ``world`` from ``camera`` (this process's renderer) with its ground truth.

    What the mission controller calls at a robot's telemetry pose: the frame (RGB,
    instance ids) and what it shows (occluders with masks and labels, people and
    distractors with visible fractions).
    """
    frame = render(world, camera, look)
    return frame, frame_truth(world, frame)
