"""The survey: where the drone looks from before anything is planned.

The drone takes off at its start and flies a small grid of observation points over
the site at the survey altitude; at each it turns through a few headings (PX4 yaws to
a waypoint's ``param4``; ``CONDITION_YAW`` is unsupported) and the controller takes a
frame at every one. The survey is an ordinary MAVLink mission whose items remember
which observation they serve (``task_id = "survey"``, ``viewpoint_index`` = frame
number), so frames are taken on ``MISSION_ITEM_REACHED`` like the sweeps.

Pure: geometry in, mission items out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from coglance.errors import PlanningError
from coglance.fleet.geo import Geofence, LocalFrame
from coglance.fleet.mavlink_mission import (
    AerialMission,
    ItemRole,
    MavCmd,
    MavFrame,
    MissionItem,
    renumbered,
)

__all__ = ["SURVEY_TASK", "SurveyParams", "survey_mission", "survey_points"]

SURVEY_TASK = "survey"
LATLON_SCALE = 1e7


@dataclass(frozen=True, kw_only=True)
class SurveyParams:
    """How the site is surveyed.

    Parameters
    ----------
    spacing_m
        Grid spacing of the observation points (the 45° camera sees ~4–23 m ahead
        from 10 m up, so ~25 m spacing with four headings leaves few gaps).
    yaws_deg
        Headings flown at each point, compass degrees.
    hold_s
        Hold at each heading (the frame is taken on arrival).
    margin_m
        Observation points keep this far inside the fence.
    max_points
        Upper bound on observation points (the grid is coarsened to fit).
    """

    spacing_m: float = 25.0
    yaws_deg: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
    hold_s: float = 1.0
    margin_m: float = 5.0
    max_points: int = 16

    def __post_init__(self) -> None:
        if not self.spacing_m > 0:
            raise PlanningError(f"survey spacing_m must be > 0, got {self.spacing_m}")
        if not self.yaws_deg:
            raise PlanningError("survey needs at least one heading")
        if self.hold_s < 0 or self.margin_m < 0 or self.max_points < 1:
            raise PlanningError("survey hold_s and margin_m must be >= 0, max_points >= 1")


def survey_points(
    fence: Geofence, start_en: Sequence[float], params: SurveyParams
) -> list[tuple[float, float]]:
    """Observation points: a grid over the fence, flown as a boustrophedon from the
    corner nearest the start.

    Returns
    -------
    list
        ``(east_m, north_m)`` points inside the fence shrunk by ``margin_m``.
    """
    inner = fence.shrunk(params.margin_m) if params.margin_m > 0 else fence
    spacing = params.spacing_m
    while True:
        min_e, min_n, max_e, max_n = inner.bounds
        es = np.arange(min_e + spacing / 2, max_e, spacing)
        ns = np.arange(min_n + spacing / 2, max_n, spacing)
        if len(es) == 0:
            es = np.array([(min_e + max_e) / 2])
        if len(ns) == 0:
            ns = np.array([(min_n + max_n) / 2])
        rows = []
        for i, n in enumerate(ns):
            row = [(float(e), float(n)) for e in es if inner.contains((float(e), float(n)))]
            rows.append(row if i % 2 == 0 else row[::-1])
        pts = [p for row in rows for p in row]
        if len(pts) <= params.max_points or spacing > 1e4:
            break
        spacing *= 1.25
    if not pts:
        c = inner.region.representative_point()
        pts = [(float(c.x), float(c.y))]
    # Start the lawnmower from the end nearest the drone.
    if math.dist(pts[-1], start_en) < math.dist(pts[0], start_en):
        pts.reverse()
    return pts


def survey_mission(
    fence: Geofence,
    frame: LocalFrame,
    *,
    start_en: Sequence[float],
    alt_m: float,
    params: SurveyParams,
    robot_id: str = "uav",
    acceptance_radius_m: float = 1.0,
) -> AerialMission:
    """Takeoff at ``start_en``, then every observation point × heading, then loiter.

    Each heading is its own ``NAV_WAYPOINT`` (same position, ``param4`` = yaw, hold);
    its item has ``task_id = "survey"`` and ``viewpoint_index`` = the frame number.
    """

    def latlon(e: float, n: float) -> tuple[int, int]:
        lat, lon, _ = frame.to_wgs84(e, n)
        return round(lat * LATLON_SCALE), round(lon * LATLON_SCALE)

    rel = MavFrame.GLOBAL_RELATIVE_ALT_INT
    x0, y0 = latlon(float(start_en[0]), float(start_en[1]))
    items = [
        MissionItem(
            seq=0,
            frame=rel,
            command=MavCmd.NAV_TAKEOFF,
            param4=None,
            x=x0,
            y=y0,
            z=alt_m,
            role=ItemRole.TAKEOFF,
        )
    ]
    k = 0
    last = (x0, y0)
    for e, n in survey_points(fence, start_en, params):
        x, y = latlon(e, n)
        for yaw in params.yaws_deg:
            items.append(
                MissionItem(
                    seq=0,
                    frame=rel,
                    command=MavCmd.NAV_WAYPOINT,
                    param1=params.hold_s,
                    param2=acceptance_radius_m,
                    param3=0.0,
                    param4=float(yaw) % 360.0,
                    x=x,
                    y=y,
                    z=alt_m,
                    task_id=SURVEY_TASK,
                    viewpoint_index=k,
                    role=ItemRole.WAYPOINT,
                )
            )
            k += 1
        last = (x, y)
    items.append(
        MissionItem(
            seq=0,
            frame=rel,
            command=MavCmd.NAV_LOITER_UNLIM,
            param4=None,
            x=last[0],
            y=last[1],
            z=alt_m,
            role=ItemRole.LOITER,
        )
    )
    lat0, lon0, _ = frame.to_wgs84(0.0, 0.0)
    return AerialMission(
        items=renumbered(items),
        robot_id=robot_id,
        revision=0,
        home_lat_deg=float(lat0),
        home_lon_deg=float(lon0),
        home_alt_amsl_m=frame.origin_alt_m,
    )
