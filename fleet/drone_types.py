"""What the mission controller sees of the aerial robot: the drone-link interface.

:class:`DroneLink` is a small ``typing.Protocol``; :class:`fleet.drone.MavsdkDroneLink`
implements it on MAVSDK for PX4 (real, SITL or :mod:`sim.px4`). The telemetry samples,
options and the error raised for a refused command live here so that the controller
and tests depend on the interface, not on MAVSDK. Everything here is pure.

Conventions: WGS84 degrees, altitudes AMSL (``alt_amsl_m``) or relative to home
(``alt_rel_m``), ENU metres in the site frame (``e_m``/``n_m``/``u_m``), compass
degrees for yaw, negative pitch is down, monotonic seconds for receive times.
"""

from __future__ import annotations

import enum
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from coglance.errors import LinkError
from coglance.fleet.geo import Geofence, LocalFrame
from coglance.fleet.mavlink_mission import AerialMission

__all__ = [
    "AttitudeSample",
    "BatterySample",
    "CameraPose",
    "CommandRejected",
    "DroneLink",
    "FlightMode",
    "LandedState",
    "LinkOptions",
    "MissionProgress",
    "MissionStatus",
    "PositionSample",
    "ReplaceReport",
    "StatusText",
    "UploadReport",
]


class FlightMode(enum.Enum):
    """Flight modes as MAVSDK names them (PX4's modes)."""

    UNKNOWN = "unknown"
    READY = "ready"
    TAKEOFF = "takeoff"
    HOLD = "hold"
    MISSION = "mission"
    RETURN_TO_LAUNCH = "return_to_launch"
    LAND = "land"
    OFFBOARD = "offboard"
    FOLLOW_ME = "follow_me"
    MANUAL = "manual"
    ALTCTL = "altctl"
    POSCTL = "posctl"
    ACRO = "acro"
    STABILIZED = "stabilized"
    RATTITUDE = "rattitude"


class LandedState(enum.Enum):
    UNKNOWN = "unknown"
    ON_GROUND = "on_ground"
    IN_AIR = "in_air"
    TAKING_OFF = "taking_off"
    LANDING = "landing"


class MissionStatus(enum.IntEnum):
    """``MISSION_CURRENT.mission_state``."""

    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


