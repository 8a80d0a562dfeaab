"""What the controller knows of the drone right now, from its telemetry streams.

:class:`DroneWatch` consumes the drone link's async streams in the background (camera
pose, mission progress, flight mode, landed state, status texts) and keeps the latest
of each; :meth:`DroneWatch.check` turns what they show into faults — a link silent for
too long, a position outside the fence, the vehicle leaving its mission by itself (a
battery failsafe) — and :meth:`DroneWatch.newly_reached` turns mission progress into
the items reached since the last look.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable
from typing import Any

from coglance.clock import Clock
from coglance.fleet.drone_types import CameraPose as DroneCameraPose
from coglance.fleet.drone_types import (
    DroneLink,
    FlightMode,
    LandedState,
    MissionProgress,
    MissionStatus,
)
from coglance.fleet.geo import Geofence
from coglance.fleet.mavlink_mission import AerialMission, ItemRole
from coglance.mission.controller import Abort, Trigger
from coglance.mission.events import EventLog
from coglance.mission.pacing import VehiclePacer

__all__ = ["DroneWatch"]


class DroneWatch:
    """Latest drone telemetry and the faults it shows.

    Parameters
    ----------
    drone
        The connected link.
    robot_id
        For messages.
    fence
        The geofence (a position beyond it by ``fence_margin_m`` is a breach).
    events
        The run's event log (flight modes and vehicle texts are logged).
    clock
        Mission time (the recorded track) and wall time (silences, waits).
    timeout_s
        No pose for this long (wall time) is a lost link.
    fence_margin_m
        Tolerance outside the fence before it counts as a breach.
    """

    def __init__(
        self,
        drone: DroneLink,
        *,
        robot_id: str,
        fence: Geofence,
        events: EventLog,
        clock: Clock,
        timeout_s: float,
        fence_margin_m: float,
    ) -> None:
        self.drone = drone
        self.robot_id = robot_id
        self.fence = fence
        self.events = events
        self.clock = clock
        self.timeout_s = timeout_s
        self.fence_margin_m = fence_margin_m
        self.pose: DroneCameraPose | None = None
        self.pose_wall: float | None = None
        self.progress: MissionProgress | None = None
        self.landed = LandedState.UNKNOWN
        self.mode = FlightMode.UNKNOWN
        #: Set while the drone should be flying a mission of ours (a self-chosen RTL
        #: or landing meanwhile is a fault).
        self.flying_mission = False
        self.track: list[tuple[float, float, float]] = []
        self.mission: AerialMission | None = None
        #: The checksum of :attr:`mission` on the vehicle (``None``: not known).
        self.mission_id: int | None = None
        #: The latest progress of each mission the vehicle reported (by checksum).
        self._by_mission: dict[int, MissionProgress] = {}
        self._reached_done = -1
        self._tasks: list[asyncio.Task[Any]] = []
        #: The first position beyond the fence the telemetry showed, and by how far:
        #: kept until :meth:`check` reports it, so a breach the vehicle flies back from
        #: while the controller is busy (re-planning, uploading) is not missed.
        self._breach: tuple[tuple[float, float], float] | None = None

    # -- streams ----------------------------------------------------------------------
    async def _poses(self) -> None:
        async for p in self.drone.camera_poses():
            self.pose = p
            self.pose_wall = self.clock.wall()
            pos = p.position
            if pos.e_m is not None and pos.n_m is not None:
                en = (pos.e_m, pos.n_m)
                if self._breach is None:
                    d = self.fence.distance_to_boundary(en)
                    if d < -self.fence_margin_m:
                        self._breach = (en, -d)
                tr = self.track
                if not tr or math.dist(tr[-1][1:], (pos.e_m, pos.n_m)) > 0.5:
                    tr.append((self.clock(), pos.e_m, pos.n_m))

    async def _progress(self) -> None:
        async for p in self.drone.mission_progress():
            self.progress = p
            self._by_mission[p.mission_id] = p

    async def _modes(self) -> None:
        async for m in self.drone.flight_modes():
            if m is not self.mode:
                self.events.emit("flight_mode", robot=self.robot_id, mode=m.value)
            self.mode = m

    async def _landed(self) -> None:
        async for s in self.drone.landed_states():
            self.landed = s

    async def _texts(self) -> None:
        async for t in self.drone.status_texts():
            self.events.emit("vehicle_text", severity=t.severity, text=t.text)

    def start(self) -> None:
        for coro in (self._poses, self._progress, self._modes, self._landed, self._texts):
            self._tasks.append(asyncio.ensure_future(coro()))

    def pace(self, clock: Clock, *, nominal: float | None = None) -> VehiclePacer:
        """Keep ``clock`` on the vehicle's own clock until :meth:`stop` (``nominal``:
        the pace asked for; see :class:`~coglance.mission.pacing.VehiclePacer`)."""
        pacer = VehiclePacer(clock, nominal=nominal)
        self._tasks.append(asyncio.create_task(pacer.follow(self.drone.vehicle_times())))
        return pacer

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()

    # -- what it shows ----------------------------------------------------------------
    @property
    def position_en(self) -> tuple[float, float] | None:
        pos = self.pose.position if self.pose else None
        if pos is None or pos.e_m is None or pos.n_m is None:
            return None
        return (pos.e_m, pos.n_m)

    def check(self) -> None:
        """Raise :class:`~mission.controller.Abort` for a lost link, a vehicle that left
        its mission by itself, or a fence breach."""
        if self.pose_wall is not None and self.clock.wall() - self.pose_wall > self.timeout_s:
            raise Abort(
                Trigger.DRONE_LOST,
                f"no telemetry from {self.robot_id} for "
                f"{self.clock.wall() - self.pose_wall:.1f} s (limit {self.timeout_s} s)",
            )
        if self._breach is not None:  # first: a breach is why PX4 left the mission
            (e, n), out_m = self._breach
            raise Abort(
                Trigger.FENCE_BREACH,
                f"{self.robot_id} at ({e:.1f} E, {n:.1f} N) was {out_m:.1f} m outside the geofence",
            )
        if self.flying_mission and self.mode in (FlightMode.RETURN_TO_LAUNCH, FlightMode.LAND):
            raise Abort(
                Trigger.FATAL,
                f"{self.robot_id} left the mission by itself ({self.mode.value}; see the "
                "vehicle's messages, e.g. a battery failsafe)",
            )

    def flying(
        self, mission: AerialMission, *, first_index: int, mission_id: int | None = None
    ) -> None:
        """A new mission (checksum ``mission_id``) was started, or replaced in flight, at
        ``first_index``. Items of the previous one not yet taken with
        :meth:`newly_reached` are dropped: take them first."""
        self.mission = mission
        self.mission_id = mission_id
        self._reached_done = first_index - 1
        self.flying_mission = True

    def newly_reached(self) -> list[int]:
        """Position items of the watched mission passed since the last call, in order
        (by the vehicle's progress on *that* mission, so also after the vehicle was
        given a new one)."""
        m, p = self.mission, self._mine()
        if p is None or m is None or p.reached_seq is None:
            return []
        if p.total is not None and p.total != len(m):
            return []  # progress of the previous mission still
        r = p.reached_seq
        if r <= self._reached_done:
            return []
        reported = [s for s in m.reported_indices if self._reached_done < s <= r]
        self._reached_done = r
        return reported

    def _mine(self) -> MissionProgress | None:
        """The latest progress of the watched mission."""
        if self.mission_id is None:
            return self.progress
        return self._by_mission.get(self.mission_id)

    @property
    def reached_done(self) -> int:
        return self._reached_done

    def busy(self) -> bool:
        """Whether the drone is flying items of the current mission (not loitering at its
        end, not finished)."""
        m, p = self.mission, self._mine()
        if m is None or p is None or p.status not in (MissionStatus.ACTIVE, MissionStatus.PAUSED):
            return False
        return 0 <= p.current_seq < len(m) and m[p.current_seq].role is not ItemRole.LOITER

    def current_item(self) -> tuple[str | None, int | None]:
        """``(task_id, viewpoint_index)`` of the item the drone flies to now."""
        m, p = self.mission, self._mine()
        if m is None or p is None or not 0 <= p.current_seq < len(m):
            return (None, None)
        it = m[p.current_seq]
        return (it.task_id, it.viewpoint_index)

    async def wait(
        self, pred: Callable[[], bool], *, timeout_s: float, what: str, poll_s: float
    ) -> None:
        """Wait for ``pred`` while watching for faults; a timeout is fatal."""
        deadline = self.clock.wall() + timeout_s
        while not pred():
            self.check()
            if self.clock.wall() > deadline:
                raise Abort(Trigger.FATAL, f"timed out after {timeout_s:.0f} s waiting for {what}")
            await asyncio.sleep(poll_s)
