"""Planned routes in the local frame: the hand-off from planning to the robot links.

The planner (:mod:`fleet.routing`, :mod:`fleet.viewpoints`) produces one
:class:`RobotRoute` per robot; :mod:`fleet.mavlink_mission` turns an aerial route into
MAVLink mission items and :mod:`fleet.ground` turns a ground route into GPS waypoints.
Everything here is ENU metres around the mission's site origin; altitudes are relative
to home (the origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from coglance.errors import PlanningError

__all__ = ["RobotRoute", "RouteKind", "Stop", "Viewpoint"]

RouteKind = str  # "aerial" | "ground"
ROUTE_KINDS = ("aerial", "ground")


@dataclass(frozen=True, kw_only=True)
class Viewpoint:
    """Where a robot stands or hovers to look, and which way.

    Parameters
    ----------
    e_m, n_m
        Position, ENU metres.
    alt_m
        Altitude relative to home; ``0`` for the ground robot (its camera height is a
        property of the robot, not of the viewpoint).
    yaw_deg
        Heading the camera faces, degrees clockwise from north, ``[0, 360)``.
    hold_s
        How long to stay, seconds.
    """

    e_m: float
    n_m: float
    alt_m: float
    yaw_deg: float
    hold_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("e_m", "n_m", "alt_m", "yaw_deg", "hold_s"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise PlanningError(f"viewpoint {name} must be a finite number, got {v!r}")
        if not 0.0 <= self.yaw_deg < 360.0:
            object.__setattr__(self, "yaw_deg", self.yaw_deg % 360.0)
        if self.hold_s < 0:
            raise PlanningError(f"viewpoint hold_s must be >= 0, got {self.hold_s}")

    @property
    def en(self) -> tuple[float, float]:
        return (self.e_m, self.n_m)


@dataclass(frozen=True, kw_only=True)
class Stop:
    """One visit of a route: the task it serves and the viewpoints that serve it.

    Parameters
    ----------
    task_id
        The routing node served (stable across re-plans).
    reason
        Why the node exists: ``"occlusion:<id>"`` or ``"request:<id>"``.
    target_e_m, target_n_m
        The thing being looked at (occlusion centroid, request point), ENU.
    viewpoints
        Aerial: the sweep (usually 8) in flying order. Ground: one viewpoint.
    approach_en
        The detour from the previous stop (or the robot's position) to the first
        viewpoint, *excluding* both ends; empty for a straight leg. Ground: the path
        around buffered obstacles. Aerial: the way around exclusion zones and
        obstacles taller than the sweep (flown as plain waypoints).
    """

    task_id: str
    reason: str
    target_e_m: float
    target_n_m: float
    viewpoints: tuple[Viewpoint, ...]
    approach_en: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "viewpoints", tuple(self.viewpoints))
        object.__setattr__(
            self, "approach_en", tuple((float(e), float(n)) for e, n in self.approach_en)
        )
        if not self.viewpoints:
            raise PlanningError(f"stop {self.task_id!r} has no viewpoints")

    @property
    def target_en(self) -> tuple[float, float]:
        return (self.target_e_m, self.target_n_m)


@dataclass(frozen=True, kw_only=True)
class RobotRoute:
    """One robot's ordered stops for one plan revision."""

    robot_id: str
    kind: RouteKind
    revision: int
    stops: tuple[Stop, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "stops", tuple(self.stops))
        if self.kind not in ROUTE_KINDS:
            raise PlanningError(f"route kind must be one of {ROUTE_KINDS}, got {self.kind!r}")
        if self.revision < 0:
            raise PlanningError(f"revision must be >= 0, got {self.revision}")
        ids = [s.task_id for s in self.stops]
        if len(set(ids)) != len(ids):
            raise PlanningError(f"route of {self.robot_id!r} visits a task twice: {ids}")

    @property
    def task_ids(self) -> tuple[str, ...]:
        return tuple(s.task_id for s in self.stops)
