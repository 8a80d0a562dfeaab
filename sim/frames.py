"""Fresh frames from the simulator for the perception tests and bench (not a dataset).

``held_out_frames`` renders scenes the way ``coglance sim dataset`` does (same scene
sizes, camera poses and appearance sampling) but from seeds no shipped dataset used,
and hands back perception :class:`~perception.types.Frame` s with the simulator's
ground truth. ``perception_camera`` turns a simulator camera into a perception one.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from coglance.perception.georef import Camera, box_to_ground_point
from coglance.perception.types import CameraIntrinsics, CameraPose, Frame, PixelBox, View
from coglance.sim.camera import Camera as SimCamera
from coglance.sim.dataset import DatasetConfig, SceneJob, scene_frames, scene_world
from coglance.sim.truth import FrameTruth, TargetView
from coglance.sim.world import World
from coglance.world import Scenario

__all__ = [
    "HELD_OUT_SEED",
    "SimFrame",
    "held_out_frames",
    "perception_camera",
    "sim_frame",
    "true_box_ground_error_m",
]

#: Seeds of held-out scenes: far from the datasets ``make models`` generates (101–203).
HELD_OUT_SEED = 90_000


@dataclass(frozen=True)
class SimFrame:
    frame: Frame
    truth: FrameTruth
    world: World


def perception_camera(cam: SimCamera) -> Camera:
    """The perception-side camera of a simulator camera (same conventions, same numbers)."""
    k, p = cam.intrinsics, cam.pose
    return Camera(
        intrinsics=CameraIntrinsics(
            fx_px=k.fx_px,
            fy_px=k.fy_px,
            cx_px=k.cx_px,
            cy_px=k.cy_px,
            width_px=k.width_px,
            height_px=k.height_px,
        ),
        pose=CameraPose(
            east_m=p.east_m,
            north_m=p.north_m,
            up_m=p.up_m,
            yaw_deg=p.yaw_deg,
            pitch_deg=p.pitch_deg,
            roll_deg=p.roll_deg,
        ),
    )


def sim_frame(rgb: np.ndarray, cam: SimCamera, view: View, frame_id: str = "") -> Frame:
    """A rendered RGB image from a simulator camera as the frame perception sees."""
    pc = perception_camera(cam)
    return Frame(
        image_bgr=np.ascontiguousarray(rgb[:, :, ::-1]),
        view=view,
        pose=pc.pose,
        intrinsics=pc.intrinsics,
        frame_id=frame_id or None,
    )


def held_out_frames(
    scenes: int,
    frames_per_scene: int,
    *,
    ground_fraction: float = 0.0,
    seed: int = HELD_OUT_SEED,
) -> Iterator[SimFrame]:
    """Render ``scenes`` fresh scenes (alternating construction/brush), 320×240."""
    cfg = DatasetConfig(
        scenario=None,
        frames=scenes * frames_per_scene,
        seed=seed,
        frames_per_scene=frames_per_scene,
        ground_fraction=ground_fraction,
    )
    for i in range(scenes):
        job = SceneJob(
            index=i,
            seed=seed + i,
            scenario=Scenario.CONSTRUCTION if i % 2 == 0 else Scenario.BRUSH,
            frames=frames_per_scene,
            split="test",
        )
        world = scene_world(job)
        for sf in scene_frames(job, cfg, world):
            cam = perception_camera(sf.truth.camera)
            frame = Frame(
                image_bgr=cv2.cvtColor(sf.frame.rgb, cv2.COLOR_RGB2BGR),
                view=View(sf.view),
                pose=cam.pose,
                intrinsics=cam.intrinsics,
                frame_id=sf.name,
            )
            yield SimFrame(frame=frame, truth=sf.truth, world=world)


def true_box_ground_error_m(target: TargetView, cam: Camera) -> float:
    """Distance from where a person or distractor stands to its true (unoccluded) box's
    bottom centre cast onto the ground, metres."""
    x0, y0, x1, y1 = target.full_box_px
    e, n = box_to_ground_point(PixelBox(x0_px=x0, y0_px=y0, x1_px=x1, y1_px=y1), cam)
    return float(np.hypot(e - target.position_enu[0], n - target.position_enu[1]))
