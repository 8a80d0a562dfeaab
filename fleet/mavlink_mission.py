"""MAVLink mission items for the aerial robot: sweeps, validation, comparison.

An aerial :class:`~fleet.routes.RobotRoute` becomes an :class:`AerialMission`: a list of
:class:`MissionItem` whose fields are exactly those of MAVLink ``MISSION_ITEM_INT``
(integer latitude/longitude × 1e7, frame ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` for
positions), each remembering the task and viewpoint it serves so that the vehicle's
progress maps back to the plan. For every stop (one occlusion):

0. one ``NAV_WAYPOINT`` per corner of the stop's detour (``Stop.approach_en``: the
   planner's way around exclusion zones and tall obstacles), at the sweep altitude,
1. per sweep viewpoint, ``DO_SET_ROI_LOCATION`` at the stop's target (the occlusion
   centre), then a ``NAV_WAYPOINT``: hold time (param1), acceptance radius (param2),
   yaw = compass bearing from the viewpoint to the target (param4),
2. ``DO_SET_ROI_NONE``.

The ROI is repeated before every viewpoint so that every viewpoint is a place to
resume at: PX4 drops the ROI when a mission is replaced in flight, and a vehicle sent
to an item with ``MISSION_SET_CURRENT`` runs only the DO items from there on. Sent to
the ROI before a viewpoint, it points the camera at the right target again.

A ``NAV_TAKEOFF`` comes first when the vehicle starts on the ground, and the mission
ends as the mission file says (return to launch, loiter, land, or nothing).
``MAV_CMD_CONDITION_YAW`` is never emitted: PX4 rejects a whole upload containing it.

Everything here is pure: no sockets, no clocks, no files (``fleet.mission_plan`` reads
and writes QGroundControl ``.plan`` files). :func:`validate_mission` is the check that
runs before anything leaves the machine; :func:`compare_items` decides whether the
items read back from an autopilot are the ones that were sent, allowing for what PX4
does not store (documented per command in :data:`PX4_STORED_PARAMS`).

Missing values are ``None`` (``param4=None`` is the wire's NaN: "use the default").
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from coglance.errors import GeofenceViolation, PlanningError
from coglance.fleet.geo import Geofence, LocalFrame, bearing_deg
from coglance.fleet.routes import RobotRoute, Stop

__all__ = [
    "PX4_MISSION_COMMANDS",
    "PX4_STORED_PARAMS",
    "AerialMission",
    "EndAction",
    "ItemRole",
    "MavCmd",
    "MavFrame",
    "MissionItem",
    "MissionItemError",
    "MissionItemOutsideFence",
    "MissionLimits",
    "MissionRule",
    "MissionType",
    "SweepOptions",
    "build_aerial_mission",
    "compare_items",
    "fence_items",
    "renumbered",
    "stop_viewpoint_keys",
    "validate_mission",
    "viewpoint_key",
]

#: Latitude/longitude scale of MISSION_ITEM_INT ``x``/``y``.
LATLON_SCALE = 1e7
_INT32 = (-(2**31), 2**31 - 1)


class MavCmd(enum.IntEnum):
    """The MAV_CMD values this project emits or recognises."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_LOITER_TO_ALT = 31
    NAV_DELAY = 93
    CONDITION_YAW = 115
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_SET_ROI_LOCATION = 195
    DO_SET_ROI_NONE = 197
    DO_MOUNT_CONTROL = 205
    DO_GIMBAL_MANAGER_PITCHYAW = 1000
    IMAGE_START_CAPTURE = 2000
    IMAGE_STOP_CAPTURE = 2001
    NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
    NAV_FENCE_CIRCLE_INCLUSION = 5003
    NAV_FENCE_CIRCLE_EXCLUSION = 5004
    NAV_RALLY_POINT = 5100


class MavFrame(enum.IntEnum):
    """MAV_FRAME values of mission items."""

    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


class MissionType(enum.IntEnum):
    """MAV_MISSION_TYPE: which of the autopilot's three lists an item belongs to."""

    MISSION = 0
    FENCE = 1
    RALLY = 2


class ItemRole(enum.Enum):
    """What an item is for in a Co-GLANCE mission (not sent on the wire)."""

    TAKEOFF = "takeoff"
    ROI = "roi"
    SWEEP = "sweep"
    ROI_NONE = "roi_none"
    RETURN = "return"
    LOITER = "loiter"
    LAND = "land"
    WAYPOINT = "waypoint"
    FENCE = "fence"
    OTHER = "other"


class EndAction(enum.Enum):
    """How a mission ends after its last stop."""

    RETURN_TO_LAUNCH = "rtl"
    LOITER = "loiter"
    LAND = "land"
    NONE = "none"


