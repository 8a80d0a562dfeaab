"""The mission runner: owns the clock, the links, the cameras and the models.

It walks the controller's table (:mod:`mission.controller`) through a real mission:

* **PREFLIGHT** — connect the drone link and wait for a healthy autopilot; reach the
  ground agent; check both robots are inside the fence; upload the geofence and read
  it back.
* **SURVEY** — a small MAVLink mission (:mod:`mission.survey`): take off, fly the
  observation points, a frame at every heading (taken on ``MISSION_ITEM_REACHED``).
* **PERCEIVE** — occlusion model + person detector on every survey frame,
  georeferenced, decided (:mod:`mission.decisions`), fused across frames
  (:mod:`mission.occlusion_map`, :mod:`mission.sightings`).
* **PLAN** — tasks (``fleet.tasks``), HVRP + viewpoints (``fleet.routing``).
* **DISPATCH** — the aerial mission uploaded, verified and started; the ground
  route pushed.
* **EXECUTE** — frames at every sweep viewpoint and every ground viewpoint go
  through the pipeline: certified people are reported; abstained sightings become
  active-perception requests for the ground robot; new occlusions are added.
* **REPLAN** — ``fleet.routing.replan`` while both keep moving; the drone's mission
  is replaced in flight, made of the viewpoints not flown yet, and the vehicle goes on
  at the first of them (:meth:`fleet.drone_types.DroneLink.replace_in_flight`); the
  ground route gets a new revision.
* **RETURN → COMPLETE** — RTL and landing, the ground robot holds.
* **ABORT** — drone link lost, fence breach, operator stop (Ctrl-C) or a fatal
  error: RTL (if the drone still answers) and ground hold.

Every transition, prediction, certification, plan revision, upload, request and its
resolution is one line in the event log. The runner never imports :mod:`sim`; what
the robots are is decided by the links and cameras it is handed.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from coglance.errors import CoGlanceError, LinkError, PlanningError, UploadRejected
from coglance.fleet.drone_types import DroneLink, LandedState
from coglance.fleet.geo import LocalFrame
from coglance.fleet.ground import GroundRoute, WaypointKind, ground_route
from coglance.fleet.ground_api import RobotState
from coglance.fleet.ground_link import GroundLink, GroundStatus
from coglance.fleet.mavlink_mission import (
    AerialMission,
    EndAction,
    ItemRole,
    SweepOptions,
    build_aerial_mission,
    stop_viewpoint_keys,
    validate_mission,
    viewpoint_key,
)
from coglance.fleet.routes import RobotRoute
from coglance.fleet.routing import Objective, Plan, Problem, RobotProgress, replan, solve
from coglance.fleet.routing_costs import Site
from coglance.fleet.routing_params import SolveParams
from coglance.fleet.tasks import Robot, RobotKind, Task, request_task_id
from coglance.mission.clock import MissionClock
from coglance.mission.controller import Abort, Situation, State, Trigger, new_machine
from coglance.mission.drone_watch import DroneWatch
from coglance.mission.events import EventLog
from coglance.mission.knowledge import Knowledge
from coglance.mission.pipeline import FrameResult, Pipeline
from coglance.mission.scoring import PlannedOcclusion
from coglance.mission.sightings import ActiveRequest, RequestStatus
from coglance.mission.spec import AerialRobotSpec, GroundRobotSpec, MissionSpec
from coglance.mission.survey import SURVEY_TASK, SurveyParams, survey_mission
from coglance.perception.types import CameraIntrinsics, CameraPose, Frame, View

__all__ = [
    "AerialCamera",
    "MissionClock",
    "MissionRunner",
    "RunParams",
    "RunSummary",
    "planned_occlusions",
]

log = logging.getLogger(__name__)


class AerialCamera(Protocol):
    """The drone's camera.

    ``capture(pose)`` returns a frame whose ``pose`` is the camera's own capture pose
    when the camera stamps its images (MAVLink ``CAMERA_IMAGE_CAPTURED``, gimbal
    metadata), else the telemetry ``pose`` given.
    """

    async def capture(self, pose: CameraPose, *, time_s: float) -> Frame: ...


@dataclass(frozen=True, kw_only=True)
class RunParams:
    """Timeouts and policies of a run (real seconds unless ``_mission_s``).

    Parameters
    ----------
    survey
        The survey pattern.
    drone_timeout_s
        No drone telemetry this long (wall time): the link is lost → abort.
    ground_retry_s
        The ground agent unreachable this long (after the link's own retries): give its
        ``either`` tasks to the drone and report the rest unresolved.
    max_mission_s
        Mission time after which the run returns home whatever is left.
    replan_interval_mission_s
        Least mission time between two re-plans (changes are batched meanwhile).
    poll_s
        Wall time between two looks at the robots while executing.
    makespan_weight_per_s
        Planner's makespan weight (0 = the paper's pure travel sum).
    solve_time_limit_s
        Planner time limit for the first plan.
    fence_margin_m
        A drone this far outside the fence is a breach.
    drone_waypoint_margin_m
        The drone's waypoints and paths stay this far inside the fence: a multicopter
        cuts and overshoots corners at cruise speed (the simulated one by up to 2–3 m).
    request_looks, request_look_interval_mission_s
        Frames the ground robot takes while it dwells at a request's viewpoint (while the
        request is open), this much mission time apart.
    battery_reserve
        Share of the drone's endurance kept for the return (the planner's budget is
        the rest, less the time already flown).
    """

    survey: SurveyParams = field(default_factory=SurveyParams)
    drone_timeout_s: float = 4.0
    ground_retry_s: float = 6.0
    max_mission_s: float = 3600.0
    replan_interval_mission_s: float = 5.0
    poll_s: float = 0.02
    makespan_weight_per_s: float = 2.0
    solve_time_limit_s: float = 1.0
    fence_margin_m: float = 0.5
    drone_waypoint_margin_m: float = 3.0
    request_looks: int = 3
    request_look_interval_mission_s: float = 1.0
    battery_reserve: float = 0.25
    seed: int = 0


@dataclass(kw_only=True)
class Visit:
    task_id: str
    robot_id: str
    time_s: float
    reason: str


@dataclass(kw_only=True)
class RunSummary:
    """What happened, for the report and the tests (the event log has it all too)."""

    final_state: State
    reason: str
    plans: list[Plan] = field(default_factory=list)
    visits: list[Visit] = field(default_factory=list)
    replans: list[dict[str, Any]] = field(default_factory=list)
    perception_ms: list[float] = field(default_factory=list)
    plan_latency_ms: list[float] = field(default_factory=list)
    drone_track: list[tuple[float, float, float]] = field(default_factory=list)
    ground_track: list[tuple[float, float, float]] = field(default_factory=list)
    aerial_missions: list[AerialMission] = field(default_factory=list)
    ground_routes: list[GroundRoute] = field(default_factory=list)
    unresolved_tasks: list[str] = field(default_factory=list)
    ground_degraded: bool = False
    mission_time_s: float = 0.0
    #: Sweep viewpoints the drone flew more than once, and viewpoints of tasks it
    #: served that it never flew (both 0 when every replacement continued as intended).
    reflown_viewpoints: int = 0
    skipped_viewpoints: int = 0


def _robot_kind(spec_kind: str) -> RobotKind:
    return RobotKind.AERIAL if spec_kind == "aerial" else RobotKind.GROUND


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


class MissionRunner:
    """Runs one mission end to end.

    Parameters
    ----------
    spec
        The validated mission.
    drone
        The drone link (not yet connected) and the URL to connect it to.
    ground
        The ground link (``None``: no ground robot; its tasks are reported unresolved).
    aerial_camera
        Frames from the drone's camera.
    pipeline
        Models + certifiers (which system runs).
    events
        The run's event log.
    clock
        Mission time.
    params
        Timeouts and policies.
    on_status
        Called with a small status dict whenever something changes (live view).
    """

    def __init__(
        self,
        spec: MissionSpec,
        *,
        drone: DroneLink,
        drone_url: str,
        ground: GroundLink | None,
        aerial_camera: AerialCamera,
        pipeline: Pipeline,
        events: EventLog,
        clock: MissionClock,
        params: RunParams | None = None,
        on_status: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        if not spec.aerial:
            raise PlanningError("the mission has no aerial robot; the survey needs one")
        self.spec = spec
        self.uav: AerialRobotSpec = spec.aerial[0]
        self.ugv: GroundRobotSpec | None = spec.ground[0] if spec.ground else None
        self.drone = drone
        self.drone_url = drone_url
        self.ground = ground
        self.camera = aerial_camera
        self.pipeline = pipeline
        self.events = events
        self.clock = clock
        self.params = params or RunParams()
        self.on_status = on_status
        self.machine = new_machine()
        self.know = Knowledge(spec.geofence, events)
        self.occlusions = self.know.occlusions
        self.ledger = self.know.ledger
        self.summary = RunSummary(final_state=State.PREFLIGHT, reason="")
        self.site = Site(fence=spec.geofence, obstacles=spec.obstacles)
        # live robot state
        self.watch = DroneWatch(
            drone,
            robot_id=self.uav.robot_id,
            fence=spec.geofence,
            events=events,
            clock=clock,
            timeout_s=self.params.drone_timeout_s,
            fence_margin_m=self.params.fence_margin_m,
        )
        self.takeoff_s: float | None = None
        self.ground_status: GroundStatus | None = None
        self.ground_fail_since: float | None = None
        self.ground_degraded = self.ugv is None or ground is None
        self.drone_home = False  # sent home on its endurance; the ground robot carries on
        # plan state
        self.plan: Plan | None = None
        self.route: GroundRoute | None = None
        #: A planned ground route whose push failed on the link: pushed again on recovery.
        self.unpushed_route: RobotRoute | None = None
        #: Mission seconds at which the time limit ended the execution, if it did.
        self.timed_out_s: float | None = None
        self.visited: dict[str, set[str]] = {}  # robot id -> tasks it has served
        # tasks closed unresolved without a visit: time out, ground robot lost, drone home
        self.given_up: set[str] = set()
        self.task_of_occlusion = self.know.task_of_occlusion
        self.pending_tasks: list[Task] = []
        self.pending_removed: list[str] = []
        self.request_task = self.know.request_task
        self.last_replan_s = -math.inf
        #: Sweep viewpoints flown (:func:`fleet.mavlink_mission.viewpoint_key`) -> the
        #: aerial mission (index into ``summary.aerial_missions``) that flew it first;
        #: and the ones flown again, with the mission that did.
        self._flown: dict[tuple[str, int, int], int] = {}
        self._reflown: list[tuple[int, tuple[str, int, int]]] = []
        #: The aerial route the mission being flown was built from.
        self._flying_route: RobotRoute | None = None
        self._ground_frames_at: set[tuple[int, int]] = set()  # (route revision, index)
        self._ground_looks: dict[tuple[int, int], tuple[int, float]] = {}  # key -> (n, last t)
        self._survey_frames: list[Frame] = []

    # ------------------------------------------------------------------ bookkeeping
    def _close_unresolved(self, requests: Iterable[ActiveRequest], detail: str) -> None:
        """Close requests as unresolved, each with its ``request_resolved`` event."""
        for r in requests:
            r.status = RequestStatus.UNRESOLVED
            self.events.emit("request_resolved", ref=r.request_id, detail=detail)

    def _close_unplanned_requests(self) -> None:
        """With nothing else left to do, close the open requests no route serves: no
        robot will ever look (e.g. no ground viewpoint sees the spot), so waiting for
        them would only run the mission to its time limit."""
        if self.plan is None:
            return
        why: dict[str, str] = {}  # the newest plan's word on each task left out
        for plan in self.summary.plans:
            why.update((u.task_id, f"{u.reason.value}: {u.detail}") for u in plan.unserved)
        for r in self.ledger.open_requests():
            tid = request_task_id(r.task_request_id)
            if tid not in self.plan.served:
                self._report_unresolved([tid])
                self._close_unresolved(
                    [r], f"unresolved: not planned ({why.get(tid, 'in no route')})"
                )

    def _report_unresolved(self, task_ids: Iterable[str]) -> None:
        """List tasks as unresolved in the summary (each once)."""
        for tid in task_ids:
            if tid not in self.summary.unresolved_tasks:
                self.summary.unresolved_tasks.append(tid)

    def _task_reason(self, task_id: str) -> str:
        """Why a task exists, from the newest plan that held it: a route pushed before a
        re-plan dropped the task can still report passing it."""
        for plan in reversed(self.summary.plans):
            for t in plan.problem.tasks:
                if t.task_id == task_id:
                    return t.reason
        return ""

    def _done_tasks(self) -> set[str]:
        """Tasks no longer open: served by a robot, or given up."""
        return set(self.given_up).union(*self.visited.values())

    def _situation(self, **kw: Any) -> Situation:
        open_tasks = 0
        if self.plan is not None:
            open_tasks = len(self.plan.served - self._done_tasks())
        base = dict(
            drone_healthy=self.watch.pose is not None,
            ground_reachable=self.ground_status is not None,
            ground_degraded=self.ground_degraded,
            open_tasks=open_tasks + len(self.pending_tasks),
            open_requests=len(self.ledger.open_requests()),
            drone_landed=self.watch.landed is LandedState.ON_GROUND,
        )
        base.update(kw)
        return Situation(**base)

    def _fire(self, trigger: Trigger, situation: Situation | None = None, **detail: Any) -> None:
        src, dst = self.machine.fire(trigger, situation or self._situation())
        self.events.emit(
            "transition", source=src.value, trigger=trigger.value, target=dst.value, **detail
        )
        self._status(f"{src.value} → {dst.value}")

    def _status(self, note: str = "") -> None:
        if self.on_status is None:
            return
        done = self._done_tasks()
        served = self.plan.served if self.plan else frozenset()
        gs = self.ground_status
        self.on_status(
            {
                "t_s": self.clock(),
                "state": self.machine.state.value,
                "drone": None
                if self.watch.pose is None
                else (
                    self.watch.pose.position.e_m,
                    self.watch.pose.position.n_m,
                    self.watch.pose.position.alt_rel_m,
                ),
                "ground": None if gs is None else (gs.e_m, gs.n_m, gs.state.value),
                "tasks_left": len(served - done),
                "requests_open": len(self.ledger.open_requests()),
                "finds": len(self.ledger.people()),
                "note": note,
            }
        )

    # ---------------------------------------------------------------- the run
    async def run(self) -> RunSummary:
        reason = ""
        try:
            await self._preflight()
            await self._survey()
            await self._perceive_survey()
            await self._plan_and_dispatch()
            if self.machine.state is State.EXECUTE:
                await self._execute()
            await self._return_home()
            reason = "mission complete"
            if self.timed_out_s is not None:
                reason = (
                    f"mission time limit reached after {self.timed_out_s:.0f} s "
                    f"(max_mission_s={self.params.max_mission_s:.0f}); what was left is "
                    "reported unresolved"
                )
        except Abort as exc:
            reason = exc.reason
            await self._abort(exc.trigger, exc.reason)
        except (KeyboardInterrupt, asyncio.CancelledError):
            reason = "operator stop (interrupted)"
            await self._abort(Trigger.OPERATOR_STOP, reason)
        except CoGlanceError as exc:
            reason = f"{type(exc).__name__}: {exc}"
            await self._abort(Trigger.FATAL, reason)
        finally:
            await self.watch.stop()
        self._replacement_outcomes()
        self.summary.drone_track = self.watch.track
        self.summary.perception_ms = self.know.perception_ms
        self.summary.final_state = self.machine.state
        self.summary.reason = reason
        self.summary.mission_time_s = self.clock()
        self.summary.ground_degraded = self.ground_degraded
        self.events.emit("run_end", state=self.machine.state.value, reason=reason)
        return self.summary

    def _replacement_outcomes(self) -> None:
        """What each in-flight replacement led to: viewpoints of the new mission flown
        before it (re-flown), and viewpoints of it never flown although their task was
        served (skipped); it continued as intended when both are none."""
        served = self.visited.get(self.uav.robot_id, set())
        skipped: set[tuple[str, int, int]] = set()
        for info in self.summary.replans:
            m = self.summary.aerial_missions[info["mission"]]
            keys = {k for it in m.items if (k := viewpoint_key(it)) is not None}
            missed = {k for k in keys if k not in self._flown and k[0] in served}
            info["reflown"] = sum(1 for mi, _k in self._reflown if mi == info["mission"])
            info["skipped"] = len(missed)
            info["continued"] = info["reflown"] == 0 and not missed
            skipped |= missed
        self.summary.reflown_viewpoints = len(self._reflown)
        self.summary.skipped_viewpoints = len(skipped)

    # ---------------------------------------------------------------- PREFLIGHT
    async def _preflight(self) -> None:
        spec = self.spec
        self.events.emit(
            "mission",
            name=spec.name,
            robots=[r.robot_id for r in spec.robots],
            fence_area_m2=round(spec.geofence.area_m2, 1),
            speedup=self.clock.speedup,
        )
        try:
            await self.drone.connect(self.drone_url, timeout_s=15.0)
            await self.drone.wait_healthy(timeout_s=30.0)
            rate = await self.drone.clock_rate(sample_s=1.0)
        except LinkError as exc:
            raise Abort(Trigger.FATAL, f"drone link: {exc}") from exc
        asked = self.clock.speedup
        self.events.emit("vehicle_clock", robot=self.uav.robot_id, rate=round(rate, 3), asked=asked)
        if not 0.8 <= rate / asked <= 1.25:
            # A SITL at another speed factor, one that cannot keep up (lockstep on a
            # busy machine), or a --speedup meant for the simulation: the mission clock,
            # its timeouts and any simulated robot follow the vehicle whatever was asked.
            log.warning(
                "the vehicle's clock runs at %.2fx real time, not the %gx asked for; the "
                "mission clock follows the vehicle",
                rate, asked,
            )  # fmt: skip
        nominal = self.clock.speedup
        if not 0.9 <= rate / nominal <= 1.1:
            self.clock.pace(rate)  # off pace: follow at once, the pacer refines it
        self.watch.start()
        self.watch.pace(self.clock, nominal=nominal)
        await self.watch.wait(
            lambda: self.watch.pose is not None,
            timeout_s=15,
            what="drone telemetry",
            poll_s=self.params.poll_s,
        )
        self.events.emit("link", robot=self.uav.robot_id, url=self.drone_url, healthy=True)
        if self.ground is not None:
            try:
                self.ground_status = await self.ground.status()
                self.events.emit(
                    "link",
                    robot=self.ugv.robot_id if self.ugv else None,
                    healthy=True,
                    state=self.ground_status.state.value,
                )
            except LinkError as exc:
                self.events.emit(
                    "link",
                    robot=self.ugv.robot_id if self.ugv else None,
                    healthy=False,
                    error=str(exc),
                )
                self.ground_degraded = True
        inside = True
        pos = self.watch.pose.position if self.watch.pose else None
        if pos is None or pos.e_m is None or not spec.geofence.contains((pos.e_m, pos.n_m)):
            inside = False
        gs = self.ground_status
        if gs is not None and gs.e_m is not None and not spec.geofence.contains((gs.e_m, gs.n_m)):
            inside = False
        self.events.emit("check", name="robots_inside_fence", ok=inside)
        fence_ok = False
        try:
            await self.drone.upload_geofence(spec.geofence, spec.frame)
            fence_ok = True
        except LinkError as exc:
            self.events.emit("check", name="geofence_upload", ok=False, error=str(exc))
        self.events.emit("check", name="geofence_verified", ok=fence_ok)
        sit = self._situation(robots_inside_fence=inside, fence_verified=fence_ok)
        if not (inside and fence_ok):
            raise Abort(
                Trigger.FATAL,
                "preflight failed: "
                + ", ".join(
                    n
                    for n, ok in (("robots inside fence", inside), ("geofence verified", fence_ok))
                    if not ok
                ),
            )
        self._fire(Trigger.PREFLIGHT_PASSED, sit)

    # ---------------------------------------------------------------- SURVEY
    async def _survey(self) -> None:
        # the takeoff item where the vehicle stands: PX4 climbs over its position, then
        # flies to the item's (a leg from anywhere else)
        stand = self.watch.position_en
        m = survey_mission(
            self.spec.geofence,
            self.spec.frame,
            start_en=stand if stand is not None else self.uav.start_en,
            alt_m=self.uav.survey_alt_m,
            params=self.params.survey,
            robot_id=self.uav.robot_id,
            acceptance_radius_m=self.uav.acceptance_radius_m,
        )
        validate_mission(m, fence=self.spec.geofence, frame=self.spec.frame)
        await self._upload_and_start(m, first_index=0, kind="survey")
        self.takeoff_s = self.clock()
        frames_wanted = {it.seq for it in m.items if it.task_id == SURVEY_TASK}
        last = max(frames_wanted)
        timeout = self.clock.real_s(len(frames_wanted) * 60.0) + 60.0
        deadline = time.monotonic() + timeout
        while True:
            self.watch.check()
            for seq in self.watch.newly_reached():
                if seq in frames_wanted:
                    self._survey_frames.append(await self._aerial_frame(seq))
            if self.watch.reached_done >= last:
                break
            if time.monotonic() > deadline:
                raise Abort(Trigger.FATAL, f"survey did not finish within {timeout:.0f} s")
            await asyncio.sleep(self.params.poll_s)
        self.events.emit("survey_done", frames=len(self._survey_frames))
        self._fire(Trigger.SURVEY_DONE, self._situation(frames_taken=len(self._survey_frames)))

    def _link_failure(self, what: str, exc: Exception) -> Abort:
        """A drone command failed: the fault the telemetry shows if there is one (a
        fence breach makes PX4 refuse the upload or leave the mission), a lost link if
        telemetry has gone quiet too, else fatal."""
        try:
            self.watch.check()
        except Abort as fault:
            return fault
        wall = self.watch.pose_wall
        silent = None if wall is None else time.monotonic() - wall
        if silent is not None and silent > 1.0:
            return Abort(Trigger.DRONE_LOST, f"{what} and no telemetry for {silent:.1f} s: {exc}")
        return Abort(Trigger.FATAL, f"{what}: {exc}")

    async def _upload_and_start(self, m: AerialMission, *, first_index: int, kind: str) -> None:
        # Still in AUTO.MISSION (the survey's loiter-unlimited end), PX4 takes the upload
        # as an in-flight replacement and flies the flagged item (0) at once; the start
        # that follows is then no change.
        try:
            rep = await self.drone.upload_mission(m)
        except LinkError as exc:
            self.events.emit("upload", robot=self.uav.robot_id, kind=kind, ok=False, error=str(exc))
            raise self._link_failure(f"{kind} mission upload failed", exc) from exc
        self.events.emit(
            "upload",
            robot=self.uav.robot_id,
            kind=kind,
            ok=True,
            items=rep.items,
            mission_id=rep.mission_id,
            upload_s=round(rep.upload_s, 3),
            verify_s=round(rep.verify_s, 3),
            valid_s=round(rep.valid_s, 3),
            revision=m.revision,
        )
        self.summary.aerial_missions.append(m)
        await self.drone.start_mission(first_index)
        self.watch.flying(m, first_index=first_index, mission_id=rep.mission_id)
        self.events.emit(
            "command", robot=self.uav.robot_id, command="mission_start", index=first_index
        )

    async def _aerial_frame(self, seq: int) -> Frame:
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
        if frame.pose is not None:
            pose = frame.pose
        it = self.watch.mission[seq]
        self.events.emit(
            "frame",
            robot=self.uav.robot_id,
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

    # ---------------------------------------------------------------- PERCEIVE
    async def _perceive_survey(self) -> None:
        for frame in self._survey_frames:
            res = self.pipeline.process(frame, robot_id=self.uav.robot_id, time_s=frame.time_s)
            self.know.absorb(res, executing=False)
        self._fire(Trigger.PERCEIVED)

    # ---------------------------------------------------------------- PLAN / DISPATCH
    def _robots(self) -> list[Robot]:
        out = []
        uav = self.uav
        pos = self.watch.pose.position if self.watch.pose else None
        en = (pos.e_m, pos.n_m) if pos is not None and pos.e_m is not None else uav.start_en
        out.append(
            Robot(
                robot_id=uav.robot_id,
                kind=RobotKind.AERIAL,
                position_en=en,
                speed_m_s=uav.cruise_speed_m_s,
                hold_s=uav.hold_s,
                sweep_alt_m=uav.sweep_alt_m,
                sweep_radius_m=uav.sweep_radius_m,
                sweep_points=uav.sweep_points,
                budget_s=self._drone_budget_s(),
                fence_margin_m=self.params.drone_waypoint_margin_m,
            )
        )
        if self.ugv is not None and not self.ground_degraded:
            gs = self.ground_status
            gen = (gs.e_m, gs.n_m) if gs is not None and gs.e_m is not None else self.ugv.start_en
            out.append(ground_robot(self.ugv, position_en=gen))
        return out

    def _drone_budget_s(self) -> float | None:
        """Flight time left for new work: endurance minus time flown, less a reserve."""
        if self.uav.endurance_s is None:
            return None
        flown = self.clock() - (self.takeoff_s if self.takeoff_s is not None else self.clock())
        left = self.uav.endurance_s * (1.0 - self.params.battery_reserve) - flown
        return max(left, 1.0)

    async def _plan_and_dispatch(self) -> None:
        ready = self.occlusions.ready(require_confirmation=False)
        oids = [t.occlusion_id for t in ready]
        self.occlusions.lock(oids)
        for oid in oids:
            self.know.certification_event(oid)
        reqs = [r.request_id for r in self.ledger.open_requests()]
        tasks = self.know.tasks_for(oids, reqs)
        plan, latency_s = await self._solve_fresh(tasks, tuple(self._robots()))
        self._record_plan(plan, latency_s=latency_s)
        self._fire(Trigger.PLANNED, self._situation(tasks_planned=len(plan.served)))
        if self.machine.state is State.RETURN:
            return
        await self._dispatch(plan, first=True)
        self._fire(
            Trigger.DISPATCHED,
            self._situation(
                aerial_mission_verified=True, ground_route_accepted=self.route is not None
            ),
        )

    def _record_plan(self, plan: Plan, *, latency_s: float) -> None:
        self.plan = plan
        self.summary.plans.append(plan)
        self.summary.plan_latency_ms.append(latency_s * 1e3)
        for r in plan.routes:
            self.visited.setdefault(r.robot_id, set())
        self.events.emit(
            "plan",
            revision=plan.revision,
            cost=round(plan.cost, 2),
            travel_cost=round(plan.travel_cost, 2),
            makespan_s=round(plan.makespan_s, 1),
            latency_ms=round(latency_s * 1e3, 1),
            routes={r.robot_id: list(r.task_ids) for r in plan.routes},
            unserved=[
                {"task": u.task_id, "reason": u.reason.value, "detail": u.detail}
                for u in plan.unserved
            ],
            diff=None
            if plan.diff is None
            else {
                "added": list(plan.diff.added),
                "removed": list(plan.diff.removed),
                "completed": list(plan.diff.completed),
                "moved": [[m.task_id, m.from_robot, m.to_robot] for m in plan.diff.moved],
            },
        )
        self._report_unresolved(u.task_id for u in plan.unserved)

    def _sweep_options(self) -> SweepOptions:
        return SweepOptions(
            acceptance_radius_m=self.uav.acceptance_radius_m, end_action=EndAction.LOITER
        )

    async def _dispatch(self, plan: Plan, *, first: bool) -> None:
        aerial = plan.route(self.uav.robot_id) if not self.drone_home else None
        if aerial is not None and not first:
            # What the drone flew while the plan was made counts, and is not flown again.
            await self._take_reached()
            aerial = self._unflown(aerial)
        if aerial is not None and aerial.stops:
            m = self._aerial_mission(aerial)
            flying_mission = not first and self.watch.busy()
            if flying_mission:
                await self._replace_in_flight(m, aerial)
                # A stop the drone entered while the upload ran, flown in another order in
                # the new mission, is partly flown further on in it: replace again without
                # what was flown (rare; bounded).
                for _ in range(2):
                    rest = self._unflown(aerial)
                    if not self._flies_again() or not rest.stops:
                        break
                    await self._replace_in_flight(self._aerial_mission(rest), rest)
            else:
                await self._upload_and_start(m, first_index=0, kind="sweeps")
                self._flying_route = aerial
        if self.ugv is not None and not self.ground_degraded and self.ground is not None:
            groute = plan.route(self.ugv.robot_id)
            if groute.stops:
                await self._push_ground(groute)

    def _unflown(self, route: RobotRoute) -> RobotRoute:
        tid, _vp = self.watch.current_item() if self.watch.busy() else (None, None)
        return _unflown(
            route,
            set(self._flown),
            self.visited.get(self.uav.robot_id, ()),
            frame=self.spec.frame,
            flying=self._flying_route,
            flying_task=tid,
        )

    def _aerial_mission(self, route: RobotRoute) -> AerialMission:
        m = build_aerial_mission(route, self.spec.frame, options=self._sweep_options())
        validate_mission(m, fence=self.spec.geofence, frame=self.spec.frame)
        return m

    def _flies_again(self) -> bool:
        """Whether the mission being flown, from its current item on, holds a viewpoint
        already flown."""
        m = self.watch.mission
        if m is None:
            return False
        start = max(0, self.watch.reached_done + 1)
        ahead = {k for it in m.items[start:] if (k := viewpoint_key(it)) is not None}
        return bool(ahead & set(self._flown))

    async def _take_reached(self) -> bool:
        """Frames and visits for the items the drone passed since the last look."""
        changed = False
        for seq in self.watch.newly_reached():
            changed |= await self._on_drone_reached(seq)
        return changed

    async def _replace_in_flight(self, m: AerialMission, route: RobotRoute) -> None:
        """Replace the flying mission with ``m`` (``route``'s viewpoints not flown yet) and
        go on at its first item; the link skips what the vehicle flew meanwhile."""
        before = self.watch.current_item()
        t0 = time.perf_counter()
        try:
            rep = await self.drone.replace_in_flight(m, 0)
        except LinkError as exc:
            self.events.emit(
                "upload",
                robot=self.uav.robot_id,
                kind="replace_in_flight",
                ok=False,
                error=str(exc),
            )
            raise self._link_failure("in-flight mission replacement failed", exc) from exc
        latency_ms = round((time.perf_counter() - t0) * 1e3, 1)
        # the old mission's items passed while the upload ran, then the new mission
        await self._take_reached()
        self.watch.flying(m, first_index=rep.continued_index, mission_id=rep.mission_id)
        self._flying_route = route
        self.summary.aerial_missions.append(m)
        it = m[rep.continued_index]
        info = {
            "robot": self.uav.robot_id,
            "kind": "replace_in_flight",
            "ok": True,
            "revision": m.revision,
            "mission": len(self.summary.aerial_missions) - 1,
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
        self.summary.replans.append(info)

    async def _push_ground(self, groute_rr: RobotRoute) -> None:
        assert self.ground is not None and self.ugv is not None
        # a request's viewpoint: stand long enough for its looks (see request_looks)
        look_s = self.params.request_looks * self.params.request_look_interval_mission_s
        stops = tuple(
            replace(
                st,
                viewpoints=tuple(
                    replace(vp, hold_s=max(vp.hold_s, look_s)) for vp in st.viewpoints
                ),
            )
            if st.task_id in self.request_task
            else st
            for st in groute_rr.stops
        )
        groute_rr = replace(groute_rr, stops=stops)
        route = ground_route(groute_rr, self.spec.frame, route_id=f"{self.ugv.robot_id}-route")
        try:
            res = await self.ground.push_route(route, start_index=0)
        except UploadRejected as exc:
            # The agent answered and refused: pushing it again would be refused again.
            # Its tasks are reported unresolved rather than waited for.
            self.unpushed_route = None
            refused = sorted(set(groute_rr.task_ids) - self._done_tasks())
            self.events.emit(
                "route_push",
                robot=self.ugv.robot_id,
                ok=False,
                refused=True,
                revision=route.revision,
                error=str(exc),
                unresolved=refused,
            )
            self._report_unresolved(refused)
            self.given_up.update(refused)
            # its requests will not be looked at either
            reqs = [self.ledger.requests.get(self.request_task.get(tid, "")) for tid in refused]
            self._close_unresolved(
                [r for r in reqs if r is not None and r.open],
                "unresolved: the ground agent refused the route",
            )
            return
        except LinkError as exc:
            self.events.emit(
                "route_push",
                robot=self.ugv.robot_id,
                ok=False,
                revision=route.revision,
                error=str(exc),
            )
            self.unpushed_route = groute_rr
            self._ground_failed()
            return
        self.unpushed_route = None
        self.route = route
        self.summary.ground_routes.append(route)
        self.events.emit(
            "route_push",
            robot=self.ugv.robot_id,
            ok=True,
            route_id=res.route_id,
            revision=res.revision,
            result=res.result.value,
            waypoints=res.waypoint_count,
            attempts=res.attempts,
        )

    def _ground_failed(self) -> None:
        if self.ground_fail_since is None:
            self.ground_fail_since = time.monotonic()

    # ---------------------------------------------------------------- EXECUTE
    def _open_tasks(self) -> set[str]:
        if self.plan is None:
            return set()
        done = self._done_tasks()
        return set(self.plan.served) - done

    async def _execute(self) -> None:
        start_s = self.clock()
        while True:
            self.watch.check()
            changed = await self._take_reached()
            # before the ground and re-plan branches, which can `continue` past it
            if not self.drone_home and self._drone_budget_spent():
                await self._send_drone_home()
                if self.ugv is None or self.ground_degraded:
                    self._leave_the_rest()
                    return
                continue
            changed |= await self._poll_ground()
            if (
                self.ground_fail_since is not None
                and not self.ground_degraded
                and time.monotonic() - self.ground_fail_since > self.params.ground_retry_s
            ):
                await self._degrade_ground()
                continue
            if self.pending_tasks or self.pending_removed:
                due = self.clock() - self.last_replan_s >= self.params.replan_interval_mission_s
                ground_idle = self.ground_status is not None and self.ground_status.state in (
                    RobotState.COMPLETED,
                    RobotState.IDLE,
                )
                drone_idle = not self.watch.busy()
                if due or ground_idle or drone_idle:
                    await self._replan()
                    continue
            if not self._open_tasks() and not self.pending_tasks:
                self._close_unplanned_requests()
                if not self.ledger.open_requests():
                    self._fire(Trigger.WORK_DONE)
                    return
            if self.clock() - start_s > self.params.max_mission_s:
                self.timed_out_s = self.clock() - start_s
                self.events.emit("timeout", mission_s=round(self.timed_out_s, 1))
                self._leave_the_rest()
                return
            if changed:
                self._status()
            await asyncio.sleep(self.params.poll_s)

    async def _send_drone_home(self) -> None:
        """The drone's endurance (less the reserve) is spent: it returns now, its own
        tasks are left unresolved, its ``either`` tasks go to the ground robot, which
        carries on with the mission (the controller keeps running on the landed drone)."""
        assert self.plan is not None and self.uav.endurance_s is not None
        self.drone_home = True
        self.events.emit(
            "budget_spent",
            robot=self.uav.robot_id,
            flown_s=round(self.clock() - (self.takeoff_s or 0.0), 1),
            endurance_s=self.uav.endurance_s,
            reserve=self.params.battery_reserve,
        )
        self.watch.flying_mission = False
        try:
            await self.drone.return_to_launch()
            self.events.emit("command", robot=self.uav.robot_id, command="return_to_launch")
        except LinkError as exc:
            raise self._link_failure("return to launch refused", exc) from exc
        if self.ugv is None or self.ground_degraded:
            return
        keep, lost = self._hand_over(RobotKind.GROUND)
        self.pending_removed.clear()
        plan, latency_s = await self._solve_alone(keep, RobotKind.GROUND, self.ugv.robot_id)
        self.given_up.update(lost)
        self._record_plan(plan, latency_s=latency_s)
        self.events.emit("drone_home", unresolved=lost, ground_takes=[t.task_id for t in keep])
        await self._dispatch(plan, first=False)
        self.last_replan_s = self.clock()

    def _hand_over(self, kind: RobotKind) -> tuple[list[Task], list[str]]:
        """Open tasks when only robots of ``kind`` are left: the ones they can serve, and
        the ids of the rest, which are reported unresolved. Pending tasks are taken in."""
        assert self.plan is not None
        done = self._done_tasks()
        open_tasks = [
            t for t in (*self.plan.problem.tasks, *self.pending_tasks) if t.task_id not in done
        ]
        keep = [t for t in open_tasks if kind in t.allowed_kinds]
        lost = [t.task_id for t in open_tasks if kind not in t.allowed_kinds]
        self.pending_tasks.clear()
        self._report_unresolved(lost)
        return keep, lost

    async def _solve_alone(
        self, tasks: list[Task], kind: RobotKind, robot_id: str
    ) -> tuple[Plan, float]:
        """A fresh plan of ``tasks`` for the robots of ``kind`` (the one serving a task
        now keeps it); returns the plan, one revision up, and the solve's latency."""
        assert self.plan is not None
        current = self._current_task(robot_id)
        committed = {robot_id: current} if current in {t.task_id for t in tasks} else {}
        robots = tuple(r for r in self._robots() if r.kind is kind)
        plan, latency_s = await self._solve_fresh(tasks, robots, committed)
        # one revision up, its routes too: the ground agent refuses a route revision
        # older than the one it runs (409 stale_revision)
        rev = self.plan.revision + 1
        routes = tuple(replace(r, revision=rev) for r in plan.routes)
        return replace(plan, revision=rev, routes=routes), latency_s

    async def _solve_fresh(
        self,
        tasks: Sequence[Task],
        robots: tuple[Robot, ...],
        committed: dict[str, str] | None = None,
    ) -> tuple[Plan, float]:
        """Solve ``tasks`` for ``robots`` from scratch; the plan and the solve's latency.
        Planning runs off the event loop so telemetry keeps flowing meanwhile."""
        t0 = time.perf_counter()
        problem = Problem(
            tasks=tuple(tasks),
            robots=robots,
            site=self.site,
            objective=Objective(makespan_weight_per_s=self.params.makespan_weight_per_s),
            committed=committed or {},
        )
        plan = await asyncio.to_thread(
            solve,
            problem,
            SolveParams(seed=self.params.seed, time_limit_s=self.params.solve_time_limit_s),
        )
        return plan, time.perf_counter() - t0

    def _drone_budget_spent(self) -> bool:
        """The drone has flown its endurance less the reserve kept for the return."""
        if self.uav.endurance_s is None or self.takeoff_s is None:
            return False
        flown = self.clock() - self.takeoff_s
        return flown >= self.uav.endurance_s * (1.0 - self.params.battery_reserve)

    def _leave_the_rest(self) -> None:
        """Return with what is left: open tasks and requests are reported unresolved."""
        open_tasks = self._open_tasks()
        self._report_unresolved(sorted(open_tasks))
        self.given_up.update(open_tasks)
        for r in self.ledger.open_requests():
            r.status = RequestStatus.UNRESOLVED
        self.pending_tasks.clear()
        self._fire(Trigger.WORK_DONE)

    def _mark_visited(self, task_id: str, robot_id: str) -> None:
        if task_id in self.visited.setdefault(robot_id, set()):
            return
        self.visited[robot_id].add(task_id)
        reason = self._task_reason(task_id)
        self.summary.visits.append(
            Visit(task_id=task_id, robot_id=robot_id, time_s=self.clock(), reason=reason)
        )
        self.events.emit("visit", task_id=task_id, robot=robot_id, reason=reason)

    async def _on_drone_reached(self, seq: int) -> bool:
        assert self.watch.mission is not None
        if self.drone_home:
            # sent home: its tasks were handed over or reported unresolved already; an
            # item the vehicle reports reaching while the return is being commanded is
            # neither a visit nor a survey frame
            return False
        it = self.watch.mission[seq]
        key = viewpoint_key(it)
        if key is None or it.task_id is None:
            return False
        changed = False
        flying = len(self.summary.aerial_missions) - 1
        if key in self._flown:
            self._reflown.append((flying, key))  # flown before: no second frame
            self.events.emit(
                "viewpoint_again",
                robot=self.uav.robot_id,
                task_id=it.task_id,
                item=seq,
                mission=flying,
                first_mission=self._flown[key],
            )
        else:
            self._flown[key] = flying
            frame = await self._aerial_frame(seq)
            res = self.pipeline.process(frame, robot_id=self.uav.robot_id, time_s=self.clock())
            changed |= self._after_frame(res)
        last_vp = max(
            (
                x.viewpoint_index
                for x in self.watch.mission.items
                if x.task_id == it.task_id and x.role is ItemRole.SWEEP
            ),
            default=None,
        )
        if it.viewpoint_index == last_vp:
            self._mark_visited(it.task_id, self.uav.robot_id)
            changed = True
        return changed

    def _after_frame(self, res: FrameResult) -> bool:
        _new, new_reqs = self.know.absorb(res, executing=True)
        ready = [t.occlusion_id for t in self.occlusions.ready(require_confirmation=True)]
        changed = False
        if ready:
            self.occlusions.lock(ready)
            for oid in ready:
                self.know.certification_event(oid)
            self.pending_tasks.extend(self.know.tasks_for(ready, []))
            self.events.emit("new_occlusions", occlusions=ready)
            changed = True
        if new_reqs and self.ugv is not None and not self.ground_degraded:
            self.pending_tasks.extend(self.know.tasks_for([], new_reqs))
            changed = True
        elif new_reqs:
            for rid in new_reqs:
                req = self.ledger.requests[rid]
                req.status = RequestStatus.UNRESOLVED
                self.events.emit("request_resolved", ref=rid, detail="unresolved: no ground robot")
        # requests settled meanwhile need no visit any more
        for tid, rid in list(self.request_task.items()):
            req = self.ledger.requests.get(rid)
            if (
                req is not None
                and not req.open
                and tid in self._open_tasks()
                and tid not in self.pending_removed
            ):
                robot = self.plan.robot_of(tid) if self.plan else None
                if robot is not None and not self._is_current(robot, tid):
                    self.pending_removed.append(tid)
                    changed = True
        return changed

    def _is_current(self, robot_id: str, task_id: str) -> bool:
        return self._current_task(robot_id) == task_id

    def _current_task(self, robot_id: str) -> str | None:
        if robot_id == self.uav.robot_id:
            tid, _vp = self.watch.current_item()
            if (
                not self.watch.busy()
                or tid is None
                or tid == SURVEY_TASK
                or tid in self.visited.get(robot_id, set())
            ):
                return None
            return tid
        gs = self.ground_status
        if self.route is None or gs is None or gs.waypoint_index is None:
            return None
        if gs.route_id != self.route.route_id or gs.revision != self.route.revision:
            return None
        for wp in self.route.waypoints[gs.waypoint_index :]:
            if wp.kind is WaypointKind.VIEWPOINT and wp.task_id is not None:
                if wp.task_id in self.visited.get(robot_id, set()):
                    continue
                return wp.task_id
        return None

    async def _poll_ground(self) -> bool:
        if self.ground is None or self.ugv is None or self.ground_degraded:
            return False
        try:
            st = await self.ground.status()
        except LinkError as exc:
            if self.ground_fail_since is None:
                self.events.emit("link", robot=self.ugv.robot_id, healthy=False, error=str(exc))
            self._ground_failed()
            return False
        if self.ground_fail_since is not None:
            self.events.emit("link", robot=self.ugv.robot_id, healthy=True, recovered=True)
            self.ground_fail_since = None
        self.ground_status = st
        if self.unpushed_route is not None:
            await self._push_ground(self.unpushed_route)
            return True
        if st.e_m is not None and st.n_m is not None:
            tr = self.summary.ground_track
            if not tr or math.dist(tr[-1][1:], (st.e_m, st.n_m)) > 0.3:
                tr.append((self.clock(), st.e_m, st.n_m))
        route = self.route
        if route is None or st.route_id != route.route_id or st.revision != route.revision:
            return False
        changed = False
        idx = len(route.waypoints) if st.state is RobotState.COMPLETED else (st.waypoint_index or 0)
        # at a viewpoint: take the frame while the robot stands there; at a request's
        # viewpoint a few, spaced in time (each frame's light and sensor noise differ)
        if st.state in (RobotState.DWELLING,) and idx < len(route.waypoints):
            wp = route.waypoints[idx]
            key = (route.revision, idx)
            if wp.kind is WaypointKind.VIEWPOINT and key not in self._ground_frames_at:
                self._ground_frames_at.add(key)
                self._ground_looks[key] = (1, self.clock())
                changed |= await self._ground_frame(wp.task_id)
            elif wp.kind is WaypointKind.VIEWPOINT and wp.task_id in self.request_task:
                n, last = self._ground_looks.get(key, (1, self.clock()))
                rid = self.request_task[wp.task_id]
                still_open = any(r.request_id == rid for r in self.ledger.open_requests())
                due = self.clock() - last >= self.params.request_look_interval_mission_s
                if still_open and n < self.params.request_looks and due:
                    self._ground_looks[key] = (n + 1, self.clock())
                    changed |= await self._ground_frame(wp.task_id)
        # waypoints passed: their tasks are visited
        for k in range(min(idx, len(route.waypoints))):
            wp = route.waypoints[k]
            done = self.visited.get(self.ugv.robot_id, set())
            if wp.kind is not WaypointKind.VIEWPOINT or wp.task_id is None or wp.task_id in done:
                continue
            if (route.revision, k) not in self._ground_frames_at:
                # passed without a frame (fast hold): take one now, from where it is
                self._ground_frames_at.add((route.revision, k))
                changed |= await self._ground_frame(wp.task_id)
            self._mark_visited(wp.task_id, self.ugv.robot_id)
            self._request_visited(wp.task_id)
            changed = True
        return changed

    def _request_visited(self, task_id: str) -> bool:
        rid = self.request_task.get(task_id)
        if rid is None:
            return False
        ev = self.ledger.visited(rid)
        if ev is None:
            return False
        if ev.kind == "resolved":
            self.events.emit(
                "request_resolved",
                ref=rid,
                detail=ev.detail,
                robot=self.ugv.robot_id if self.ugv else None,
            )
            return True
        self.events.emit(
            "request", ref=rid, detail=ev.detail, robot=self.ugv.robot_id if self.ugv else None
        )
        self.pending_tasks.extend(self.know.tasks_for([], [rid]))
        return True

    async def _ground_frame(self, task_id: str | None) -> bool:
        assert self.ground is not None and self.ugv is not None
        try:
            gf = await self.ground.latest_frame()
        except LinkError as exc:
            self.events.emit("frame", robot=self.ugv.robot_id, ok=False, error=str(exc))
            return False
        if gf.e_m is None or gf.n_m is None or gf.intrinsics is None:
            return False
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
            frame_id=f"g{len(self._ground_frames_at):04d}",
        )
        self.events.emit(
            "frame",
            robot=self.ugv.robot_id,
            frame_id=frame.frame_id,
            task_id=task_id,
            pose=[
                round(gf.e_m, 2),
                round(gf.n_m, 2),
                round(gf.camera_height_m, 2),
                round(gf.heading_deg, 1),
            ],
        )
        rid = self.request_task.get(task_id) if task_id is not None else None
        if rid is not None:
            self.ledger.looked(rid, (gf.e_m, gf.n_m))
        res = self.pipeline.process(frame, robot_id=self.ugv.robot_id, time_s=self.clock())
        return self._after_frame(res)

    # ---------------------------------------------------------------- REPLAN
    def _progress(self) -> list[RobotProgress]:
        out = []
        assert self.plan is not None
        for r in self.plan.problem.robots:
            if r.robot_id == self.uav.robot_id:
                pos = self.watch.pose.position if self.watch.pose else None
                en = (
                    (pos.e_m, pos.n_m) if pos is not None and pos.e_m is not None else r.position_en
                )
            else:
                gs = self.ground_status
                en = (gs.e_m, gs.n_m) if gs is not None and gs.e_m is not None else r.position_en
            cur = self._current_task(r.robot_id)
            known = {t.task_id for t in self.plan.problem.tasks}
            visited = frozenset(self.visited.get(r.robot_id, set()) & known)
            if cur in visited or cur not in known:
                # done, or a task an earlier re-plan dropped that the robot's route
                # (pushed before that re-plan reached it) still leads to
                cur = None
            out.append(
                RobotProgress(
                    robot_id=r.robot_id, position_en=en, visited=visited, current_task_id=cur
                )
            )
        return out

    async def _replan(self) -> None:
        assert self.plan is not None
        self._fire(Trigger.REPLAN_NEEDED)
        t0 = time.perf_counter()
        new = list(self.pending_tasks)
        if self.drone_home:  # the drone's halves of new tasks: nobody left to serve them
            self._report_unresolved(
                t.task_id for t in new if RobotKind.GROUND not in t.allowed_kinds
            )
            new = [t for t in new if RobotKind.GROUND in t.allowed_kinds]
        removed = [
            t for t in self.pending_removed if t in {x.task_id for x in self.plan.problem.tasks}
        ]
        self.pending_tasks.clear()
        self.pending_removed.clear()
        progress = self._progress()
        try:
            plan = await asyncio.to_thread(
                replan, self.plan, progress, new_tasks=new, removed=removed
            )
        except PlanningError as exc:
            self.events.emit("plan_error", error=str(exc))
            # a drone outside the fence cannot be planned for: report the breach itself
            self.watch.check()
            raise Abort(Trigger.FATAL, f"re-planning failed: {exc}") from exc
        latency = time.perf_counter() - t0
        self._record_plan(plan, latency_s=latency)
        self.last_replan_s = self.clock()
        await self._dispatch(plan, first=False)
        self.events.emit(
            "replan_done",
            revision=plan.revision,
            latency_ms=round(latency * 1e3, 1),
            added=[t.task_id for t in new],
            removed=removed,
            serving={p.robot_id: p.current_task_id for p in progress},
        )
        self._fire(Trigger.REPLANNED)

    async def _degrade_ground(self) -> None:
        """The ground agent stayed unreachable: the drone takes what it can."""
        assert self.plan is not None and self.ugv is not None
        self.ground_degraded = True
        self.events.emit("ground_lost", robot=self.ugv.robot_id, after_s=self.params.ground_retry_s)
        self._fire(Trigger.GROUND_LOST)
        keep, lost = self._hand_over(RobotKind.AERIAL)
        self._close_unresolved(self.ledger.open_requests(), "unresolved: ground robot lost")
        plan, latency_s = await self._solve_alone(keep, RobotKind.AERIAL, self.uav.robot_id)
        self.visited = {self.uav.robot_id: set(self.visited.get(self.uav.robot_id, set()))}
        self.given_up.update(lost)
        self._record_plan(plan, latency_s=latency_s)
        self.events.emit("degraded", unresolved=lost, drone_takes=[t.task_id for t in keep])
        await self._dispatch(plan, first=False)
        self._fire(Trigger.REPLANNED)

    # ---------------------------------------------------------------- RETURN / ABORT
    async def _return_home(self) -> None:
        if self.machine.state is not State.RETURN:
            return
        self.watch.flying_mission = False
        if not self.drone_home:  # else it is on its way already, or down
            try:
                await self.drone.return_to_launch()
                self.events.emit("command", robot=self.uav.robot_id, command="return_to_launch")
            except LinkError as exc:
                raise self._link_failure("return to launch refused", exc) from exc
        await self._ground_hold()
        timeout = self.clock.real_s(600.0) + 30.0
        await self.watch.wait(
            lambda: self.watch.landed is LandedState.ON_GROUND,
            timeout_s=timeout,
            what="landing",
            poll_s=self.params.poll_s,
        )
        self.events.emit("landed", robot=self.uav.robot_id)
        self._fire(Trigger.LANDED)

    async def _ground_hold(self) -> None:
        if self.ground is None or self.ugv is None:
            return
        try:
            st = await self.ground.hold()
            self.events.emit(
                "command", robot=self.ugv.robot_id, command="hold", state=st.state.value
            )
        except LinkError as exc:
            self.events.emit(
                "command", robot=self.ugv.robot_id, command="hold", ok=False, error=str(exc)
            )

    async def _abort(self, trigger: Trigger, reason: str) -> None:
        self.watch.flying_mission = False
        if self.machine.done:
            return
        with contextlib.suppress(Exception):
            self._fire(trigger, reason=reason)
        self.events.emit("abort", trigger=trigger.value, reason=reason)
        if trigger is not Trigger.DRONE_LOST:
            try:
                await asyncio.wait_for(self.drone.return_to_launch(), 5.0)
                self.events.emit("command", robot=self.uav.robot_id, command="return_to_launch")
            except Exception as exc:  # the link may be what failed
                self.events.emit(
                    "command",
                    robot=self.uav.robot_id,
                    command="return_to_launch",
                    ok=False,
                    error=str(exc),
                )
        try:
            await asyncio.wait_for(self._ground_hold(), 5.0)
        except Exception as exc:
            self.events.emit("command", command="hold", ok=False, error=str(exc))


def planned_occlusions(runner: MissionRunner) -> list[PlannedOcclusion]:
    """The run's locked occlusion tracks with the robot kinds that visited them."""
    kind_of = {r.robot_id: r.kind.value for r in runner.spec.robots}
    return runner.know.planned_occlusions(
        [(v.task_id, v.robot_id) for v in runner.summary.visits], kind_of
    )


def _unflown(
    route: RobotRoute,
    flown: set[tuple[str, int, int]],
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
