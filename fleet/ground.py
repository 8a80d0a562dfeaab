"""Ground routes as GPS waypoint lists: what the quadruped's agent receives.

The planner hands over a :class:`~fleet.routes.RobotRoute` in the site's ENU frame
(one viewpoint per stop, plus the obstacle-avoiding approach polyline to it).
:func:`ground_route` turns it into a :class:`GroundRoute`: WGS84 waypoints in walking
order, where every viewpoint becomes a :attr:`WaypointKind.VIEWPOINT` waypoint (heading
facing the occlusion, hold time, the task it serves) and every vertex of an approach
polyline becomes a :attr:`WaypointKind.VIA` waypoint that the robot walks through
without stopping.

A route has an id that stays the same for the whole mission and a revision that
grows with every re-plan; the agent accepts a route idempotently on ``(route_id,
revision)`` and refuses older revisions. :meth:`GroundRoute.to_wire` is the JSON body
of ``PUT /v1/route`` and :meth:`GroundRoute.to_geojson` a map layer (one LineString
for the path, one Point per waypoint).

This module is pure: no I/O, no clock.
"""

from __future__ import annotations

import enum
import functools
import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from coglance.errors import PlanningError
from coglance.fleet.geo import LocalFrame
from coglance.fleet.routes import RobotRoute

__all__ = [
    "MAX_HOLD_S",
    "MAX_REVISION",
    "MAX_WAYPOINTS",
    "ROUTE_ID_PATTERN",
    "GroundRoute",
    "GroundWaypoint",
    "WaypointKind",
    "ground_route",
]

#: Most waypoints one route may hold (the agent refuses longer lists). A site of a
#: hectare with obstacle-avoiding legs needs a few hundred at most.
MAX_WAYPOINTS = 5000
#: Longest hold at one viewpoint, seconds.
MAX_HOLD_S = 3600.0
#: Route ids and task ids: printable, no spaces, at most 128 characters.
ROUTE_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._:@/-]{0,127}$"
_ID_RE = re.compile(ROUTE_ID_PATTERN)
#: Largest revision number (fits a signed 32-bit integer on any robot SDK).
MAX_REVISION = 2**31 - 1


class WaypointKind(enum.Enum):
    """What a waypoint is for."""

    #: A ground viewpoint: turn to ``heading_deg``, hold ``hold_s``, serves ``task_id``.
    VIEWPOINT = "viewpoint"
    #: A vertex of an obstacle-avoiding leg: walk through it without stopping.
    VIA = "via"