#: Frames whose x/y are integer latitude/longitude (or float degrees in the non-INT
#: variant) and whose z is an altitude.
GLOBAL_FRAMES = frozenset(
    {
        MavFrame.GLOBAL,
        MavFrame.GLOBAL_RELATIVE_ALT,
        MavFrame.GLOBAL_INT,
        MavFrame.GLOBAL_RELATIVE_ALT_INT,
        MavFrame.GLOBAL_TERRAIN_ALT,
        MavFrame.GLOBAL_TERRAIN_ALT_INT,
    }
)
RELATIVE_FRAMES = frozenset({MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT})
#: Frames PX4 accepts for positional items (terrain frames are refused).
PX4_POSITION_FRAMES = frozenset(
    {
        MavFrame.GLOBAL,
        MavFrame.GLOBAL_RELATIVE_ALT,
        MavFrame.GLOBAL_INT,
        MavFrame.GLOBAL_RELATIVE_ALT_INT,
    }
)

#: Commands the vehicle flies to (their x/y/z is where the vehicle will be).
FLIGHT_COMMANDS = frozenset(
    {
        MavCmd.NAV_WAYPOINT,
        MavCmd.NAV_LOITER_UNLIM,
        MavCmd.NAV_LOITER_TIME,
        MavCmd.NAV_LAND,
        MavCmd.NAV_TAKEOFF,
        MavCmd.NAV_LOITER_TO_ALT,
    }
)

#: Commands PX4's mission feasibility check accepts in a mission (navigator
#: ``FeasibilityChecker::checkMissionItemValidity``); anything else — notably
#: ``CONDITION_YAW`` — makes PX4 refuse the upload or the mission.
PX4_MISSION_COMMANDS = frozenset(
    {
        16, 17, 19, 20, 21, 22, 31, 84, 85, 93,  # navigation
        4501, 42600, 211,  # condition gate, winch, gripper
        177, 178, 179, 183, 189,  # jump, change speed, set home, set servo, land start
        2003, 203, 204, 205, 1000, 1001,  # trigger, digicam, mount, gimbal manager
        2000, 2001, 2500, 2501, 200,  # image and video capture
        201, 195, 196, 197,  # regions of interest
        206, 214, 260, 530, 531, 532, 3000,  # camera triggering and modes, VTOL transition
    }
)  # fmt: skip

#: Which params (1-based) PX4 stores and returns on download, per command, for items
#: in a global frame (``MavlinkMissionManager::format_mavlink_mission_item``). Params
#: not listed come back as 0. Items in ``MAV_FRAME_MISSION`` keep params 1-4.
PX4_STORED_PARAMS: dict[int, frozenset[int]] = {
    MavCmd.NAV_WAYPOINT: frozenset({1, 2, 4}),
    MavCmd.NAV_LOITER_UNLIM: frozenset({3, 4}),
    MavCmd.NAV_LOITER_TIME: frozenset({1, 2, 3, 4}),
    MavCmd.NAV_LAND: frozenset({2, 4}),
    MavCmd.NAV_TAKEOFF: frozenset({4}),
    MavCmd.NAV_LOITER_TO_ALT: frozenset({1, 2, 4}),
    84: frozenset({4}),
    85: frozenset({4}),
    MavCmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION: frozenset({1}),
    MavCmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION: frozenset({1}),
    MavCmd.NAV_FENCE_CIRCLE_INCLUSION: frozenset({1}),
    MavCmd.NAV_FENCE_CIRCLE_EXCLUSION: frozenset({1}),
}
#: Params that are yaw angles in degrees (PX4 returns them wrapped to [0, 360)).
_YAW_PARAM = {
    MavCmd.NAV_WAYPOINT: 4,
    MavCmd.NAV_LOITER_UNLIM: 4,
    MavCmd.NAV_LAND: 4,
    MavCmd.NAV_TAKEOFF: 4,
    84: 4,
    85: 4,
}


def _opt_float(name: str, v: object) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise PlanningError(f"mission item {name} must be a number or None, got {v!r}")
    f = float(v)
    if math.isnan(f):
        return None
    if not math.isfinite(f):
        raise PlanningError(f"mission item {name} must be finite or None, got {v!r}")
    return f


