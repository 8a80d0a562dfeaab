"""The drone's part of a run: its link, its missions, what it flew, its frames.

:class:`DroneRole` connects and checks the vehicle, uploads the fence, flies the
survey, turns each plan's aerial route into a mission (uploaded, or replaced in flight
without what the drone has flown), takes a frame at every sweep viewpoint the vehicle
passes, and sends the drone home. It decides nothing about tasks: what it flew comes
back as :class:`Passed` outcomes, which the runner turns into perception and visits.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from coglance.clock import Clock
from coglance.errors import LinkError
from coglance.fleet.drone_types import DroneLink, LandedState
from coglance.fleet.geo import LocalFrame
from coglance.fleet.mavlink_mission import (
    AerialMission,
    EndAction,
    ItemRole,
    MissionItem,
    SweepOptions,
    build_aerial_mission,
    stop_viewpoint_keys,
    validate_mission,
    viewpoint_key,
)
from coglance.fleet.routes import RobotRoute
from coglance.fleet.tasks import Robot, RobotKind
from coglance.mission.controller import Abort, Trigger
from coglance.mission.drone_watch import DroneWatch
from coglance.mission.events import EventLog
from coglance.mission.spec import AerialRobotSpec, MissionSpec
from coglance.mission.survey import SURVEY_TASK, SurveyParams, survey_mission
from coglance.perception.types import CameraPose, Frame

log = logging.getLogger(__name__)

__all__ = ["AerialCamera", "DroneRole", "DroneTimes", "Passed"]

ViewpointKey = tuple[str, int, int]


class AerialCamera(Protocol):
    """The drone's camera.

    ``capture(pose)`` returns a frame whose ``pose`` is the camera's own capture pose
    when the camera stamps its images (MAVLink ``CAMERA_IMAGE_CAPTURED``, gimbal
    metadata), else the telemetry ``pose`` given.
    """

    async def capture(self, pose: CameraPose, *, time_s: float) -> Frame: ...


@dataclass(frozen=True, kw_only=True)
class DroneTimes:
    """How long to wait for the drone (wall seconds unless ``_mission_s``)."""

    poll_s: float = 0.02
    telemetry_s: float = 15.0
    landing_mission_s: float = 600.0
    waypoint_margin_m: float = 3.0
    endurance_reserve: float = 0.25
    survey: SurveyParams = field(default_factory=SurveyParams)


@dataclass(frozen=True, kw_only=True)
class Passed:
    """A mission item the vehicle passed: the frame taken there (a sweep viewpoint flown
    for the first time) and the task it finished (its last viewpoint in the mission)."""

    seq: int
    item: MissionItem
    frame: Frame | None = None
    served: str | None = None


class DroneRole:
    """See the module docstring.

    Parameters
    ----------
    spec
        The mission (its first aerial robot is this drone).
    drone, url
        The link (not yet connected) and where to connect it.
    camera
        The drone's camera.
    watch
        Its telemetry (started here once connected).
    events, clock
        The run's event log and clock.
    times
        Waits, margins and the survey pattern.
    """

    def __init__(
        self,
        spec: MissionSpec,
        *,
        drone: DroneLink,
        url: str,
        camera: AerialCamera,
        watch: DroneWatch,
        events: EventLog,
        clock: Clock,
        times: DroneTimes | None = None,
    ) -> None:
        self.spec = spec
        self.uav: AerialRobotSpec = spec.aerial[0]
        self.drone = drone
        self.url = url
        self.camera = camera
        self.watch = watch
        self.events = events
        self.clock = clock
        self.times = times or DroneTimes()
        #: Every mission uploaded, in order; the replacements among them, as logged.
        self.missions: list[AerialMission] = []
        self.replacements: list[dict[str, Any]] = []
        #: Sweep viewpoints flown -> the mission (index into :attr:`missions`) that flew
        #: it first; and the ones flown again, with the mission that did.
        self.flown: dict[ViewpointKey, int] = {}
        self.reflown: list[tuple[int, ViewpointKey]] = []
        self.takeoff_s: float | None = None
        #: Sent home on its endurance; the ground robot carries on.
        self.home = False
        self._route: RobotRoute | None = None  # the route of the mission being flown

    @property
    def robot_id(self) -> str:
        return self.uav.robot_id

    # -- preflight -------------------------------------------------------------------
    async def connect(self) -> None:
        """Connect, wait for a healthy vehicle, check its clock, start the telemetry."""
        try:
            await self.drone.connect(self.url, timeout_s=15.0)
            await self.drone.wait_healthy(timeout_s=30.0)
            rate = await self.drone.clock_rate(sample_s=1.0)
        except LinkError as exc:
            raise Abort(Trigger.FATAL, f"drone link: {exc}") from exc
        asked = self.clock.speedup
        self.events.emit("vehicle_clock", robot=self.robot_id, rate=round(rate, 3), asked=asked)
        if not 0.9 <= rate / asked <= 1.1:
            # A SITL at another speed factor, one that cannot keep up (lockstep on a
            # busy machine), or a --speedup meant for the simulation: the mission clock,
            # its timeouts and any simulated robot follow the vehicle whatever was asked.
            log.warning(
                "the vehicle's clock runs at %.2fx real time, not the %gx asked for; the "
                "mission clock follows the vehicle",
                rate, asked,
            )  # fmt: skip
            self.clock.pace(rate)  # at once; the pacer refines it
        self.watch.start()
        self.watch.pace(self.clock, nominal=asked)
        await self.watch.wait(
            lambda: self.watch.pose is not None,
            timeout_s=self.times.telemetry_s,
            what="drone telemetry",
            poll_s=self.times.poll_s,
        )
        self.events.emit("link", robot=self.robot_id, url=self.url, healthy=True)

    def inside_fence(self) -> bool:
        en = self.watch.position_en
        return en is not None and self.spec.geofence.contains(en)

    async def upload_fence(self) -> bool:
        try:
            await self.drone.upload_geofence(self.spec.geofence, self.spec.frame)
        except LinkError as exc:
            self.events.emit("check", name="geofence_upload", ok=False, error=str(exc))
            return False
        return True

    # -- survey ----------------------------------------------------------------------
    async def fly_survey(self) -> list[Frame]:
        """Take off where the vehicle stands (PX4 climbs over its position, then flies to
        the takeoff item's), fly the survey, a frame at every survey item reached."""
        stand = self.watch.position_en
        m = survey_mission(
            self.spec.geofence,
            self.spec.frame,
            start_en=stand if stand is not None else self.uav.start_en,
            alt_m=self.uav.survey_alt_m,
            params=self.times.survey,
            robot_id=self.robot_id,
            acceptance_radius_m=self.uav.acceptance_radius_m,
        )
        validate_mission(m, fence=self.spec.geofence, frame=self.spec.frame)
        await self.upload_and_start(m, kind="survey")
        self.takeoff_s = self.clock()
        wanted = {it.seq for it in m.items if it.task_id == SURVEY_TASK}
        timeout = self.clock.real_s(len(wanted) * 60.0) + 60.0
        deadline = self.clock.wall() + timeout
        frames: list[Frame] = []
        while self.watch.reached_done < max(wanted):
            self.watch.check()
            for seq in self.watch.newly_reached():
                if seq in wanted:
                    frames.append(await self.frame_at(seq))
            if self.clock.wall() > deadline:
                raise Abort(Trigger.FATAL, f"survey did not finish within {timeout:.0f} s")
            await asyncio.sleep(self.times.poll_s)
        self.events.emit("survey_done", frames=len(frames))
        return frames

    # -- missions --------------------------------------------------------------------
    def link_failure(self, what: str, exc: Exception) -> Abort:
        """A drone command failed: the fault the telemetry shows if there is one (a
        fence breach makes PX4 refuse the upload or leave the mission), a lost link if
        telemetry has gone quiet too, else fatal."""
        try:
            self.watch.check()
        except Abort as fault:
            return fault
        wall = self.watch.pose_wall
        silent = None if wall is None else self.clock.wall() - wall
        if silent is not None and silent > 1.0:
            return Abort(Trigger.DRONE_LOST, f"{what} and no telemetry for {silent:.1f} s: {exc}")
        return Abort(Trigger.FATAL, f"{what}: {exc}")

    async def upload_and_start(self, m: AerialMission, *, kind: str) -> None:
        """Upload ``m`` and start it at item 0. Still in AUTO.MISSION (the survey's
        loiter end), PX4 takes the upload as an in-flight replacement and flies the
        flagged first item at once; the start is then no change."""
        try:
            rep = await self.drone.upload_mission(m)
        except LinkError as exc:
            self.events.emit("upload", robot=self.robot_id, kind=kind, ok=False, error=str(exc))
            raise self.link_failure(f"{kind} mission upload failed", exc) from exc
        self.events.emit(
            "upload",
            robot=self.robot_id,
            kind=kind,
            ok=True,
            items=rep.items,
            mission_id=rep.mission_id,
            upload_s=round(rep.upload_s, 3),
            verify_s=round(rep.verify_s, 3),
            valid_s=round(rep.valid_s, 3),
            revision=m.revision,
        )
        self.missions.append(m)
        await self.drone.start_mission(0)
        self.watch.flying(m, first_index=0, mission_id=rep.mission_id)
        self.events.emit("command", robot=self.robot_id, command="mission_start", index=0)

    def _mission(self, route: RobotRoute) -> AerialMission:
        opts = SweepOptions(
            acceptance_radius_m=self.uav.acceptance_radius_m, end_action=EndAction.LOITER
        )
        m = build_aerial_mission(route, self.spec.frame, options=opts)
        validate_mission(m, fence=self.spec.geofence, frame=self.spec.frame)
        return m

    def _unflown(self, route: RobotRoute, served: Iterable[str]) -> RobotRoute:
        tid, _vp = self.watch.current_item() if self.watch.busy() else (None, None)
        return unflown(
            route,
            set(self.flown),
            served,
            frame=self.spec.frame,
            flying=self._route,
            flying_task=tid,
        )

    async def fly(self, route: RobotRoute, *, first: bool, served: set[str]) -> list[Passed]:
        """Fly ``route``: the first plan is uploaded and started; later ones replace the
        mission in flight without what the drone has flown (``served``: tasks it has
        served). Returns what the vehicle passed meanwhile."""
        passed: list[Passed] = []
        if not first:
            # what the drone flew while the plan was made counts, and is not flown again
            passed += await self.take_passed()
            route = self._unflown(route, served)
        if not route.stops:
            return passed
        m = self._mission(route)
        if first or not self.watch.busy():
            await self.upload_and_start(m, kind="sweeps")
            self._route = route
            return passed
        passed += await self._replace(m, route)
        # A stop the drone entered while the upload ran, flown in another order in the
        # new mission, is partly flown further on in it: replace again without what was
        # flown (rare; bounded).
        for _ in range(2):
            rest = self._unflown(route, served | {p.served for p in passed if p.served})
            if not self._flies_again() or not rest.stops:
                break
            passed += await self._replace(self._mission(rest), rest)
        return passed

    def _flies_again(self) -> bool:
        """Whether the mission being flown, from its current item on, holds a viewpoint
        already flown."""
        m = self.watch.mission
        if m is None:
            return False
        ahead = m.items[max(0, self.watch.reached_done + 1) :]
        return any(viewpoint_key(it) in self.flown for it in ahead)

    async def _replace(self, m: AerialMission, route: RobotRoute) -> list[Passed]:
        """Replace the flying mission with ``m`` and go on at its first item; the link
        skips what the vehicle flew meanwhile."""
        before = self.watch.current_item()
        t0 = time.perf_counter()
        try:
            rep = await self.drone.replace_in_flight(m, 0)
        except LinkError as exc:
            self.events.emit(
                "upload", robot=self.robot_id, kind="replace_in_flight", ok=False, error=str(exc)
            )
            raise self.link_failure("in-flight mission replacement failed", exc) from exc
        latency_ms = round((time.perf_counter() - t0) * 1e3, 1)
        passed = await self.take_passed()  # the old mission's, flown while the upload ran
        self.watch.flying(m, first_index=rep.continued_index, mission_id=rep.mission_id)
        self._route = route
        self.missions.append(m)
        it = m[rep.continued_index]
        info = {
            "robot": self.robot_id,
            "kind": "replace_in_flight",
            "ok": True,
            "revision": m.revision,
            "mission": len(self.missions) - 1,
            "items": rep.upload.items,
            "mission_id": rep.mission_id,
            "flying_before": list(before),
            "intended_index": rep.intended_index,
            "continued_index": rep.continued_index,
            "reported_index": rep.first_reported_index,
            "corrected": rep.corrected,
            "task_id": it.task_id,
            "viewpoint": it.viewpoint_index,
            "upload_s": round(rep.upload.upload_s, 3),
            "latency_ms": latency_ms,
        }
        self.events.emit("upload", **info)
        self.replacements.append(info)
        return passed

    async def take_passed(self) -> list[Passed]:
        """The items the vehicle passed since the last look: a frame at every sweep
        viewpoint flown for the first time, and the task each last viewpoint finished.
        Nothing once the drone is sent home (its tasks were handed over already)."""
        m = self.watch.mission
        out: list[Passed] = []
        for seq in self.watch.newly_reached():
            if self.home or m is None:
                continue
            it = m[seq]
            key = viewpoint_key(it)
            if key is None or it.task_id is None:
                continue
            frame = None
            mission = len(self.missions) - 1
            if key in self.flown:
                self.reflown.append((mission, key))  # flown before: no second frame
                self.events.emit(
                    "viewpoint_again",
                    robot=self.robot_id,
                    task_id=it.task_id,
                    item=seq,
                    mission=mission,
                    first_mission=self.flown[key],
                )
            else:
                self.flown[key] = mission
                frame = await self.frame_at(seq)
            last = max(
                x.viewpoint_index or 0
                for x in m.items
                if x.task_id == it.task_id and x.role is ItemRole.SWEEP
            )
            served = it.task_id if it.viewpoint_index == last else None
            out.append(Passed(seq=seq, item=it, frame=frame, served=served))
        return out

    async def frame_at(self, seq: int) -> Frame:
        """A frame now, for item ``seq`` of the watched mission (logged with its pose)."""
        assert self.watch.pose is not None and self.watch.mission is not None
        pos = self.watch.pose.position
        pose = CameraPose(
            east_m=float(pos.e_m or 0.0),
            north_m=float(pos.n_m or 0.0),
            up_m=float(pos.alt_rel_m),
            yaw_deg=float(self.watch.pose.yaw_deg),
            pitch_deg=float(self.watch.pose.pitch_deg),
        )
        frame = await self.camera.capture(pose, time_s=self.clock())
        pose = frame.pose or pose
        it = self.watch.mission[seq]
        self.events.emit(
            "frame",
            robot=self.robot_id,
            frame_id=frame.frame_id,
            item=seq,
            task_id=it.task_id,
            viewpoint=it.viewpoint_index,
            pose=[
                round(pose.east_m, 2),
                round(pose.north_m, 2),
                round(pose.up_m, 2),
                round(pose.yaw_deg, 1),
                round(pose.pitch_deg, 1),
            ],
        )
        return frame

    # -- home ------------------------------------------------------------------------
    def budget_s(self) -> float | None:
        """Flight time left for new work: endurance minus time flown, less a reserve."""
        if self.uav.endurance_s is None:
            return None
        flown = self.clock() - (self.takeoff_s if self.takeoff_s is not None else self.clock())
        left = self.uav.endurance_s * (1.0 - self.times.endurance_reserve) - flown
        return max(left, 1.0)

    def budget_spent(self) -> bool:
        """The drone has flown its endurance less the reserve kept for the return."""
        if self.uav.endurance_s is None or self.takeoff_s is None or self.home:
            return False
        flown = self.clock() - self.takeoff_s
        return flown >= self.uav.endurance_s * (1.0 - self.times.endurance_reserve)

    async def send_home(self) -> None:
        """Its endurance (less the reserve) is spent: it returns now."""
        assert self.uav.endurance_s is not None
        self.home = True
        self.events.emit(
            "budget_spent",
            robot=self.robot_id,
            flown_s=round(self.clock() - (self.takeoff_s or 0.0), 1),
            endurance_s=self.uav.endurance_s,
            reserve=self.times.endurance_reserve,
        )
        await self.return_to_launch()

    async def return_to_launch(self) -> None:
        self.watch.flying_mission = False
        try:
            await self.drone.return_to_launch()
        except LinkError as exc:
            raise self.link_failure("return to launch refused", exc) from exc
        self.events.emit("command", robot=self.robot_id, command="return_to_launch")

    async def go_home(self) -> None:
        """Return to launch, unless it is on its way already (or down)."""
        self.watch.flying_mission = False
        if not self.home:
            await self.return_to_launch()

    async def wait_landed(self) -> None:
        await self.watch.wait(
            lambda: self.watch.landed is LandedState.ON_GROUND,
            timeout_s=self.clock.real_s(self.times.landing_mission_s) + 30.0,
            what="landing",
            poll_s=self.times.poll_s,
        )
        self.events.emit("landed", robot=self.robot_id)

    async def abort_return(self) -> None:
        """RTL on an abort, if the drone still answers (errors logged, not raised)."""
        self.watch.flying_mission = False
        try:
            await asyncio.wait_for(self.drone.return_to_launch(), 5.0)
            self.events.emit("command", robot=self.robot_id, command="return_to_launch")
        except Exception as exc:  # the link may be what failed
            self.events.emit(
                "command",
                robot=self.robot_id,
                command="return_to_launch",
                ok=False,
                error=str(exc),
            )

    # -- planning model and outcomes -------------------------------------------------
    def robot(self, margin_m: float) -> Robot:
        """The planner's model of the drone where it is now, with its budget."""
        en = self.watch.position_en or self.uav.start_en
        u = self.uav
        return Robot(
            robot_id=u.robot_id,
            kind=RobotKind.AERIAL,
            position_en=en,
            speed_m_s=u.cruise_speed_m_s,
            hold_s=u.hold_s,
            sweep_alt_m=u.sweep_alt_m,
            sweep_radius_m=u.sweep_radius_m,
            sweep_points=u.sweep_points,
            budget_s=self.budget_s(),
            fence_margin_m=margin_m,
        )

    def outcomes(self, served: set[str]) -> tuple[int, int]:
        """Judge every in-flight replacement: viewpoints of its mission flown before it
        (re-flown), and viewpoints of it never flown although their task was served
        (skipped); it continued as intended when both are none. Returns the totals."""
        skipped: set[ViewpointKey] = set()
        for info in self.replacements:
            m = self.missions[info["mission"]]
            keys = {k for it in m.items if (k := viewpoint_key(it)) is not None}
            missed = {k for k in keys if k not in self.flown and k[0] in served}
            info["reflown"] = sum(1 for mi, _k in self.reflown if mi == info["mission"])
            info["skipped"] = len(missed)
            info["continued"] = info["reflown"] == 0 and not missed
            skipped |= missed
        return len(self.reflown), len(skipped)


def unflown(
    route: RobotRoute,
    flown: set[ViewpointKey],
    done: Iterable[str],
    *,
    frame: LocalFrame,
    flying: RobotRoute | None,
    flying_task: str | None,
) -> RobotRoute:
    """The route without what the drone has flown (stops of tasks it has served, sweep
    viewpoints it has flown), going on as the mission being flown does.

    A stop keeps the geometry of the route being flown (``flying``: its viewpoint order
    and detour) when it is the stop the drone flies now (``flying_task``) or follows
    the same stop as there: a re-plan may start a sweep at another viewpoint, and the
    drone, which flies on while the new mission is uploaded, would then have flown part
    of that stop in the old order and fly it again in the new. A stop partly flown
    keeps the rest, with no detour before it (the drone is there already).
    """
    done = set(done)
    old = {s.task_id: s for s in flying.stops} if flying is not None else {}
    seq = [s.task_id for s in flying.stops] if flying is not None else []
    after = dict(itertools.pairwise(seq))
    stops = []
    prev: str | None = None
    for s in route.stops:
        if s.task_id in done:
            continue
        same_way = s.task_id == flying_task if prev is None else after.get(prev) == s.task_id
        if same_way and s.task_id in old:
            s = replace(old[s.task_id], reason=s.reason)
        keys = stop_viewpoint_keys(s, frame)
        left = tuple(vp for vp, k in zip(s.viewpoints, keys, strict=True) if k not in flown)
        prev = s.task_id
        if not left:
            continue
        if len(left) < len(s.viewpoints):
            s = replace(s, viewpoints=left, approach_en=())
        stops.append(s)
    return replace(route, stops=tuple(stops))