@dataclass(frozen=True, kw_only=True)
class GroundWaypoint:
    """One GPS waypoint.

    Parameters
    ----------
    lat_deg, lon_deg
        WGS84 position, degrees.
    kind
        :class:`WaypointKind`.
    heading_deg
        Viewpoints: the heading to face on arrival (the occlusion), degrees clockwise
        from north in ``[0, 360)``. Via waypoints: ``None`` (the robot faces its
        direction of travel).
    hold_s
        Seconds to stand still facing ``heading_deg``; ``0`` for via waypoints.
    task_id
        The planner task a viewpoint serves; ``None`` for via waypoints.
    """

    lat_deg: float
    lon_deg: float
    kind: WaypointKind
    heading_deg: float | None = None
    hold_s: float = 0.0
    task_id: str | None = None

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "hold_s"):
            _finite(name, getattr(self, name))
        if not -90.0 <= self.lat_deg <= 90.0:
            raise PlanningError(f"waypoint lat_deg must be in [-90, 90], got {self.lat_deg}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise PlanningError(f"waypoint lon_deg must be in [-180, 180], got {self.lon_deg}")
        if not 0.0 <= self.hold_s <= MAX_HOLD_S:
            raise PlanningError(
                f"waypoint hold_s must be in [0, {MAX_HOLD_S:g}], got {self.hold_s}"
            )
        if not isinstance(self.kind, WaypointKind):
            raise PlanningError(f"waypoint kind must be a WaypointKind, got {self.kind!r}")
        if self.kind is WaypointKind.VIEWPOINT:
            if self.heading_deg is None:
                raise PlanningError("a viewpoint waypoint needs heading_deg (the way to face)")
            _finite("heading_deg", self.heading_deg)
            object.__setattr__(self, "heading_deg", float(self.heading_deg) % 360.0)
            if self.task_id is None or not _ID_RE.match(self.task_id):
                raise PlanningError(
                    f"a viewpoint waypoint needs a task_id matching {ROUTE_ID_PATTERN}, "
                    f"got {self.task_id!r}"
                )
        else:
            if self.heading_deg is not None or self.hold_s != 0.0 or self.task_id is not None:
                raise PlanningError(
                    "a via waypoint has no heading_deg, hold_s or task_id (it is walked through)"
                )

    def to_wire(self) -> dict[str, Any]:
        """The waypoint as the agent API's JSON object."""
        return {
            "lat_deg": self.lat_deg,
            "lon_deg": self.lon_deg,
            "kind": self.kind.value,
            "heading_deg": self.heading_deg,
            "hold_s": self.hold_s,
            "task_id": self.task_id,
        }


@dataclass(frozen=True, kw_only=True)
class GroundRoute:
    """A ground robot's GPS route for one plan revision.

    Parameters
    ----------
    route_id
        Stable across re-plans of one mission (matches :data:`ROUTE_ID_PATTERN`).
    revision
        Plan revision, ``>= 0``; a re-plan sends the same ``route_id`` with a larger one.
    robot_id
        The robot the route is for (a label for logs and maps).
    waypoints
        In walking order; 1 to :data:`MAX_WAYPOINTS`.
    """

    route_id: str
    revision: int
    robot_id: str
    waypoints: tuple[GroundWaypoint, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints", tuple(self.waypoints))
        if not isinstance(self.route_id, str) or not _ID_RE.match(self.route_id):
            raise PlanningError(f"route_id must match {ROUTE_ID_PATTERN}, got {self.route_id!r}")
        if not isinstance(self.robot_id, str) or not _ID_RE.match(self.robot_id):
            raise PlanningError(f"robot_id must match {ROUTE_ID_PATTERN}, got {self.robot_id!r}")
        if (
            isinstance(self.revision, bool)
            or not isinstance(self.revision, int)
            or not 0 <= self.revision <= MAX_REVISION
        ):
            raise PlanningError(f"revision must be an integer in [0, {MAX_REVISION}]")
        if not 1 <= len(self.waypoints) <= MAX_WAYPOINTS:
            raise PlanningError(
                f"route {self.route_id!r} must have 1 to {MAX_WAYPOINTS} waypoints, "
                f"got {len(self.waypoints)}"
            )

    def __len__(self) -> int:
        return len(self.waypoints)

    @property
    def task_ids(self) -> tuple[str, ...]:
        """The tasks served, in visiting order."""
        return tuple(w.task_id for w in self.waypoints if w.task_id is not None)

    def viewpoint_indices(self) -> tuple[int, ...]:
        """Indices of the viewpoint waypoints."""
        return tuple(i for i, w in enumerate(self.waypoints) if w.kind is WaypointKind.VIEWPOINT)

    def digest(self) -> str:
        """SHA-256 of the canonical waypoint list (what idempotency compares)."""
        return self._digest

    @functools.cached_property
    def _digest(self) -> str:
        # Computed once per route object (a 1000-waypoint route takes milliseconds).
        body = json.dumps(
            [w.to_wire() for w in self.waypoints], sort_keys=True, separators=(",", ":")
        )
        return hashlib.sha256(body.encode()).hexdigest()

    def to_wire(self, *, start_index: int = 0) -> dict[str, Any]:
        """The JSON body of ``PUT /v1/route``.

        Parameters
        ----------
        start_index
            Waypoints before this index count as already reached (used when re-sending
            after an agent restart); ``0`` walks the whole route.
        """
        return {
            "route_id": self.route_id,
            "revision": self.revision,
            "robot_id": self.robot_id,
            "start_index": start_index,
            "waypoints": [w.to_wire() for w in self.waypoints],
        }

    @classmethod
    def from_wire(cls, data: Mapping[str, Any]) -> GroundRoute:
        """Inverse of :meth:`to_wire` (``start_index`` is not part of the route)."""
        try:
            waypoints = tuple(
                GroundWaypoint(
                    lat_deg=float(w["lat_deg"]),
                    lon_deg=float(w["lon_deg"]),
                    kind=WaypointKind(w["kind"]),
                    heading_deg=None if w.get("heading_deg") is None else float(w["heading_deg"]),
                    hold_s=float(w.get("hold_s", 0.0)),
                    task_id=w.get("task_id"),
                )
                for w in data["waypoints"]
            )
            return cls(
                route_id=data["route_id"],
                revision=data["revision"],
                robot_id=data["robot_id"],
                waypoints=waypoints,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanningError(f"not a ground route: {exc}") from exc

    def to_geojson(self) -> dict[str, Any]:
        """A GeoJSON FeatureCollection for a map (coordinates ``[lon, lat]``).

        Feature 0 is the walking path as a ``LineString`` (properties: ``route_id``,
        ``revision``, ``robot_id``, ``waypoint_count``); then one ``Point`` per waypoint
        with ``index``, ``kind``, ``heading_deg``, ``hold_s`` and ``task_id``.
        """
        coords = [[w.lon_deg, w.lat_deg] for w in self.waypoints]
        path_coords = coords if len(coords) > 1 else [coords[0], coords[0]]
        features: list[dict[str, Any]] = [
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": path_coords},
                "properties": {
                    "route_id": self.route_id,
                    "revision": self.revision,
                    "robot_id": self.robot_id,
                    "waypoint_count": len(self.waypoints),
                },
            }
        ]
        for i, w in enumerate(self.waypoints):
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Point", "coordinates": coords[i]},
                    "properties": {"index": i, **w.to_wire()},
                }
            )
        return {"type": "FeatureCollection", "features": features}