@dataclass(frozen=True, kw_only=True)
class MissionItem:
    """One MAVLink ``MISSION_ITEM_INT`` plus the plan element it serves.

    Parameters
    ----------
    seq
        Position in its list, from 0.
    frame, command
        ``MAV_FRAME`` and ``MAV_CMD`` (plain ints so that any item read back from an
        autopilot or a ``.plan`` can be represented).
    current
        The wire's ``current`` flag.
    autocontinue
        Continue to the next item when this one is done.
    param1, param2, param3, param4
        Command parameters; ``None`` is the wire's NaN.
    x, y
        Latitude and longitude × 1e7 in a global frame (else the raw param5/param6).
    z
        Altitude in metres (relative to home in the ``*_RELATIVE_ALT*`` frames).
    mission_type
        ``MAV_MISSION_TYPE`` (0 mission, 1 fence, 2 rally).
    task_id, viewpoint_index
        The routing task and the index of the sweep viewpoint this item serves, or
        ``None``; not sent on the wire.
    role
        What the item is for (:class:`ItemRole`); not sent on the wire.
    """

    seq: int
    frame: int
    command: int
    current: bool = False
    autocontinue: bool = True
    param1: float | None = 0.0
    param2: float | None = 0.0
    param3: float | None = 0.0
    param4: float | None = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MissionType.MISSION
    task_id: str | None = None
    viewpoint_index: int | None = None
    role: ItemRole = ItemRole.OTHER

    def __post_init__(self) -> None:
        for name in ("seq", "frame", "command", "x", "y", "mission_type"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise PlanningError(f"mission item {name} must be an integer, got {v!r}")
        if not 0 <= self.seq <= 65535:
            raise PlanningError(f"mission item seq must be in [0, 65535], got {self.seq}")
        if not 0 <= self.frame <= 255:
            raise PlanningError(f"mission item frame must be in [0, 255], got {self.frame}")
        if not 0 <= self.command <= 65535:
            raise PlanningError(f"mission item command must be in [0, 65535], got {self.command}")
        for name in ("x", "y"):
            v = getattr(self, name)
            if not _INT32[0] <= v <= _INT32[1]:
                raise PlanningError(f"mission item {name}={v} does not fit an int32")
        for name in ("param1", "param2", "param3", "param4"):
            object.__setattr__(self, name, _opt_float(name, getattr(self, name)))
        z = _opt_float("z", self.z)
        if z is None:
            raise PlanningError("mission item z must be a finite number")
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "current", bool(self.current))
        object.__setattr__(self, "autocontinue", bool(self.autocontinue))
        if self.viewpoint_index is not None and self.viewpoint_index < 0:
            raise PlanningError(f"viewpoint_index must be >= 0, got {self.viewpoint_index}")

    @classmethod
    def from_wire(cls, msg: Any) -> MissionItem:
        """An item from anything with ``MISSION_ITEM_INT``'s attribute names (a MAVSDK
        ``mission_raw`` item, a pymavlink message, a simulated vehicle's stored item);
        NaN params become ``None``. No provenance."""
        return cls(
            seq=int(msg.seq),
            frame=int(msg.frame),
            command=int(msg.command),
            current=bool(getattr(msg, "current", 0)),
            autocontinue=bool(msg.autocontinue),
            param1=msg.param1,
            param2=msg.param2,
            param3=msg.param3,
            param4=msg.param4,
            x=int(msg.x),
            y=int(msg.y),
            z=msg.z,
            mission_type=int(getattr(msg, "mission_type", 0)),
        )

    # -- views ------------------------------------------------------------------------
    @property
    def params(self) -> tuple[float | None, float | None, float | None, float | None]:
        """``(param1, param2, param3, param4)``."""
        return (self.param1, self.param2, self.param3, self.param4)

    @property
    def wire_params(self) -> tuple[float, float, float, float]:
        """Params as sent on the wire (``None`` → NaN)."""
        return tuple(math.nan if p is None else p for p in self.params)  # type: ignore[return-value]

    @property
    def is_global(self) -> bool:
        """Whether ``x``/``y`` are a latitude/longitude."""
        return self.frame in GLOBAL_FRAMES

    @property
    def flies_to_position(self) -> bool:
        """Whether the vehicle flies to this item's position (waypoint, takeoff …)."""
        return self.is_global and self.command in FLIGHT_COMMANDS

    @property
    def lat_deg(self) -> float | None:
        return self.x / LATLON_SCALE if self.is_global else None

    @property
    def lon_deg(self) -> float | None:
        return self.y / LATLON_SCALE if self.is_global else None

    @property
    def command_name(self) -> str:
        try:
            return MavCmd(self.command).name
        except ValueError:
            return f"MAV_CMD {self.command}"

    def describe(self) -> str:
        """``item 5 (NAV_WAYPOINT, task 'occ-3' viewpoint 2)``: for error messages."""
        what = [self.command_name]
        if self.task_id is not None:
            t = f"task {self.task_id!r}"
            if self.viewpoint_index is not None:
                t += f" viewpoint {self.viewpoint_index}"
            what.append(t)
        return f"item {self.seq} ({', '.join(what)})"


