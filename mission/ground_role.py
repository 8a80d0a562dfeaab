"""The quadruped's part of a run: its route, its link's health, its frames.

:class:`GroundRole` pushes each plan's ground route (a request's viewpoint held long
enough for its looks), polls the agent, takes a frame at every viewpoint the robot
stands at (a few at a request's), and notices when the link has been down long enough
to give the robot up. What the robot saw and served comes back as outcomes
(:class:`GroundLook`, :class:`GroundServed`, :class:`PushRefused`); the task book
decides what they mean.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from coglance.clock import Clock
from coglance.errors import LinkError, UploadRejected
from coglance.fleet.ground import GroundRoute, WaypointKind, ground_route
from coglance.fleet.ground_api import RobotState
from coglance.fleet.ground_link import GroundLink, GroundStatus
from coglance.fleet.routes import RobotRoute
from coglance.fleet.tasks import Robot, RobotKind
from coglance.mission.events import EventLog
from coglance.mission.spec import GroundRobotSpec, MissionSpec
from coglance.perception.types import CameraIntrinsics, CameraPose, Frame, View

__all__ = ["GroundLook", "GroundRole", "GroundServed", "LookPolicy", "PushRefused", "ground_robot"]


@dataclass(frozen=True, kw_only=True)
class LookPolicy:
    """Frames the robot takes at a request's viewpoint, this much mission time apart."""

    looks: int = 3
    interval_mission_s: float = 1.0

    @property
    def hold_s(self) -> float:
        return self.looks * self.interval_mission_s


@dataclass(frozen=True, kw_only=True)
class GroundLook:
    """A frame the robot took, at the viewpoint of ``task_id``."""

    task_id: str | None
    frame: Frame


@dataclass(frozen=True, kw_only=True)
class GroundServed:
    """The robot passed the viewpoint of ``task_id``."""

    task_id: str


@dataclass(frozen=True, kw_only=True)
class PushRefused:
    """The agent refused the route: its tasks will not be walked."""

    task_ids: tuple[str, ...]


GroundOutcome = GroundLook | GroundServed | PushRefused


def ground_robot(spec: GroundRobotSpec, *, position_en: tuple[float, float]) -> Robot:
    """The planner's model of the quadruped of ``spec``, standing at ``position_en``."""
    return Robot(
        robot_id=spec.robot_id,
        kind=RobotKind.GROUND,
        position_en=position_en,
        speed_m_s=spec.cruise_speed_m_s,
        hold_s=spec.hold_s,
        standoff_m=spec.standoff_m,
        body_radius_m=spec.body_radius_m,
    )


