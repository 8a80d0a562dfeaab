"""Hand-made aerial routes for the drone-side tests (the planner is built elsewhere).

The construction-site mission's frame and fence: site origin = PX4 SITL's default home,
an inclusion polygon of roughly E -40…60 m, N -35…45 m and a crane exclusion zone in
the north-east corner.
"""

from __future__ import annotations

import math
from pathlib import Path

from coglance.fleet.geo import Geofence, LocalFrame, bearing_deg
from coglance.fleet.geofiles import load_geofence
from coglance.fleet.routes import RobotRoute, Stop, Viewpoint

__all__ = ["FRAME", "fence", "sweep_route", "sweep_stop"]

REPO = Path(__file__).resolve().parents[2]
FRAME = LocalFrame(origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_m=488.0)


def fence() -> Geofence:
    return load_geofence(REPO / "missions/construction-site/geofence.plan", FRAME)


def sweep_stop(
    task_id: str, e_m: float, n_m: float, *, radius_m: float = 8.0, alt_m: float = 10.0,
    hold_s: float = 1.0, points: int = 8,
) -> Stop:  # fmt: skip
    """An occlusion at (e, n) seen from ``points`` viewpoints on a circle around it."""
    vps = []
    for k in range(points):
        a = 2 * math.pi * k / points
        e, n = e_m + radius_m * math.sin(a), n_m + radius_m * math.cos(a)
        yaw = bearing_deg((e, n), (e_m, n_m))
        vps.append(Viewpoint(e_m=e, n_m=n, alt_m=alt_m, yaw_deg=yaw, hold_s=hold_s))
    return Stop(
        task_id=task_id, reason=f"occlusion:{task_id}", target_e_m=e_m, target_n_m=n_m,
        viewpoints=tuple(vps),
    )  # fmt: skip


def sweep_route(*stops: Stop, revision: int = 1) -> RobotRoute:
    """The two-occlusion route used throughout, unless ``stops`` are given."""
    if not stops:
        stops = (sweep_stop("occ-1", -10.0, 0.0), sweep_stop("occ-2", 15.0, 10.0))
    return RobotRoute(robot_id="uav", kind="aerial", revision=revision, stops=stops)