def renumbered(items: Iterable[MissionItem], *, current: int = 0) -> tuple[MissionItem, ...]:
    """Items with ``seq`` = 0, 1, … and the ``current`` flag on item ``current`` only."""
    out = tuple(replace(it, seq=i, current=(i == current)) for i, it in enumerate(items))
    return out


@dataclass(frozen=True, kw_only=True)
class AerialMission:
    """An ordered mission for one aerial robot, with its provenance.

    Parameters
    ----------
    items
        Mission items (``mission_type`` 0), ``seq`` 0…n-1, exactly one ``current``.
    robot_id, revision
        Which robot and plan revision the mission realises.
    home_lat_deg, home_lon_deg, home_alt_amsl_m
        The planned home (QGroundControl's ``plannedHomePosition``), if known.
    """

    items: tuple[MissionItem, ...]
    robot_id: str = "uav"
    revision: int = 0
    home_lat_deg: float | None = None
    home_lon_deg: float | None = None
    home_alt_amsl_m: float | None = None
    _by_task: dict[tuple[str, int | None], int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        items = tuple(self.items)
        object.__setattr__(self, "items", items)
        for i, it in enumerate(items):
            if not isinstance(it, MissionItem):
                raise PlanningError(f"mission item {i} is not a MissionItem: {it!r}")
            if it.seq != i:
                raise PlanningError(
                    f"mission item at position {i} has seq {it.seq}; seq must be 0, 1, 2, … "
                    "(use renumbered())"
                )
            if it.mission_type != MissionType.MISSION:
                raise PlanningError(
                    f"{it.describe()} has mission_type {it.mission_type}; an aerial mission "
                    "holds mission items only (type 0)"
                )
        if items and sum(it.current for it in items) != 1:
            raise PlanningError(
                "exactly one mission item must be flagged current (MAVSDK refuses others); "
                f"found {sum(it.current for it in items)}"
            )
        index: dict[tuple[str, int | None], int] = {}
        for it in items:
            if it.task_id is not None:
                index.setdefault((it.task_id, it.viewpoint_index), it.seq)
        object.__setattr__(self, "_by_task", index)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, seq: int) -> MissionItem:
        return self.items[seq]

    @property
    def task_ids(self) -> tuple[str, ...]:
        """Tasks served, in flying order."""
        seen: dict[str, None] = {}
        for it in self.items:
            if it.task_id is not None:
                seen.setdefault(it.task_id)
        return tuple(seen)

    @property
    def reported_indices(self) -> tuple[int, ...]:
        """Indices of the items an autopilot reports as reached (not DO items)."""
        return tuple(
            it.seq
            for it in self.items
            if it.command in FLIGHT_COMMANDS or it.command == MavCmd.NAV_RETURN_TO_LAUNCH
        )

    def first_flown(self, index: int) -> int:
        """The item a vehicle sent to ``index`` reports as current: ``index`` itself for
        a position item; for a DO item (ROI …), which PX4 runs at once, the first position
        item after it, or the mission's last item when none follows."""
        nxt = next((s for s in self.reported_indices if s >= index), None)
        return len(self.items) - 1 if nxt is None else nxt

    def sweep_index(self, key: tuple[str, int, int]) -> int | None:
        """The index of the sweep viewpoint ``key`` (see :func:`viewpoint_key`), if any."""
        for it in self.items:
            if it.role is ItemRole.SWEEP and viewpoint_key(it) == key:
                return it.seq
        return None

    def index_of(self, task_id: str, viewpoint_index: int | None = None) -> int:
        """The item index that starts ``task_id`` (its first detour corner, else its ROI),
        or that flies a viewpoint.

        Raises
        ------
        KeyError
            If the mission does not serve that task/viewpoint.
        """
        key = (task_id, viewpoint_index)
        if key not in self._by_task:
            raise KeyError(f"mission does not serve task {task_id!r} viewpoint {viewpoint_index}")
        return self._by_task[key]

    def served_by(self, seq: int) -> tuple[str | None, int | None]:
        """``(task_id, viewpoint_index)`` of item ``seq``."""
        it = self.items[seq]
        return it.task_id, it.viewpoint_index


# ---------------------------------------------------------------------------------
# route → items


@dataclass(frozen=True, kw_only=True)
class SweepOptions:
    """How a route becomes items.

    Parameters
    ----------
    acceptance_radius_m
        Waypoint acceptance radius (param2), metres.
    end_action
        What follows the last stop.
    takeoff_alt_m
        Takeoff altitude relative to home; ``None`` = the first viewpoint's altitude.
    roi_alt_m
        Altitude of the region of interest relative to home (the ground: 0).
    """

    acceptance_radius_m: float = 1.0
    end_action: EndAction = EndAction.RETURN_TO_LAUNCH
    takeoff_alt_m: float | None = None
    roi_alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not self.acceptance_radius_m > 0:
            raise PlanningError(f"acceptance_radius_m must be > 0, got {self.acceptance_radius_m}")
        if self.takeoff_alt_m is not None and not self.takeoff_alt_m > 0:
            raise PlanningError(f"takeoff_alt_m must be > 0, got {self.takeoff_alt_m}")