class GroundRole:
    """See the module docstring.

    Parameters
    ----------
    spec
        The mission (its first ground robot is this one).
    link
        The ground agent's link (``None``: no ground robot).
    events, clock
        The run's event log and clock.
    looks
        How a request's viewpoint is looked at.
    """

    def __init__(
        self,
        spec: MissionSpec,
        *,
        link: GroundLink | None,
        events: EventLog,
        clock: Clock,
        looks: LookPolicy | None = None,
    ) -> None:
        self.spec = spec
        self.ugv: GroundRobotSpec | None = spec.ground[0] if spec.ground else None
        self.link = link
        self.events = events
        self.clock = clock
        self.looks = looks or LookPolicy()
        #: No robot, no link, or given up: its work goes elsewhere.
        self.degraded = self.ugv is None or link is None
        self.status: GroundStatus | None = None
        self.route: GroundRoute | None = None
        self.routes: list[GroundRoute] = []  # every route the agent accepted
        self.track: list[tuple[float, float, float]] = []
        #: A planned route whose push failed on the link: pushed again on recovery.
        self.unpushed: RobotRoute | None = None
        self.fail_since: float | None = None  # wall seconds
        self._frames_at: set[tuple[int, int]] = set()  # (route revision, waypoint index)
        self._looks: dict[tuple[int, int], tuple[int, float]] = {}  # key -> (n, last t)

    @property
    def robot_id(self) -> str | None:
        return None if self.ugv is None else self.ugv.robot_id

    @property
    def active(self) -> bool:
        return not self.degraded and self.link is not None and self.ugv is not None

    def robot(self) -> Robot:
        assert self.ugv is not None
        gs = self.status
        en = self.ugv.start_en
        if gs is not None and gs.e_m is not None and gs.n_m is not None:
            en = (gs.e_m, gs.n_m)
        return ground_robot(self.ugv, position_en=en)

    def inside_fence(self) -> bool:
        gs = self.status
        if gs is None or gs.e_m is None or gs.n_m is None:
            return True  # not reached: nothing to check
        return self.spec.geofence.contains((gs.e_m, gs.n_m))

    # -- link ------------------------------------------------------------------------
    async def reach(self) -> None:
        """Preflight: ask the agent once (a failure degrades, it does not abort)."""
        if self.link is None:
            return
        try:
            self.status = await self.link.status()
            self.events.emit(
                "link", robot=self.robot_id, healthy=True, state=self.status.state.value
            )
        except LinkError as exc:
            self.events.emit("link", robot=self.robot_id, healthy=False, error=str(exc))
            self.degraded = True

    def _failed(self) -> None:
        if self.fail_since is None:
            self.fail_since = self.clock.wall()

    def lost_for(self, retry_s: float) -> bool:
        """Whether the agent has been unreachable for ``retry_s`` wall seconds."""
        return (
            self.fail_since is not None
            and not self.degraded
            and self.clock.wall() - self.fail_since > retry_s
        )

    async def hold(self) -> None:
        """Stop the robot (errors logged, not raised)."""
        if self.link is None or self.ugv is None:
            return
        try:
            st = await self.link.hold()
            self.events.emit("command", robot=self.robot_id, command="hold", state=st.state.value)
        except LinkError as exc:
            self.events.emit(
                "command", robot=self.robot_id, command="hold", ok=False, error=str(exc)
            )

    # -- routes ----------------------------------------------------------------------
    async def push(
        self, rr: RobotRoute, *, request_tasks: set[str], done: set[str]
    ) -> list[GroundOutcome]:
        """Push ``rr`` (request viewpoints held for their looks). A refusal comes back as
        :class:`PushRefused` with the tasks not yet ``done``; a link failure keeps the
        route to push again on recovery."""
        assert self.link is not None and self.ugv is not None
        stops = tuple(
            replace(
                st,
                viewpoints=tuple(
                    replace(vp, hold_s=max(vp.hold_s, self.looks.hold_s)) for vp in st.viewpoints
                ),
            )
            if st.task_id in request_tasks
            else st
            for st in rr.stops
        )
        rr = replace(rr, stops=stops)
        route = ground_route(rr, self.spec.frame, route_id=f"{self.ugv.robot_id}-route")
        try:
            res = await self.link.push_route(route, start_index=0)
        except UploadRejected as exc:
            # The agent answered and refused: pushing it again would be refused again.
            self.unpushed = None
            refused = tuple(sorted(set(rr.task_ids) - done))
            self.events.emit(
                "route_push",
                robot=self.robot_id,
                ok=False,
                refused=True,
                revision=route.revision,
                error=str(exc),
                unresolved=list(refused),
            )
            return [PushRefused(task_ids=refused)]
        except LinkError as exc:
            self.events.emit(
                "route_push",
                robot=self.robot_id,
                ok=False,
                revision=route.revision,
                error=str(exc),
            )
            self.unpushed = rr
            self._failed()
            return []
        self.unpushed = None
        self.route = route
        self.routes.append(route)
        self.events.emit(
            "route_push",
            robot=self.robot_id,
            ok=True,
            route_id=res.route_id,
            revision=res.revision,
            result=res.result.value,
            waypoints=res.waypoint_count,
            attempts=res.attempts,
        )
        return []

    # -- supervision -----------------------------------------------------------------
    async def poll(
        self,
        *,
        request_tasks: set[str],
        request_open: Callable[[str], bool],
        served: set[str],
        done: set[str],
    ) -> list[GroundOutcome]:
        """Ask the agent where the robot is; take the frames due; report the viewpoints
        it passed. ``request_open(task_id)``: whether that request still wants looks;
        ``served``: tasks this robot served already; ``done``: tasks no longer open."""
        if not self.active:
            return []
        assert self.link is not None
        try:
            st = await self.link.status()
        except LinkError as exc:
            if self.fail_since is None:
                self.events.emit("link", robot=self.robot_id, healthy=False, error=str(exc))
            self._failed()
            return []
        if self.fail_since is not None:
            self.events.emit("link", robot=self.robot_id, healthy=True, recovered=True)
            self.fail_since = None
        self.status = st
        if self.unpushed is not None:
            return await self.push(self.unpushed, request_tasks=request_tasks, done=done)
        if st.e_m is not None and st.n_m is not None:
            tr = self.track
            if not tr or math.dist(tr[-1][1:], (st.e_m, st.n_m)) > 0.3:
                tr.append((self.clock(), st.e_m, st.n_m))
        route = self.route
        if route is None or st.route_id != route.route_id or st.revision != route.revision:
            return []
        out = await self._looks_due(st, route, request_tasks, request_open)
        idx = len(route.waypoints) if st.state is RobotState.COMPLETED else (st.waypoint_index or 0)
        # waypoints passed: their tasks are served
        for k in range(min(idx, len(route.waypoints))):
            wp = route.waypoints[k]
            if wp.kind is not WaypointKind.VIEWPOINT or wp.task_id is None or wp.task_id in served:
                continue
            if (route.revision, k) not in self._frames_at:
                # passed without a frame (fast hold): take one now, from where it is
                self._frames_at.add((route.revision, k))
                out += await self._look(wp.task_id)
            out.append(GroundServed(task_id=wp.task_id))
            served = served | {wp.task_id}
        return out

    async def _looks_due(
        self,
        st: GroundStatus,
        route: GroundRoute,
        request_tasks: set[str],
        request_open: Callable[[str], bool],
    ) -> list[GroundOutcome]:
        """At a viewpoint: a frame while the robot stands there; at a request's viewpoint
        a few, spaced in time (each frame's light and sensor noise differ)."""
        idx = st.waypoint_index or 0
        if st.state is not RobotState.DWELLING or idx >= len(route.waypoints):
            return []
        wp = route.waypoints[idx]
        if wp.kind is not WaypointKind.VIEWPOINT:
            return []
        key = (route.revision, idx)
        if key not in self._frames_at:
            self._frames_at.add(key)
            self._looks[key] = (1, self.clock())
            return await self._look(wp.task_id)
        if wp.task_id in request_tasks:
            n, last = self._looks.get(key, (1, self.clock()))
            due = self.clock() - last >= self.looks.interval_mission_s
            if request_open(wp.task_id) and n < self.looks.looks and due:
                self._looks[key] = (n + 1, self.clock())
                return await self._look(wp.task_id)
        return []

    async def _look(self, task_id: str | None) -> list[GroundOutcome]:
        """The robot's latest frame, as a perception frame with its pose."""
        assert self.link is not None
        try:
            gf = await self.link.latest_frame()
        except LinkError as exc:
            self.events.emit("frame", robot=self.robot_id, ok=False, error=str(exc))
            return []
        if gf.e_m is None or gf.n_m is None or gf.intrinsics is None:
            return []
        k = gf.intrinsics
        h, w = gf.image.shape[:2]
        frame = Frame(
            image_bgr=np.ascontiguousarray(gf.image[:, :, ::-1]),
            time_s=self.clock(),
            view=View.GROUND,
            pose=CameraPose(
                east_m=gf.e_m,
                north_m=gf.n_m,
                up_m=gf.camera_height_m,
                yaw_deg=gf.heading_deg,
                pitch_deg=gf.camera_pitch_deg,
            ),
            intrinsics=CameraIntrinsics(
                fx_px=k.fx_px, fy_px=k.fy_px, cx_px=k.cx_px, cy_px=k.cy_px, width_px=w, height_px=h
            ),
            frame_id=f"g{len(self._frames_at):04d}",
        )
        self.events.emit(
            "frame",
            robot=self.robot_id,
            frame_id=frame.frame_id,
            task_id=task_id,
            pose=[
                round(gf.e_m, 2),
                round(gf.n_m, 2),
                round(gf.camera_height_m, 2),
                round(gf.heading_deg, 1),
            ],
        )
        return [GroundLook(task_id=task_id, frame=frame)]

    def current_task(self, served: set[str]) -> str | None:
        """The task whose viewpoint the robot walks to now (``None`` between routes)."""
        gs, route = self.status, self.route
        if route is None or gs is None or gs.waypoint_index is None:
            return None
        if gs.route_id != route.route_id or gs.revision != route.revision:
            return None
        for wp in route.waypoints[gs.waypoint_index :]:
            if (
                wp.kind is WaypointKind.VIEWPOINT
                and wp.task_id is not None
                and wp.task_id not in served
            ):
                return wp.task_id
        return None

    def idle(self) -> bool:
        return self.status is not None and self.status.state in (
            RobotState.COMPLETED,
            RobotState.IDLE,
        )