def ground_route(
    route: RobotRoute,
    frame: LocalFrame,
    *,
    route_id: str | None = None,
    default_hold_s: float | None = None,
) -> GroundRoute:
    """Turn the planner's ground route into GPS waypoints.

    Parameters
    ----------
    route
        A ``kind == "ground"`` route; each stop's ``approach_en`` vertices become via
        waypoints, then each of its viewpoints a viewpoint waypoint (heading =
        the viewpoint's ``yaw_deg``, i.e. facing the occlusion).
    frame
        The mission's local frame (ENU metres ↔ WGS84).
    route_id
        Stable id of the route across re-plans; default: the robot id.
    default_hold_s
        Hold used for viewpoints whose ``hold_s`` is 0 (``None``: keep 0).

    Returns
    -------
    GroundRoute
        With ``revision = route.revision``.

    Raises
    ------
    PlanningError
        If the route is not a ground route, is empty, or has too many waypoints.
    """
    if route.kind != "ground":
        raise PlanningError(
            f"route of {route.robot_id!r} is {route.kind!r}; only ground routes become GPS "
            "waypoints"
        )
    if not route.stops:
        raise PlanningError(f"ground route of {route.robot_id!r} has no stops")
    en: list[tuple[float, float]] = []
    meta: list[tuple[WaypointKind, float | None, float, str | None]] = []
    for stop in route.stops:
        for e, n in stop.approach_en:
            en.append((e, n))
            meta.append((WaypointKind.VIA, None, 0.0, None))
        for vp in stop.viewpoints:
            hold = vp.hold_s
            if hold == 0.0 and default_hold_s is not None:
                hold = default_hold_s
            en.append((vp.e_m, vp.n_m))
            meta.append((WaypointKind.VIEWPOINT, vp.yaw_deg, hold, stop.task_id))
    if len(en) > MAX_WAYPOINTS:
        raise PlanningError(
            f"ground route of {route.robot_id!r} has {len(en)} waypoints; at most "
            f"{MAX_WAYPOINTS} fit one route"
        )
    east = [p[0] for p in en]
    north = [p[1] for p in en]
    lat, lon, _ = frame.to_wgs84(east, north, [0.0] * len(en))
    waypoints = tuple(
        GroundWaypoint(
            lat_deg=float(la),
            lon_deg=float(lo),
            kind=kind,
            heading_deg=heading,
            hold_s=hold,
            task_id=task,
        )
        for la, lo, (kind, heading, hold, task) in zip(lat, lon, meta, strict=True)
    )
    return GroundRoute(
        route_id=route.robot_id if route_id is None else route_id,
        revision=route.revision,
        robot_id=route.robot_id,
        waypoints=waypoints,
    )


def _finite(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlanningError(f"waypoint {name} must be a finite number, got {value!r}")