def _latlon_int(frame: LocalFrame, e_m: float, n_m: float) -> tuple[int, int]:
    lat, lon, _ = frame.to_wgs84(e_m, n_m)
    return round(lat * LATLON_SCALE), round(lon * LATLON_SCALE)


def viewpoint_key(item: MissionItem) -> tuple[str, int, int] | None:
    """``(task_id, x, y)`` of a sweep viewpoint item: the same viewpoint in every
    revision of a plan (a re-plan may start a sweep at another viewpoint, so the
    item's ``viewpoint_index`` within its stop is not), ``None`` for other items."""
    if item.role is not ItemRole.SWEEP or item.task_id is None:
        return None
    return (item.task_id, item.x, item.y)


def stop_viewpoint_keys(stop: Stop, frame: LocalFrame) -> list[tuple[str, int, int]]:
    """:func:`viewpoint_key` of each of an aerial stop's viewpoints, in order."""
    return [(stop.task_id, *_latlon_int(frame, vp.e_m, vp.n_m)) for vp in stop.viewpoints]


def build_aerial_mission(
    route: RobotRoute,
    frame: LocalFrame,
    *,
    options: SweepOptions | None = None,
    takeoff_from_en: Sequence[float] | None = None,
) -> AerialMission:
    """Turn an aerial route into mission items (see the module docstring for the shape).

    Parameters
    ----------
    route
        An ``"aerial"`` route; each stop's viewpoints are flown in order with the
        camera on the stop's target.
    frame
        The site frame of the route's ENU coordinates; altitudes are relative to home.
    options
        Acceptance radius, end action, takeoff altitude.
    takeoff_from_en
        ``(east_m, north_m)`` of the vehicle on the ground: a ``NAV_TAKEOFF`` there comes
        first. ``None`` when the vehicle is already flying (a re-plan).

    Returns
    -------
    AerialMission
        Items with ``seq`` from 0 and item 0 flagged current.

    Raises
    ------
    PlanningError
        For a ground route, or a route with no stops and no takeoff.
    """
    opts = options or SweepOptions()
    if route.kind != "aerial":
        raise PlanningError(f"route of {route.robot_id!r} is a {route.kind} route, not aerial")
    items: list[MissionItem] = []
    rel = MavFrame.GLOBAL_RELATIVE_ALT_INT
    if takeoff_from_en is not None:
        first_alt = route.stops[0].viewpoints[0].alt_m if route.stops else None
        alt = opts.takeoff_alt_m if opts.takeoff_alt_m is not None else first_alt
        if alt is None:
            raise PlanningError("takeoff needs takeoff_alt_m when the route has no stops")
        x, y = _latlon_int(frame, float(takeoff_from_en[0]), float(takeoff_from_en[1]))
        items.append(
            MissionItem(
                seq=0, frame=rel, command=MavCmd.NAV_TAKEOFF, param4=None, x=x, y=y, z=alt,
                role=ItemRole.TAKEOFF,
            )
        )  # fmt: skip
    last_vp = None
    for stop in route.stops:
        # Detour corners around exclusion zones / tall obstacles come first, at the
        # sweep altitude; they belong to the stop (index_of(task) is the first of them).
        for e_m, n_m in stop.approach_en:
            x, y = _latlon_int(frame, e_m, n_m)
            items.append(
                MissionItem(
                    seq=0, frame=rel, command=MavCmd.NAV_WAYPOINT, param1=0.0,
                    param2=opts.acceptance_radius_m, param3=0.0, param4=None,
                    x=x, y=y, z=stop.viewpoints[0].alt_m, task_id=stop.task_id,
                    role=ItemRole.WAYPOINT,
                )
            )  # fmt: skip
        tx, ty = _latlon_int(frame, stop.target_e_m, stop.target_n_m)
        for k, vp in enumerate(stop.viewpoints):
            items.append(
                MissionItem(
                    seq=0, frame=rel, command=MavCmd.DO_SET_ROI_LOCATION, x=tx, y=ty,
                    z=opts.roi_alt_m, task_id=stop.task_id, role=ItemRole.ROI,
                )
            )  # fmt: skip
            x, y = _latlon_int(frame, vp.e_m, vp.n_m)
            if (vp.e_m, vp.n_m) == stop.target_en:
                yaw: float | None = None  # straight above the target: no bearing
            else:
                yaw = bearing_deg(vp.en, stop.target_en)
            items.append(
                MissionItem(
                    seq=0, frame=rel, command=MavCmd.NAV_WAYPOINT, param1=vp.hold_s,
                    param2=opts.acceptance_radius_m, param3=0.0, param4=yaw,
                    x=x, y=y, z=vp.alt_m, task_id=stop.task_id, viewpoint_index=k,
                    role=ItemRole.SWEEP,
                )
            )  # fmt: skip
            last_vp = vp
        items.append(
            MissionItem(
                seq=0, frame=MavFrame.MISSION, command=MavCmd.DO_SET_ROI_NONE,
                task_id=stop.task_id, role=ItemRole.ROI_NONE,
            )
        )  # fmt: skip
    if opts.end_action is EndAction.RETURN_TO_LAUNCH:
        items.append(
            MissionItem(
                seq=0, frame=MavFrame.MISSION, command=MavCmd.NAV_RETURN_TO_LAUNCH,
                role=ItemRole.RETURN,
            )
        )  # fmt: skip
    elif opts.end_action in (EndAction.LOITER, EndAction.LAND) and last_vp is not None:
        x, y = _latlon_int(frame, last_vp.e_m, last_vp.n_m)
        if opts.end_action is EndAction.LOITER:
            items.append(
                MissionItem(
                    seq=0, frame=rel, command=MavCmd.NAV_LOITER_UNLIM, param4=None,
                    x=x, y=y, z=last_vp.alt_m, role=ItemRole.LOITER,
                )
            )  # fmt: skip
        else:
            items.append(
                MissionItem(
                    seq=0, frame=rel, command=MavCmd.NAV_LAND, param4=None, x=x, y=y, z=0.0,
                    role=ItemRole.LAND,
                )
            )  # fmt: skip
    if not items:
        raise PlanningError(f"route of {route.robot_id!r} has no stops: nothing to fly")
    lat0, lon0, _ = frame.to_wgs84(0.0, 0.0)
    return AerialMission(
        items=renumbered(items),
        robot_id=route.robot_id,
        revision=route.revision,
        home_lat_deg=float(lat0),
        home_lon_deg=float(lon0),
        home_alt_amsl_m=frame.origin_alt_m,
    )


