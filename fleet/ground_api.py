"""The ground agent's wire format, version 1: request and response bodies.

Both ends use these pydantic models: the agent (:mod:`fleet.ground_agent`) validates
what it receives with them, the client (:mod:`fleet.ground_link`) parses what it gets
back with them, and FastAPI publishes them as the OpenAPI schema at
``/v1/openapi.json``. Validation is strict: numbers must be JSON numbers (no strings,
no booleans, no NaN/Infinity), unknown keys are refused, and every refusal names the
field (``waypoints[3].lat_deg``).

The endpoints are documented in docs/ground.md and in
:func:`fleet.ground_agent.create_app`.
"""

from __future__ import annotations

import enum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, Strict, StrictInt, model_validator

from coglance.fleet.ground import (
    MAX_HOLD_S,
    MAX_REVISION,
    MAX_WAYPOINTS,
    ROUTE_ID_PATTERN,
    GroundRoute,
    GroundWaypoint,
    WaypointKind,
)

__all__ = [
    "API_PREFIX",
    "API_VERSION",
    "ErrorBody",
    "FrameBody",
    "IntrinsicsBody",
    "RobotState",
    "RouteAccepted",
    "RouteBody",
    "RouteResult",
    "StatusBody",
    "WaypointBody",
]

API_VERSION = 1
API_PREFIX = f"/v{API_VERSION}"

_Lat = Annotated[float, Strict(), Field(ge=-90.0, le=90.0, description="WGS84 latitude, degrees")]
_Lon = Annotated[
    float, Strict(), Field(ge=-180.0, le=180.0, description="WGS84 longitude, degrees")
]
_Id = Annotated[str, Strict(), Field(pattern=ROUTE_ID_PATTERN, max_length=128)]


class RobotState(enum.Enum):
    """What the robot is doing, as the agent reports it."""

    #: No route.
    IDLE = "idle"
    #: Walking toward the current waypoint.
    WALKING = "walking"
    #: At a viewpoint, turning in place to its heading.
    TURNING = "turning"
    #: At a viewpoint, standing still for its ``hold_s``.
    DWELLING = "dwelling"
    #: Stopped by ``POST /v1/hold``; ``POST /v1/resume`` continues.
    HELD = "held"
    #: Every waypoint of the route reached.
    COMPLETED = "completed"
    #: The robot cannot move (``last_error`` says why).
    FAULT = "fault"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class WaypointBody(_Strict):
    """One GPS waypoint (see :class:`fleet.ground.GroundWaypoint`)."""

    lat_deg: _Lat
    lon_deg: _Lon
    kind: Literal["viewpoint", "via"] = Field(
        description="viewpoint: turn to heading_deg and hold; via: walk through"
    )
    heading_deg: Annotated[float, Strict(), Field(ge=0.0, lt=360.0)] | None = Field(
        default=None, description="viewpoints: degrees clockwise from north; via: null"
    )
    hold_s: Annotated[float, Strict(), Field(ge=0.0, le=MAX_HOLD_S)] = 0.0
    task_id: _Id | None = Field(default=None, description="viewpoints: the task served")

    @model_validator(mode="after")
    def _kind_rules(self) -> WaypointBody:
        if self.kind == "viewpoint":
            if self.heading_deg is None:
                raise ValueError("a viewpoint waypoint needs heading_deg")
            if self.task_id is None:
                raise ValueError("a viewpoint waypoint needs task_id")
        elif self.heading_deg is not None or self.hold_s != 0.0 or self.task_id is not None:
            raise ValueError("a via waypoint must have heading_deg null, hold_s 0 and task_id null")
        return self

    def to_waypoint(self) -> GroundWaypoint:
        return GroundWaypoint(
            lat_deg=self.lat_deg,
            lon_deg=self.lon_deg,
            kind=WaypointKind(self.kind),
            heading_deg=self.heading_deg,
            hold_s=self.hold_s,
            task_id=self.task_id,
        )


class RouteBody(_Strict):
    """``PUT /v1/route``: a route revision (see :class:`fleet.ground.GroundRoute`)."""

    route_id: _Id
    revision: Annotated[StrictInt, Field(ge=0, le=MAX_REVISION)]
    robot_id: _Id
    start_index: Annotated[StrictInt, Field(ge=0, le=MAX_WAYPOINTS)] = Field(
        default=0,
        description="waypoints before this index count as reached (re-send after a restart)",
    )
    waypoints: list[WaypointBody] = Field(min_length=1, max_length=MAX_WAYPOINTS)

    def to_route(self) -> GroundRoute:
        return GroundRoute(
            route_id=self.route_id,
            revision=self.revision,
            robot_id=self.robot_id,
            waypoints=tuple(w.to_waypoint() for w in self.waypoints),
        )


class RouteResult(enum.Enum):
    #: The route is now the robot's route.
    APPLIED = "applied"
    #: This exact revision was already the robot's route (an idempotent re-send).
    UNCHANGED = "unchanged"


class RouteAccepted(_Strict):
    """The answer to an accepted ``PUT /v1/route``."""

    route_id: str
    revision: int
    result: RouteResult
    waypoint_count: int
    waypoint_index: int | None = Field(description="the waypoint the robot works on now")


class StatusBody(_Strict):
    """``GET /v1/status`` (also the answer to hold and resume)."""

    api_version: int = API_VERSION
    backend: str = Field(description="which backend drives the robot (sim, …)")
    boot_id: str = Field(description="changes every time the agent starts")
    robot_id: str | None
    state: RobotState
    lat_deg: float | None
    lon_deg: float | None
    heading_deg: float | None = Field(description="degrees clockwise from north")
    speed_m_s: float
    route_id: str | None
    revision: int | None
    waypoint_index: int | None = Field(
        description="the first waypoint not yet reached (= waypoint_count when completed)"
    )
    waypoint_count: int | None
    battery_pct: float | None
    last_error: str | None
    time_s: float = Field(description="the backend's clock (simulated time for sim)")


class IntrinsicsBody(_Strict):
    """Pinhole intrinsics of the frame, pixels."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float


class FrameBody(_Strict):
    """``GET /v1/frame``: the latest camera frame and the pose it was taken from."""

    encoding: Literal["png", "jpeg"]
    width: int
    height: int
    data_b64: str = Field(description="the encoded image, base64")
    lat_deg: float
    lon_deg: float
    heading_deg: float
    camera_height_m: float
    camera_pitch_deg: float = Field(description="negative = down")
    time_s: float
    intrinsics: IntrinsicsBody | None
    boot_id: str


class ErrorBody(_Strict):
    """Every refusal: a machine-readable code, a message, the field it is about."""

    error: str = Field(description="unauthorized, invalid_request, stale_revision, …")
    message: str
    field: str | None = None
    retryable: bool = False
