"""The embedded default: the simulated world, vehicle, quadruped and cameras.

``coglance run MISSION_DIR`` with a robot link of ``"sim"`` starts these on loopback:
the world generated from the mission's ``[world]`` seed, a PX4-compatible vehicle
(``sim.px4``) that MAVSDK talks to over UDP, and the ground agent with the simulated
quadruped (``sim.quadruped``) that the HTTP client talks to. The cameras render the
world at each robot's *true* pose, the way a camera bolted to it would; the controller
georeferences with the pose it gets from telemetry, as it would on real robots.

This is the only module besides the CLI commands that imports :mod:`sim`.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from coglance.errors import CoGlanceError, SimulationError
from coglance.fleet.ground_agent import CameraIntrinsics as AgentIntrinsics
from coglance.labels import PLATFORM_LABELS
from coglance.mission.scoring import TruthObject, TruthOcclusion, TruthPerson
from coglance.mission.spec import AerialRobotSpec, GroundRobotSpec, MissionSpec
from coglance.perception.georef import georeference_detection, georeference_occlusion
from coglance.perception.types import (
    CameraIntrinsics,
    CameraPose,
    Detection,
    Frame,
    OcclusionPrediction,
    PixelBox,
    View,
)
from coglance.sim.appearance import FrameLook
from coglance.sim.camera import aerial_camera, ground_camera
from coglance.sim.layout import seeded_world
from coglance.sim.px4 import SimulatedPX4
from coglance.sim.quadruped import GroundPose, QuadrupedParams, SimAgent
from coglance.sim.truth import FrameTruth, OccluderView, observe
from coglance.sim.world import World

__all__ = [
    "EmbeddedSim",
    "SimAerialCamera",
    "SimCameras",
    "TelemetryAerialCamera",
    "TruthDetections",
    "TruthOcclusions",
    "start_embedded",
    "truth_prediction",
    "world_truth",
]

log = logging.getLogger(__name__)


def _intrinsics(cam: Any) -> CameraIntrinsics:
    k = cam.intrinsics
    return CameraIntrinsics(
        fx_px=k.fx_px,
        fy_px=k.fy_px,
        cx_px=k.cx_px,
        cy_px=k.cy_px,
        width_px=k.width_px,
        height_px=k.height_px,
    )


class SimCameras:
    """Renders the world for both robots; one renderer, used under a lock (the ground
    agent renders from its server thread while the controller renders the drone's).

    Parameters
    ----------
    world
        The simulated site.
    width_px, height_px
        Image size (the models' working resolution).
    seed
        Seeds each frame's lighting/sensor jitter (frame ``k`` gets ``seed + k``).
    """

    def __init__(self, world: World, *, width_px: int = 320, height_px: int = 240, seed: int = 0):
        self.world = world
        self.width_px = width_px
        self.height_px = height_px
        self.seed = seed
        self._lock = threading.Lock()
        self._count = itertools.count()
        self.truths: dict[str, FrameTruth] = {}

    def _look(self) -> tuple[str, FrameLook]:
        k = next(self._count)
        return f"f{k:05d}", FrameLook.sample(self.seed * 100_003 + k)

    def render_aerial(
        self, *, e_m: float, n_m: float, alt_m: float, yaw_deg: float, pitch_deg: float
    ) -> tuple[str, np.ndarray, Any]:
        cam = aerial_camera(
            e_m,
            n_m,
            alt_m=max(alt_m, 0.3),
            yaw_deg=yaw_deg,
            pitch_deg=pitch_deg,
            width_px=self.width_px,
            height_px=self.height_px,
        )
        fid, look = self._look()
        with self._lock:
            rendered, truth = observe(self.world, cam, look)
        self.truths[fid] = truth
        return fid, rendered.rgb, cam

    def ground_source(self) -> Any:
        """A :class:`sim.quadruped.CameraSource` for the simulated agent."""

        def render(pose: GroundPose) -> np.ndarray:
            cam = ground_camera(
                pose.e_m,
                pose.n_m,
                height_m=pose.camera_height_m,
                yaw_deg=pose.heading_deg,
                pitch_deg=pose.camera_pitch_deg,
                width_px=self.width_px,
                height_px=self.height_px,
            )
            fid, look = self._look()
            with self._lock:
                rendered, truth = observe(self.world, cam, look)
            self.truths[fid] = truth
            self.last_ground_frame_id = fid
            return rendered.rgb

        return render

    def ground_intrinsics(self) -> AgentIntrinsics:
        k = ground_camera(0.0, 0.0, width_px=self.width_px, height_px=self.height_px).intrinsics
        return AgentIntrinsics(fx_px=k.fx_px, fy_px=k.fy_px, cx_px=k.cx_px, cy_px=k.cy_px)


class SimAerialCamera:
    """The drone's camera: renders the world at the vehicle's true pose.

    Like a camera that stamps each image with the pose it was taken at (MAVLink's
    ``CAMERA_IMAGE_CAPTURED`` carries position and attitude; gimbal cameras write it
    into the image metadata), the frame carries its capture pose. The telemetry pose
    the controller passes is what a camera that cannot stamp its frames would get;
    at a high simulation speed-up it lags the vehicle by many simulated degrees.
    """

    def __init__(self, cameras: SimCameras, vehicle: SimulatedPX4, spec: MissionSpec) -> None:
        self.cameras = cameras
        self.vehicle = vehicle
        self.spec = spec

    async def capture(self, pose: CameraPose, *, time_s: float) -> Frame:
        v = self.vehicle.pose()
        e, n, _u = self.vehicle.pose_in(self.spec.frame)
        fid, rgb, cam = self.cameras.render_aerial(
            e_m=e, n_m=n, alt_m=v.alt_rel_m, yaw_deg=v.yaw_deg, pitch_deg=v.camera_pitch_deg
        )
        stamped = CameraPose(
            east_m=e,
            north_m=n,
            up_m=max(v.alt_rel_m, 0.3),
            yaw_deg=v.yaw_deg,
            pitch_deg=v.camera_pitch_deg,
        )
        return Frame(
            image_bgr=np.ascontiguousarray(rgb[:, :, ::-1]),
            time_s=time_s,
            view=View.AERIAL,
            pose=stamped,
            intrinsics=_intrinsics(cam),
            frame_id=fid,
        )


class TelemetryAerialCamera:
    """A camera for a vehicle that is not simulated here (PX4 SITL): renders the
    mission's world at the pose the telemetry gives, the way a camera without its own
    capture stamps is used on a real drone (the frame carries that pose)."""

    def __init__(self, cameras: SimCameras) -> None:
        self.cameras = cameras

    async def capture(self, pose: CameraPose, *, time_s: float) -> Frame:
        fid, rgb, cam = self.cameras.render_aerial(
            e_m=pose.east_m,
            n_m=pose.north_m,
            alt_m=pose.up_m,
            yaw_deg=pose.yaw_deg,
            pitch_deg=pose.pitch_deg,
        )
        return Frame(
            image_bgr=np.ascontiguousarray(rgb[:, :, ::-1]),
            time_s=time_s,
            view=View.AERIAL,
            pose=replace(pose, up_m=max(pose.up_m, 0.3)),
            intrinsics=_intrinsics(cam),
            frame_id=fid,
        )


@dataclass(kw_only=True)
class EmbeddedSim:
    """Everything the embedded default started; :meth:`stop` ends it all."""

    world: World
    cameras: SimCameras
    vehicle: SimulatedPX4 | None
    drone_url: str | None
    aerial_camera: SimAerialCamera | None
    agent: SimAgent | None
    ground_url: str | None
    ground_token: str | None
    _stopped: bool = field(default=False, repr=False)

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        if self.agent is not None:
            try:
                self.agent.stop()
            except Exception:  # pragma: no cover - best effort on shutdown
                log.exception("stopping the simulated ground agent")
        if self.vehicle is not None:
            self.vehicle.stop()


def start_embedded(
    spec: MissionSpec,
    *,
    speedup: float,
    drone: bool = True,
    ground: bool = True,
    width_px: int = 320,
    height_px: int = 240,
    world: World | None = None,
    clock: Callable[[], float] | None = None,
) -> EmbeddedSim:
    """Generate the world and start the simulated robots the mission asks for.

    ``clock``: mission time, for the simulated quadruped to walk on (it then keeps pace
    with a vehicle the mission clock follows); ``None``: wall time × ``speedup``.
    """
    world = world or seeded_world(spec)
    cameras = SimCameras(world, width_px=width_px, height_px=height_px, seed=spec.world.seed)
    vehicle = url = aerial = None
    uav = spec.aerial[0] if spec.aerial else None
    if drone and isinstance(uav, AerialRobotSpec):
        vehicle, url = SimulatedPX4.on_loopback(
            home_lat_deg=uav.start_lat_deg,
            home_lon_deg=uav.start_lon_deg,
            home_alt_amsl_m=spec.frame.origin_alt_m,
            speedup=speedup,
            camera_pitch_deg=uav.camera_pitch_deg,
        )
        aerial = SimAerialCamera(cameras, vehicle, spec)
    agent = gurl = token = None
    ugv = spec.ground[0] if spec.ground else None
    if ground and isinstance(ugv, GroundRobotSpec):
        agent = SimAgent(
            frame=spec.frame,
            robot_id=ugv.robot_id,
            start_en=ugv.start_en,
            start_heading_deg=0.0,
            params=QuadrupedParams(
                speed_m_s=ugv.cruise_speed_m_s, camera_height_m=ugv.camera_height_m
            ),
            time_scale=speedup if clock is None else 1.0,
            **({} if clock is None else {"clock": clock}),
            camera=cameras.ground_source(),
            intrinsics=cameras.ground_intrinsics(),
        ).start()
        gurl, token = agent.base_url, agent.token
    return EmbeddedSim(
        world=world,
        cameras=cameras,
        vehicle=vehicle,
        drone_url=url,
        aerial_camera=aerial,
        agent=agent,
        ground_url=gurl,
        ground_token=token,
    )


class TruthOcclusions:
    """Ground-truth occlusion masks and labels of each rendered frame ("Expert").

    Uses the masks the renderer drew for the frame (by ``frame_id``), one-hot labels,
    and the same georeferencing as the model's predictions.
    """

    def __init__(self, cameras: SimCameras, *, min_pixels: int = 40) -> None:
        self.cameras = cameras
        self.min_pixels = min_pixels

    def predict(self, frame: Frame) -> list[OcclusionPrediction]:
        truth = self.cameras.truths.get(frame.frame_id or "")
        if truth is None:
            return []
        out = []
        for ov in truth.occlusions:
            if ov.label is None or ov.pixels < self.min_pixels:
                continue
            with contextlib.suppress(CoGlanceError):
                out.append(georeference_occlusion(truth_prediction(ov), frame))
        return out


def truth_prediction(ov: OccluderView) -> OcclusionPrediction:
    """A labelled occluder view as a prediction: its true mask and box, a one-hot label,
    confidence 1 (what the Expert system and the georeferencing checks cast)."""
    if ov.label is None:
        raise SimulationError(f"occluder {ov.occluder_id} is not an occlusion: it has no label")
    x0, y0, x1, y1 = ov.box_px
    return OcclusionPrediction(
        mask=ov.mask.astype(bool),
        box=PixelBox(x0_px=x0, y0_px=y0, x1_px=x1, y1_px=y1),
        probs=np.array([1.0 if lab is ov.label else 0.0 for lab in PLATFORM_LABELS]),
        confidence=1.0,
    )


class TruthDetections:
    """Ground-truth people and distractors at least ``min_visible`` visible ("Expert")."""

    class_names = ("person", "distractor")

    def __init__(self, cameras: SimCameras, *, min_visible: float = 0.3) -> None:
        self.cameras = cameras
        self.min_visible = min_visible

    def predict(self, frame: Frame) -> list[Detection]:
        truth = self.cameras.truths.get(frame.frame_id or "")
        if truth is None:
            return []
        out = []
        for tv in truth.targets:
            if tv.box_px is None or tv.visible_fraction < self.min_visible:
                continue
            probs = np.array([1.0 if c == tv.category else 0.0 for c in self.class_names])
            x0, y0, x1, y1 = tv.box_px
            det = Detection(
                box=PixelBox(x0_px=x0, y0_px=y0, x1_px=x1, y1_px=y1),
                probs=probs,
                class_names=self.class_names,
                confidence=1.0,
            )
            with contextlib.suppress(CoGlanceError):
                out.append(georeference_detection(det, frame))
        return out


def world_truth(
    world: World,
) -> tuple[list[TruthOcclusion], list[TruthPerson], list[TruthObject]]:
    """The world's occlusions (inside the fence), its people, and what a detector may
    take for a person (distractors; clutter that hides nothing: signs, rocks, cones,
    ...), as plain scoring records."""
    occ = [
        TruthOcclusion(
            occlusion_id=o.occluder_id, footprint=o.footprint, label=o.label, kind=o.kind
        )
        for o in world.occlusions
        if o.label is not None and world.fence.contains(tuple(o.footprint.centroid.coords[0]))
    ]
    people = [
        TruthPerson(
            person_id=p.person_id, point_en=(p.east_m, p.north_m), placement=p.placement.value
        )
        for p in world.people
    ]
    others = [
        TruthObject(object_id=d.distractor_id, point_en=(d.east_m, d.north_m), kind=d.kind.value)
        for d in world.distractors
    ]
    others += [
        TruthObject(
            object_id=o.occluder_id,
            point_en=(o.footprint.centroid.x, o.footprint.centroid.y),
            kind=o.kind.value,
            footprint=o.footprint,
        )
        for o in world.occluders
        if not o.is_occlusion
    ]
    return occ, people, others