def fence_items(fence: Geofence, frame: LocalFrame) -> tuple[MissionItem, ...]:
    """A geofence as MAVLink fence items (``mission_type`` 1), as PX4 stores them.

    Inclusion/exclusion polygons become runs of ``NAV_FENCE_POLYGON_VERTEX_*`` (param1 =
    vertex count, one item per vertex); circles become ``NAV_FENCE_CIRCLE_*`` (param1 =
    radius in metres). Frame ``MAV_FRAME_GLOBAL_INT``. Altitude limits are not part of
    MAVLink fence items (PX4 takes them from parameters) and are not included.
    """
    items: list[MissionItem] = []
    gi = MavFrame.GLOBAL_INT
    for cmd, polys in (
        (MavCmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, fence.inclusion_polygons),
        (MavCmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION, fence.exclusion_polygons),
    ):
        for poly in polys:
            coords = list(poly.exterior.coords)[:-1]
            for e, n in coords:
                x, y = _latlon_int(frame, e, n)
                items.append(
                    MissionItem(
                        seq=0, frame=gi, command=cmd, param1=float(len(coords)), x=x, y=y,
                        mission_type=MissionType.FENCE, role=ItemRole.FENCE, autocontinue=False,
                    )
                )  # fmt: skip
    for cmd, circles in (
        (MavCmd.NAV_FENCE_CIRCLE_INCLUSION, fence.inclusion_circles),
        (MavCmd.NAV_FENCE_CIRCLE_EXCLUSION, fence.exclusion_circles),
    ):
        for c in circles:
            x, y = _latlon_int(frame, c.center_e_m, c.center_n_m)
            items.append(
                MissionItem(
                    seq=0, frame=gi, command=cmd, param1=c.radius_m, x=x, y=y,
                    mission_type=MissionType.FENCE, role=ItemRole.FENCE, autocontinue=False,
                )
            )  # fmt: skip
    return renumbered(items)


# ---------------------------------------------------------------------------------
# validation before upload


class MissionRule(enum.Enum):
    """The rules :func:`validate_mission` enforces."""

    ITEM_COUNT = "item count"
    COMMAND = "supported command"
    FRAME = "supported frame"
    INSIDE_FENCE = "inside the geofence"
    LEG_INSIDE_FENCE = "leg inside the geofence"
    ALTITUDE = "altitude limits"
    TAKEOFF_ALTITUDE = "takeoff altitude"