@dataclass(frozen=True, kw_only=True)
class PositionSample:
    """Vehicle position: WGS84 and, when the link has a site frame, ENU metres in it."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float
    e_m: float | None = None
    n_m: float | None = None
    u_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class AttitudeSample:
    """Body attitude, degrees; yaw is the compass heading in ``[0, 360)``."""

    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass(frozen=True, kw_only=True)
class CameraPose:
    """Where the camera is and where it looks (yaw with the body, fixed gimbal pitch)."""

    position: PositionSample
    yaw_deg: float
    pitch_deg: float


@dataclass(frozen=True, kw_only=True)
class BatterySample:
    voltage_v: float | None
    remaining: float | None  # fraction, [0, 1]
    current_a: float | None


@dataclass(frozen=True, kw_only=True)
class StatusText:
    severity: str
    text: str
    time_s: float  # monotonic receive time


@dataclass(frozen=True, kw_only=True)
class MissionProgress:
    """The vehicle's mission progress, mapped to the plan.

    ``current_seq`` is the item the vehicle flies to (``MISSION_CURRENT.seq``) in the
    mission whose checksum is ``mission_id``; ``reached_seq`` the last item of *that*
    mission the vehicle has passed, or ``None``: the index before the current one when
    the vehicle moved on by itself (not when it was sent there by
    ``MISSION_SET_CURRENT`` or an upload's ``current`` flag), every item once the
    mission is complete. It is derived from ``MISSION_CURRENT``, which names its
    mission; PX4's ``MISSION_ITEM_REACHED`` does not (it keeps repeating the previous
    mission's last item after an in-flight replacement, and reports one item per
    navigator cycle, a DO item run behind a waypoint instead of the waypoint).
    ``task_id`` and ``viewpoint_index`` are what the current item serves.
    """

    current_seq: int
    total: int | None
    status: MissionStatus
    mission_id: int
    reached_seq: int | None
    task_id: str | None
    viewpoint_index: int | None


@dataclass(frozen=True, kw_only=True)
class ReplaceReport:
    """What an in-flight replacement did.

    ``intended_index`` is the item the upload flagged current; ``continued_index`` the
    item the vehicle was left flying: the first position item at or after the intended
    one, or further on when the vehicle flew items of the old mission while the upload
    ran (the new mission's copies of them are skipped with ``MISSION_SET_CURRENT``,
    ``corrected``); ``first_reported_index`` what the vehicle reported first for the new
    mission.
    """

    upload: UploadReport
    intended_index: int
    continued_index: int
    first_reported_index: int
    corrected: bool

    @property
    def mission_id(self) -> int:
        return self.upload.mission_id


@dataclass(frozen=True, kw_only=True)
class UploadReport:
    """What an upload took."""

    mission_id: int
    items: int
    attempts: int
    upload_s: float
    verify_s: float
    valid_s: float


@dataclass(frozen=True, kw_only=True)
class LinkOptions:
    """Timeouts and retries (seconds).

    Parameters
    ----------
    command_timeout_s
        Longest wait for a command's ack (MAVSDK retransmits meanwhile).
    transfer_timeout_s
        Longest wait for one upload or download attempt.
    upload_attempts
        Attempts for a transfer that fails transiently.
    valid_timeout_s
        Longest wait for the vehicle to report an uploaded mission valid.
    settle_s
        A ``MISSION_CURRENT`` counts only if received this long after the ack (PX4
        checks ~0.1 s after acknowledging and reports the old verdict until then).
    camera_pitch_deg
        Gimbal pitch reported in :class:`CameraPose` (the mission's camera pitch).
    transfer
        ``"robust"`` (default): the loss-tolerant client of :mod:`fleet.mission_transfer`
        over ``mavlink_direct``; ``"mission_raw"``: MAVSDK's own transfer (fine on a
        clean link, gives up on a lossy one).
    """

    command_timeout_s: float = 10.0
    transfer_timeout_s: float = 60.0
    upload_attempts: int = 6
    valid_timeout_s: float = 15.0
    settle_s: float = 0.5
    camera_pitch_deg: float = -45.0
    transfer: str = "robust"

    def __post_init__(self) -> None:
        if self.transfer not in ("robust", "mission_raw"):
            raise LinkError(f"transfer must be 'robust' or 'mission_raw', got {self.transfer!r}")


class CommandRejected(LinkError):
    """The vehicle refused a command; ``result`` is the MAVLink/MAVSDK result name."""

    def __init__(self, message: str, *, command: str, result: str) -> None:
        self.command = command
        self.result = result
        super().__init__(message)


@runtime_checkable
class DroneLink(Protocol):
    """What the mission controller needs from the aerial robot."""

    async def connect(self, url: str, *, timeout_s: float = 10.0) -> None: ...
    async def wait_healthy(self, *, timeout_s: float = 30.0) -> None: ...
    async def upload_geofence(self, fence: Geofence, frame: LocalFrame) -> None: ...
    async def upload_mission(self, mission: AerialMission) -> UploadReport: ...
    async def arm(self) -> None: ...
    async def disarm(self) -> None: ...
    async def takeoff(self, alt_rel_m: float) -> None: ...
    async def start_mission(self, first_index: int = 0) -> None: ...
    async def hold(self) -> None: ...
    async def resume(self) -> None: ...
    async def return_to_launch(self) -> None: ...
    async def land(self) -> None: ...
    async def set_current(self, index: int) -> None: ...
    async def replace_in_flight(self, mission: AerialMission, next_index: int) -> ReplaceReport: ...
    async def clock_rate(self, *, sample_s: float = 2.0) -> float: ...
    def vehicle_times(self) -> AsyncIterator[tuple[float, float]]: ...
    def positions(self) -> AsyncIterator[PositionSample]: ...
    def attitudes(self) -> AsyncIterator[AttitudeSample]: ...
    def camera_poses(self) -> AsyncIterator[CameraPose]: ...
    def flight_modes(self) -> AsyncIterator[FlightMode]: ...
    def armed(self) -> AsyncIterator[bool]: ...
    def landed_states(self) -> AsyncIterator[LandedState]: ...
    def battery(self) -> AsyncIterator[BatterySample]: ...
    def mission_progress(self) -> AsyncIterator[MissionProgress]: ...
    def status_texts(self) -> AsyncIterator[StatusText]: ...
    async def close(self) -> None: ...
