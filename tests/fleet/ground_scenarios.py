"""Tiny named ground scenarios shared by the ground-side tests (not a test module)."""

from __future__ import annotations

from typing import Any

import numpy as np

from coglance.fleet.geo import LocalFrame
from coglance.fleet.ground import GroundRoute, ground_route
from coglance.fleet.routes import RobotRoute, Stop, Viewpoint
from coglance.sim.quadruped import GroundPose

#: PX4 SITL's default home, as in missions/construction-site.
FRAME = LocalFrame(origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_m=488.0)


def stop(task: str, e: float, n: float, yaw: float, *, via=(), hold_s: float = 1.0) -> Stop:
    """A ground stop with one viewpoint at ``(e, n)`` facing ``yaw``."""
    return Stop(
        task_id=task,
        reason=f"occlusion:{task}",
        target_e_m=e + 2.0,
        target_n_m=n,
        viewpoints=(Viewpoint(e_m=e, n_m=n, alt_m=0.0, yaw_deg=yaw, hold_s=hold_s),),
        approach_en=tuple(via),
    )


def patrol(revision: int = 1, *, route_id: str = "site-a/spot") -> GroundRoute:
    """Three stops around a container, 9 waypoints, ~60 m of walking."""
    stops = (
        stop("occ-1", 12.0, 0.0, 90.0, via=[(4.0, 2.0), (8.0, 2.0)]),
        stop("occ-2", 12.0, 15.0, 0.0, via=[(15.0, 5.0), (15.0, 10.0)]),
        stop("occ-3", 0.0, 15.0, 270.0, via=[(8.0, 18.0), (4.0, 18.0)]),
    )
    return ground_route(
        RobotRoute(robot_id="spot", kind="ground", revision=revision, stops=stops),
        FRAME,
        route_id=route_id,
    )


def replan(revision: int, *, route_id: str = "site-a/spot") -> GroundRoute:
    """A re-plan: a new request point first, then the last occlusion; 5 waypoints."""
    stops = (
        stop("req-9", 20.0, 8.0, 45.0, via=[(18.0, 4.0)]),
        stop("occ-3", 0.0, 15.0, 270.0, via=[(8.0, 18.0), (4.0, 18.0)]),
    )
    return ground_route(
        RobotRoute(robot_id="spot", kind="ground", revision=revision, stops=stops),
        FRAME,
        route_id=route_id,
    )


class RecordingCamera:
    """A test camera: an image that encodes the pose, and a log of the poses asked for."""

    def __init__(self, height: int = 24, width: int = 32) -> None:
        self.shape = (height, width, 3)
        self.poses: list[GroundPose] = []

    def __call__(self, pose: GroundPose) -> np.ndarray:
        self.poses.append(pose)
        rng = np.random.default_rng(int(pose.time_s * 1000) % 2**32)
        return rng.integers(0, 256, size=self.shape, dtype=np.uint8)


def wire_route(**overrides: Any) -> dict[str, Any]:
    """A valid ``PUT /v1/route`` body (patrol revision 1) with top-level overrides."""
    return {**patrol(1).to_wire(), **overrides}