class MissionItemError(PlanningError):
    """A mission item breaks a rule; names the item, its task and the rule.

    Attributes
    ----------
    item_index
        The item's ``seq`` (``None`` for a rule about the whole mission).
    task_id
        The task the item serves, or ``None``.
    rule
        The :class:`MissionRule` broken.
    """

    def __init__(
        self, message: str, *, item_index: int | None, task_id: str | None, rule: MissionRule
    ) -> None:
        self.item_index = item_index
        self.task_id = task_id
        self.rule = rule
        super().__init__(message)


class MissionItemOutsideFence(MissionItemError, GeofenceViolation):
    """A positional mission item (or the leg to it) leaves the geofence."""


@dataclass(frozen=True, kw_only=True)
class MissionLimits:
    """Limits checked before upload.

    Parameters
    ----------
    max_items
        Most items the autopilot takes (PX4 on NuttX stores 2000; SITL 10000).
    min_alt_m, max_alt_m
        Altitude band for positional items other than takeoff/land, relative to home.
    min_takeoff_alt_m
        PX4 rejects a takeoff lower than its acceptance radius + 1 m (2 m + 1 m).
    """

    max_items: int = 2000
    min_alt_m: float = 2.0
    max_alt_m: float = 120.0
    min_takeoff_alt_m: float = 3.0

    def __post_init__(self) -> None:
        if self.max_items < 1:
            raise PlanningError(f"max_items must be >= 1, got {self.max_items}")
        if not self.min_alt_m < self.max_alt_m:
            raise PlanningError(
                f"min_alt_m ({self.min_alt_m}) must be below max_alt_m ({self.max_alt_m})"
            )


def _fail(it: MissionItem, rule: MissionRule, why: str, cls: type[MissionItemError]) -> None:
    raise cls(
        f"{it.describe()} breaks rule '{rule.value}': {why}",
        item_index=it.seq,
        task_id=it.task_id,
        rule=rule,
    )


def validate_mission(
    mission: AerialMission,
    *,
    fence: Geofence,
    frame: LocalFrame,
    limits: MissionLimits | None = None,
) -> None:
    """Check a mission before it leaves the machine.

    Rules: item count ≤ ``limits.max_items``; only commands PX4 flies
    (:data:`PX4_MISSION_COMMANDS`, so never ``CONDITION_YAW``); positional items in a
    global non-terrain frame; every item the vehicle flies to inside the fence (PX4
    semantics: inside every inclusion shape, outside every exclusion) and every leg
    between them too; altitudes within ``limits`` and the fence's own band; a takeoff
    high enough for PX4.

    Raises
    ------
    MissionItemError
        Naming the item index, its task and the rule broken.
    MissionItemOutsideFence
        (a :class:`~coglance.errors.GeofenceViolation` too) for the fence rules.
    """
    lim = limits or MissionLimits()
    if len(mission) > lim.max_items:
        raise MissionItemError(
            f"mission has {len(mission)} items; the autopilot takes at most {lim.max_items} "
            f"(rule '{MissionRule.ITEM_COUNT.value}')",
            item_index=None,
            task_id=None,
            rule=MissionRule.ITEM_COUNT,
        )
    lo = lim.min_alt_m if fence.min_alt_m is None else max(lim.min_alt_m, fence.min_alt_m)
    hi = lim.max_alt_m if fence.max_alt_m is None else min(lim.max_alt_m, fence.max_alt_m)
    home_amsl = frame.origin_alt_m
    prev: tuple[float, float] | None = None
    for it in mission.items:
        if it.command not in PX4_MISSION_COMMANDS:
            hint = (
                "; point the camera with the waypoint's yaw (param4) or an ROI instead"
                if it.command == MavCmd.CONDITION_YAW
                else ""
            )
            _fail(
                it,
                MissionRule.COMMAND,
                f"PX4 does not fly {it.command_name} in a mission{hint}",
                MissionItemError,
            )
        if it.command in FLIGHT_COMMANDS or it.command == MavCmd.DO_SET_ROI_LOCATION:
            if it.frame not in PX4_POSITION_FRAMES:
                _fail(
                    it,
                    MissionRule.FRAME,
                    f"frame {it.frame} is not supported for positions; use "
                    f"MAV_FRAME_GLOBAL_RELATIVE_ALT_INT ({int(MavFrame.GLOBAL_RELATIVE_ALT_INT)})"
                    " (terrain and local frames are refused by PX4)",
                    MissionItemError,
                )
            lat, lon = it.x / LATLON_SCALE, it.y / LATLON_SCALE
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                _fail(
                    it,
                    MissionRule.FRAME,
                    f"latitude {lat} / longitude {lon} out of range",
                    MissionItemError,
                )
        if not it.flies_to_position:
            continue
        e, n = frame.to_en(it.x / LATLON_SCALE, it.y / LATLON_SCALE)
        alt = it.z if it.frame in RELATIVE_FRAMES else it.z - home_amsl
        if it.command == MavCmd.NAV_TAKEOFF:
            if alt < lim.min_takeoff_alt_m:
                _fail(
                    it,
                    MissionRule.TAKEOFF_ALTITUDE,
                    f"takeoff altitude {alt:.1f} m is below {lim.min_takeoff_alt_m:.1f} m "
                    "(PX4 needs its acceptance radius + 1 m)",
                    MissionItemError,
                )
        elif it.command != MavCmd.NAV_LAND and not lo <= alt <= hi:
            _fail(
                it,
                MissionRule.ALTITUDE,
                f"altitude {alt:.1f} m is outside [{lo:g}, {hi:g}] m above home",
                MissionItemError,
            )
        if not fence.contains((e, n)):
            d = -fence.distance_to_boundary((e, n))
            _fail(
                it,
                MissionRule.INSIDE_FENCE,
                f"position ({e:.1f} E, {n:.1f} N) is {d:.1f} m outside the geofence",
                MissionItemOutsideFence,
            )
        if prev is not None and not fence.contains_segment(prev, (e, n)):
            _fail(
                it,
                MissionRule.LEG_INSIDE_FENCE,
                f"the straight leg from ({prev[0]:.1f} E, {prev[1]:.1f} N) to "
                f"({e:.1f} E, {n:.1f} N) leaves the geofence",
                MissionItemOutsideFence,
            )
        prev = (e, n)


