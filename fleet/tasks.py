"""Routing nodes ("tasks") built from certified occlusions and active-perception requests.

The planner never sees perception or UQ objects: the mission controller hands it the
plain inputs defined here — :class:`OcclusionTarget` (an ENU footprint with its
certified label, or an abstention with its prediction set) and :class:`Request` (an
ENU point someone wants looked at) — plus a :class:`Robot` description per team member.
:func:`build_tasks` turns them into :class:`Task` nodes by the paper's allocation rules
(§Uncertainty Resolution):

=====================  ==================================================
input                  nodes
=====================  ==================================================
``ground``             one node, ground robots only
``either``             one node, any robot
``both``               one node per robot kind (aerial *and* ground), independent
abstained (no label)   like ``both`` (the conservative both-agent dispatch)
person-detection req.  one node, ground robots only (configurable)
other request          one node for the kinds the request allows
=====================  ==================================================

Every node keeps the id of the thing it came from (``reason`` is ``"occlusion:<id>"``
or ``"request:<id>"``, the format of :attr:`fleet.routes.Stop.reason`), so a plan can be
explained. Task ids are derived from those ids, so they are stable across re-plans.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import shapely
from shapely.geometry import Point, Polygon

from coglance.errors import PlanningError
from coglance.labels import PlatformLabel

__all__ = [
    "ALL_KINDS",
    "OcclusionTarget",
    "Request",
    "RequestKind",
    "Robot",
    "RobotKind",
    "Task",
    "TaskOptions",
    "TaskSource",
    "build_tasks",
    "default_cost_per_m",
    "request_task_id",
]


class RobotKind(enum.Enum):
    """What a robot is; decides which tasks it may serve and how it moves."""

    AERIAL = "aerial"
    GROUND = "ground"


ALL_KINDS: frozenset[RobotKind] = frozenset(RobotKind)

#: The paper's heuristic travel cost: ground traversal weighs 10x aerial per metre.
_DEFAULT_COST_PER_M = {RobotKind.AERIAL: 1.0, RobotKind.GROUND: 10.0}


def default_cost_per_m(kind: RobotKind) -> float:
    """Cost per metre travelled the planner uses when a robot does not set its own."""
    return _DEFAULT_COST_PER_M[kind]


class TaskSource(enum.Enum):
    OCCLUSION = "occlusion"
    REQUEST = "request"


class RequestKind(enum.Enum):
    """Why an active-perception request was raised."""

    PERSON_DETECTION = (
        "person_detection"  # an abstained person detection (paper §Active Perception)
    )
    OTHER = "other"


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def _point(value: Sequence[float], what: str) -> tuple[float, float]:
    try:
        e, n = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise PlanningError(f"{what} must be an (east_m, north_m) pair, got {value!r}") from exc
    if not _finite(e, n):
        raise PlanningError(f"{what} must be finite, got {value!r}")
    return (e, n)


def _kinds(value: Iterable[RobotKind], what: str) -> frozenset[RobotKind]:
    out = frozenset(value)
    if not out or not all(isinstance(k, RobotKind) for k in out):
        raise PlanningError(f"{what} must be a non-empty set of RobotKind, got {value!r}")
    return out


@dataclass(frozen=True, kw_only=True)
class OcclusionTarget:
    """An occluded area the team must resolve, in the site's ENU frame.

    Parameters
    ----------
    occlusion_id
        Stable id from perception.
    footprint
        Ground footprint, ENU metres (shapely Polygon, non-empty, valid).
    centroid_en
        ``(east_m, north_m)`` the robots look at; ``None`` uses the footprint's centroid.
    label
        The certified platform label, or ``None`` when stage 1 abstained.
    prediction_set
        The calibrated set (stage 2) when abstained; informational for the planner
        (abstentions are dispatched to both robots whatever the set holds).
    priority
        Weight of serving it (> 0); with limited budgets high-priority nodes are kept.
    """

    occlusion_id: str
    footprint: Polygon
    centroid_en: tuple[float, float] | None = None
    label: PlatformLabel | None = None
    prediction_set: frozenset[PlatformLabel] = frozenset()
    priority: float = 1.0

    def __post_init__(self) -> None:
        what = f"occlusion {self.occlusion_id!r}"
        if not isinstance(self.footprint, Polygon) or self.footprint.is_empty:
            raise PlanningError(f"{what}: footprint must be a non-empty shapely Polygon")
        if not self.footprint.is_valid:
            raise PlanningError(
                f"{what}: footprint is not a valid polygon "
                f"({shapely.is_valid_reason(self.footprint)})"
            )
        c = self.footprint.centroid if self.centroid_en is None else self.centroid_en
        cen = (c.x, c.y) if isinstance(c, Point) else c
        object.__setattr__(self, "centroid_en", _point(cen, f"{what}: centroid_en"))
        if self.label is not None and not isinstance(self.label, PlatformLabel):
            raise PlanningError(
                f"{what}: label must be a PlatformLabel or None, got {self.label!r}"
            )
        object.__setattr__(self, "prediction_set", frozenset(self.prediction_set))
        if not _finite(self.priority) or self.priority <= 0:
            raise PlanningError(f"{what}: priority must be > 0, got {self.priority!r}")


@dataclass(frozen=True, kw_only=True)
class Request:
    """An active-perception request: "look at this point more closely".

    Parameters
    ----------
    request_id
        Stable id.
    point_en
        ``(east_m, north_m)`` of the thing to look at.
    kind
        Why it was raised; decides the default robot kinds.
    allowed_kinds
        Robot kinds that may serve it; ``None`` takes the default for ``kind`` from
        :class:`TaskOptions`.
    priority
        Weight of serving it (> 0).
    radius_m
        Size of the thing looked at (a person: ~0.5 m); ground viewpoints keep the
        standoff from this disc.
    looked_from_en
        ``(east_m, north_m)`` points it was already looked at from (earlier attempts);
        the ground viewpoint is then taken from another side where one is usable.
    """

    request_id: str
    point_en: tuple[float, float]
    kind: RequestKind = RequestKind.PERSON_DETECTION
    allowed_kinds: frozenset[RobotKind] | None = None
    priority: float = 1.0
    radius_m: float = 0.5
    looked_from_en: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        what = f"request {self.request_id!r}"
        object.__setattr__(self, "point_en", _point(self.point_en, f"{what}: point_en"))
        if self.allowed_kinds is not None:
            object.__setattr__(
                self, "allowed_kinds", _kinds(self.allowed_kinds, f"{what}: allowed_kinds")
            )
        if not _finite(self.priority) or self.priority <= 0:
            raise PlanningError(f"{what}: priority must be > 0, got {self.priority!r}")
        if not _finite(self.radius_m) or self.radius_m <= 0:
            raise PlanningError(f"{what}: radius_m must be > 0, got {self.radius_m!r}")
        object.__setattr__(
            self,
            "looked_from_en",
            tuple(
                _point(q, f"{what}: looked_from_en[{i}]") for i, q in enumerate(self.looked_from_en)
            ),
        )


@dataclass(frozen=True, kw_only=True)
class Robot:
    """One team member as the planner sees it (ENU metres, seconds).

    Parameters
    ----------
    robot_id
        Unique id (the mission file's ``robots[].id``).
    kind
        Aerial or ground.
    position_en
        Where it is now.
    speed_m_s
        Cruise speed; turns travel into time (budgets, makespan).
    cost_per_m
        Objective weight of a metre travelled; ``None``: the paper's 1 (aerial) or
        10 (ground).
    budget_s, budget_m
        Battery budget as route time (travel + service) or route length; ``None``: none.
    hold_s
        Hold at each viewpoint (an aerial sweep holds at each of its points).
    sweep_alt_m
        Aerial: sweep altitude relative to home.
    sweep_radius_m
        Aerial: fixed sweep radius; ``None`` sizes it from each footprint.
    sweep_points
        Aerial: viewpoints per sweep (the paper: 8).
    sweep_margin_m
        Aerial: added to the footprint's bounding radius when ``sweep_radius_m`` is None.
    standoff_m
        Ground: viewpoint distance from the footprint.
    body_radius_m
        Ground: obstacles are grown by this for paths and viewpoints.
    fence_margin_m
        Distance kept from the geofence boundary (aerial paths and viewpoints; ground
        robots keep ``body_radius_m``).
    return_to_en
        Where the route must end; ``None``: an open route (stays at its last stop).
    """

    robot_id: str
    kind: RobotKind
    position_en: tuple[float, float]
    speed_m_s: float
    cost_per_m: float | None = None
    budget_s: float | None = None
    budget_m: float | None = None
    hold_s: float = 1.0
    sweep_alt_m: float = 10.0
    sweep_radius_m: float | None = None
    sweep_points: int = 8
    sweep_margin_m: float = 3.0
    standoff_m: float = 2.0
    body_radius_m: float = 0.5
    fence_margin_m: float = 1.0
    return_to_en: tuple[float, float] | None = None
    _cost: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        what = f"robot {self.robot_id!r}"
        if not self.robot_id:
            raise PlanningError("robot_id must be a non-empty string")
        if not isinstance(self.kind, RobotKind):
            raise PlanningError(f"{what}: kind must be a RobotKind, got {self.kind!r}")
        object.__setattr__(self, "position_en", _point(self.position_en, f"{what}: position_en"))
        if self.return_to_en is not None:
            object.__setattr__(
                self, "return_to_en", _point(self.return_to_en, f"{what}: return_to_en")
            )
        positive = ("speed_m_s", "standoff_m", "sweep_margin_m")
        nonneg = ("hold_s", "body_radius_m", "fence_margin_m")
        optional_positive = ("cost_per_m", "budget_s", "budget_m", "sweep_radius_m")
        for name in positive:
            v = getattr(self, name)
            if not _finite(v) or v <= 0:
                raise PlanningError(f"{what}: {name} must be > 0, got {v!r}")
        for name in nonneg:
            v = getattr(self, name)
            if not _finite(v) or v < 0:
                raise PlanningError(f"{what}: {name} must be >= 0, got {v!r}")
        for name in optional_positive:
            v = getattr(self, name)
            if v is not None and (not _finite(v) or v <= 0):
                raise PlanningError(f"{what}: {name} must be > 0 or None, got {v!r}")
        if not _finite(self.sweep_alt_m):
            raise PlanningError(f"{what}: sweep_alt_m must be finite")
        if not isinstance(self.sweep_points, int) or self.sweep_points < 3:
            raise PlanningError(
                f"{what}: sweep_points must be an int >= 3, got {self.sweep_points}"
            )
        cost = default_cost_per_m(self.kind) if self.cost_per_m is None else self.cost_per_m
        object.__setattr__(self, "_cost", float(cost))

    @property
    def weight_per_m(self) -> float:
        """The objective weight of a metre (``cost_per_m`` or the kind's default)."""
        return self._cost


@dataclass(frozen=True, kw_only=True)
class TaskOptions:
    """Defaults for building tasks.

    Parameters
    ----------
    person_request_kinds
        Robot kinds that may serve a person-detection request (the paper: ground).
    other_request_kinds
        Robot kinds for other requests that do not say.
    """

    person_request_kinds: frozenset[RobotKind] = frozenset({RobotKind.GROUND})
    other_request_kinds: frozenset[RobotKind] = ALL_KINDS

    def __post_init__(self) -> None:
        for name in ("person_request_kinds", "other_request_kinds"):
            object.__setattr__(self, name, _kinds(getattr(self, name), name))


@dataclass(frozen=True, kw_only=True)
class Task:
    """A routing node: one visit one robot must make, and why.

    Parameters
    ----------
    task_id
        Stable id: ``occ-<id>`` / ``req-<id>``, with ``/aerial`` or ``/ground`` for the
        two nodes of a ``both`` or abstained occlusion.
    reason
        ``"occlusion:<id>"`` or ``"request:<id>"`` (copied to :class:`fleet.routes.Stop`).
    source
        What it came from.
    source_id
        The occlusion or request id.
    target_en
        The point looked at (occlusion centroid, request point), ENU metres.
    footprint
        What is looked at (the occlusion footprint; a disc for a request).
    allowed_kinds
        Robot kinds that may serve it.
    priority
        Weight of serving it (> 0).
    label
        The occlusion's certified label (``None``: abstained, or a request).
    abstained
        Whether the node exists because stage 1 abstained.
    looked_from_en
        Points the target was already looked at from (a request's earlier attempts):
        the ground viewpoint avoids repeating their sides.
    """

    task_id: str
    reason: str
    source: TaskSource
    source_id: str
    target_en: tuple[float, float]
    footprint: Polygon
    allowed_kinds: frozenset[RobotKind]
    priority: float = 1.0
    label: PlatformLabel | None = None
    abstained: bool = False
    looked_from_en: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        what = f"task {self.task_id!r}"
        if not self.task_id:
            raise PlanningError("task_id must be a non-empty string")
        object.__setattr__(self, "target_en", _point(self.target_en, f"{what}: target_en"))
        object.__setattr__(self, "allowed_kinds", _kinds(self.allowed_kinds, f"{what}: kinds"))
        if not isinstance(self.footprint, Polygon) or self.footprint.is_empty:
            raise PlanningError(f"{what}: footprint must be a non-empty Polygon")
        if not _finite(self.priority) or self.priority <= 0:
            raise PlanningError(f"{what}: priority must be > 0, got {self.priority!r}")

    def allows(self, robot: Robot) -> bool:
        """Whether ``robot``'s kind may serve this node."""
        return robot.kind in self.allowed_kinds


def _occlusion_tasks(o: OcclusionTarget) -> list[Task]:
    base = f"occ-{o.occlusion_id}"
    common = {
        "reason": f"occlusion:{o.occlusion_id}",
        "source": TaskSource.OCCLUSION,
        "source_id": o.occlusion_id,
        "target_en": o.centroid_en,
        "footprint": o.footprint,
        "priority": o.priority,
        "label": o.label,
        "abstained": o.label is None,
    }
    if o.label is PlatformLabel.GROUND:
        return [Task(task_id=base, allowed_kinds=frozenset({RobotKind.GROUND}), **common)]
    if o.label is PlatformLabel.EITHER:
        return [Task(task_id=base, allowed_kinds=ALL_KINDS, **common)]
    # BOTH, or abstained: an independent node in each kind's route.
    return [
        Task(task_id=f"{base}/{kind.value}", allowed_kinds=frozenset({kind}), **common)
        for kind in (RobotKind.AERIAL, RobotKind.GROUND)
    ]


def request_task_id(request_id: str) -> str:
    """The planner task id of a request (``req-<id>``)."""
    return f"req-{request_id}"


def _request_task(r: Request, options: TaskOptions) -> Task:
    if r.allowed_kinds is not None:
        kinds = r.allowed_kinds
    elif r.kind is RequestKind.PERSON_DETECTION:
        kinds = options.person_request_kinds
    else:
        kinds = options.other_request_kinds
    disc = Point(r.point_en).buffer(r.radius_m, quad_segs=4)
    return Task(
        task_id=request_task_id(r.request_id),
        reason=f"request:{r.request_id}",
        source=TaskSource.REQUEST,
        source_id=r.request_id,
        target_en=r.point_en,
        footprint=disc,  # type: ignore[arg-type]
        allowed_kinds=kinds,
        priority=r.priority,
        looked_from_en=r.looked_from_en,
    )


def build_tasks(
    occlusions: Iterable[OcclusionTarget] = (),
    requests: Iterable[Request] = (),
    *,
    options: TaskOptions | None = None,
) -> tuple[Task, ...]:
    """Routing nodes for occlusions and requests, in input order.

    Raises
    ------
    PlanningError
        If two occlusions (or two requests) share an id.
    """
    opts = TaskOptions() if options is None else options
    out: list[Task] = []
    seen: set[str] = set()
    for o in occlusions:
        if o.occlusion_id in seen:
            raise PlanningError(f"occlusion id {o.occlusion_id!r} appears twice")
        seen.add(o.occlusion_id)
        out.extend(_occlusion_tasks(o))
    seen_r: set[str] = set()
    for r in requests:
        if r.request_id in seen_r:
            raise PlanningError(f"request id {r.request_id!r} appears twice")
        seen_r.add(r.request_id)
        out.append(_request_task(r, opts))
    return tuple(out)