# ---------------------------------------------------------------------------------
# comparing what was sent with what came back


def _same(a: float | None, b: float | None, tol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= tol * max(1.0, abs(a))


def _same_angle(a: float | None, b: float | None, tol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    d = (a - b) % 360.0
    return min(d, 360.0 - d) <= tol * 360.0


_INT_FRAME = {
    MavFrame.GLOBAL: MavFrame.GLOBAL_INT,
    MavFrame.GLOBAL_RELATIVE_ALT: MavFrame.GLOBAL_RELATIVE_ALT_INT,
    MavFrame.GLOBAL_TERRAIN_ALT: MavFrame.GLOBAL_TERRAIN_ALT_INT,
}


def _frame_key(frame: int) -> int:
    return int(_INT_FRAME.get(frame, frame))  # type: ignore[call-overload]


def compare_items(
    sent: Sequence[MissionItem], got: Sequence[MissionItem], *, tol: float = 1e-4
) -> list[str]:
    """Differences between items sent and items read back; empty when they match.

    Integers (command, frame, autocontinue, x, y, type) must be equal (a float frame
    and its INT variant count as equal). Floats must agree to ``tol`` (relative,
    single-precision wire). Allowed for PX4: a param it does not store for that
    command (:data:`PX4_STORED_PARAMS`) may come back as 0, and a yaw param may come
    back wrapped to [0, 360). The ``current`` flag is not compared (PX4 reports its
    own current item there).

    Returns
    -------
    list of str
        One line per differing item, naming the item and the field.
    """
    out: list[str] = []
    if len(sent) != len(got):
        out.append(f"{len(sent)} items sent but {len(got)} read back")
    for a, b in zip(sent, got, strict=False):
        diffs: list[str] = []
        for name in ("command", "autocontinue", "x", "y", "mission_type"):
            if getattr(a, name) != getattr(b, name):
                diffs.append(f"{name} {getattr(a, name)!r} != {getattr(b, name)!r}")
        if _frame_key(a.frame) != _frame_key(b.frame):
            diffs.append(f"frame {a.frame} != {b.frame}")
        if not _same(a.z, b.z, tol):
            diffs.append(f"z {a.z!r} != {b.z!r}")
        stored = PX4_STORED_PARAMS.get(a.command) if a.is_global else None
        yaw_i = _YAW_PARAM.get(a.command) if a.is_global else None
        for i, (pa, pb) in enumerate(zip(a.params, b.params, strict=True), start=1):
            if _same(pa, pb, tol):
                continue
            if i == yaw_i and _same_angle(pa, pb, tol):
                continue
            if stored is not None and i not in stored and pb == 0.0:
                continue
            if a.is_global and a.command not in PX4_STORED_PARAMS and pb == 0.0:
                continue  # e.g. DO_SET_ROI_LOCATION in a global frame: PX4 keeps no params
            diffs.append(f"param{i} {pa!r} != {pb!r}")
        if diffs:
            out.append(f"{a.describe()}: " + "; ".join(diffs))
    return out
