"""The mission runner: the controller's table, walked through a real mission.

Each state of :mod:`coglance.mission.controller` has an on-enter hook here
(``_on_<state>``) that does the state's work and fires the trigger the table moves on
by, so the order of the phases lives in the table alone (preflight, survey, perceive,
plan, dispatch, execute ⇄ replan, return; abort from anywhere). The work is done by
roles that return outcomes (:mod:`~.drone_role`, :mod:`~.ground_role`,
:mod:`~.planning_role`), turned into the task book's terms by the :class:`~.team.Team`;
every task and request change goes through the :class:`~.taskbook.TaskBook`. The
runner never imports :mod:`coglance.sim`.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable
from typing import Any

from coglance.clock import Clock, MissionClock
from coglance.errors import CoGlanceError, PlanningError
from coglance.fleet.drone_types import DroneLink, LandedState
from coglance.fleet.ground_link import GroundLink
from coglance.fleet.routing import Site
from coglance.fleet.tasks import RobotKind
from coglance.mission.controller import Abort, Situation, State, Trigger, new_machine
from coglance.mission.drone_role import AerialCamera, DroneRole, DroneTimes
from coglance.mission.drone_watch import DroneWatch
from coglance.mission.events import EventLog
from coglance.mission.ground_role import (
    GroundRole,
    LookPolicy,
)
from coglance.mission.ground_role import ground_robot as ground_robot
from coglance.mission.knowledge import Knowledge
from coglance.mission.pipeline import Pipeline
from coglance.mission.planning_role import PlanningRole, PlanningSettings
from coglance.mission.run_types import RunParams, RunRecord, RunSummary
from coglance.mission.scoring import PlannedOcclusion
from coglance.mission.spec import MissionSpec
from coglance.mission.taskbook import TaskBook, Visit
from coglance.mission.team import Team

__all__ = [
    "AerialCamera",
    "MissionClock",
    "MissionRunner",
    "RunParams",
    "RunSummary",
    "Visit",
    "ground_robot",
    "planned_occlusions",
]


class MissionRunner:
    """Runs one mission end to end (see the module docstring).

    ``drone``/``drone_url``: the drone link (not yet connected) and where to connect it;
    ``ground``: the ground link (``None``: no ground robot, its tasks reported
    unresolved); ``aerial_camera``: frames from the drone; ``pipeline``: models and
    certifiers; ``events``, ``clock``: the run's log and time; ``on_status``: called
    with a small status dict whenever something changes (the live view).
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
        clock: Clock,
        params: RunParams | None = None,
        on_status: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        if not spec.aerial:
            raise PlanningError("the mission has no aerial robot; the survey needs one")
        p = self.params = params or RunParams()
        self.spec, self.pipeline, self.events, self.clock = spec, pipeline, events, clock
        self.on_status = on_status
        self.machine = new_machine()
        self.know = Knowledge(spec.geofence, events)
        self.book = TaskBook(knowledge=self.know, events=events, clock=clock)
        self.watch = DroneWatch(
            drone,
            robot_id=spec.aerial[0].robot_id,
            fence=spec.geofence,
            events=events,
            clock=clock,
            timeout_s=p.drone_timeout_s,
            fence_margin_m=p.fence_margin_m,
        )
        times = DroneTimes(
            poll_s=p.poll_s,
            waypoint_margin_m=p.drone_waypoint_margin_m,
            endurance_reserve=p.battery_reserve,
            survey=p.survey,
        )
        self.drone = DroneRole(
            spec,
            drone=drone,
            url=drone_url,
            camera=aerial_camera,
            watch=self.watch,
            events=events,
            clock=clock,
            times=times,
        )
        looks = LookPolicy(
            looks=p.request_looks, interval_mission_s=p.request_look_interval_mission_s
        )
        self.ground = GroundRole(spec, link=ground, events=events, clock=clock, looks=looks)
        self.planner = PlanningRole(
            Site(fence=spec.geofence, obstacles=spec.obstacles),
            PlanningSettings(
                makespan_weight_per_s=p.makespan_weight_per_s,
                seed=p.seed,
                solve_time_limit_s=p.solve_time_limit_s,
                offload=p.offload_planning,
            ),
        )
        self.team = Team(
            drone=self.drone,
            ground=self.ground,
            book=self.book,
            knowledge=self.know,
            pipeline=pipeline,
            clock=clock,
            margin_m=p.drone_waypoint_margin_m,
        )
        self.survey_frames: list[Any] = []
        self.timed_out_s: float | None = None
        self._exec_start_s: float | None = None
        self._last_replan_s = -math.inf

    # -- the table ---------------------------------------------------------------------
    def _situation(self, **kw: Any) -> Situation:
        base = dict(
            drone_healthy=self.watch.pose is not None,
            ground_reachable=self.ground.status is not None,
            ground_degraded=self.ground.degraded,
            open_tasks=len(self.book.open_tasks()) + self.book.pending_count,
            open_requests=len(self.book.open_requests()),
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
        if self.on_status is not None:
            self.on_status(self.team.status(self.machine.state.value, note))

    async def run(self) -> RunSummary:
        reason = ""
        try:
            while not self.machine.done:  # each state's hook fires the trigger it ends on
                await getattr(self, f"_on_{self.machine.state.value}")()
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
        self.events.emit("run_end", state=self.machine.state.value, reason=reason)
        self.summary = self._summary(reason)
        return self.summary

    def record(self) -> RunRecord:
        """The finished run for the report and the scoring (after :meth:`run`)."""
        return RunRecord(
            spec=self.spec, summary=self.summary, knowledge=self.know, speedup=self.clock.speedup
        )

    def _summary(self, reason: str) -> RunSummary:
        return self.team.summary(self.machine.state, reason)

    # -- the phases ----------------------------------------------------------------------
    async def _on_preflight(self) -> None:
        spec = self.spec
        self.events.emit(
            "mission",
            name=spec.name,
            robots=[r.robot_id for r in spec.robots],
            fence_area_m2=round(spec.geofence.area_m2, 1),
            speedup=self.clock.speedup,
        )
        await self.drone.connect()
        await self.ground.reach()
        inside = self.drone.inside_fence() and self.ground.inside_fence()
        self.events.emit("check", name="robots_inside_fence", ok=inside)
        fence_ok = await self.drone.upload_fence()
        self.events.emit("check", name="geofence_verified", ok=fence_ok)
        if not (inside and fence_ok):
            failed = [
                n
                for n, ok in (("robots inside fence", inside), ("geofence verified", fence_ok))
                if not ok
            ]
            raise Abort(Trigger.FATAL, "preflight failed: " + ", ".join(failed))
        self._fire(
            Trigger.PREFLIGHT_PASSED, self._situation(robots_inside_fence=True, fence_verified=True)
        )

    async def _on_survey(self) -> None:
        self.survey_frames = await self.drone.fly_survey()
        self._fire(Trigger.SURVEY_DONE, self._situation(frames_taken=len(self.survey_frames)))

    async def _on_perceive(self) -> None:
        for frame in self.survey_frames:
            res = self.pipeline.process(frame, robot_id=self.drone.robot_id, time_s=frame.time_s)
            self.know.absorb(res, executing=False)
        self._fire(Trigger.PERCEIVED)

    async def _on_plan(self) -> None:
        ready = self.know.occlusions.ready(require_confirmation=False)
        oids = [t.occlusion_id for t in ready]
        self.know.occlusions.lock(oids)
        for oid in oids:
            self.know.certification_event(oid)
        reqs = [r.request_id for r in self.book.open_requests()]
        plan, latency_s = await self.planner.fresh(
            self.know.tasks_for(oids, reqs), self.team.robots()
        )
        self.book.record_plan(plan, latency_s=latency_s)
        self._fire(Trigger.PLANNED, self._situation(tasks_planned=len(plan.served)))

    async def _on_dispatch(self) -> None:
        assert self.book.plan is not None
        await self.team.send(self.book.plan, first=True)
        self._fire(
            Trigger.DISPATCHED,
            self._situation(
                aerial_mission_verified=True, ground_route_accepted=self.ground.route is not None
            ),
        )

    # -- execute -------------------------------------------------------------------------
    async def _on_execute(self) -> None:
        if self._exec_start_s is None:
            self._exec_start_s = self.clock()
        while self.machine.state is State.EXECUTE:
            self.watch.check()
            changed = self.team.drone_passed(await self.drone.take_passed())
            if self.drone.budget_spent():
                await self._drone_home()
                continue
            changed |= await self.team.poll_ground()
            if self.ground.lost_for(self.params.ground_retry_s):
                await self._ground_lost()
                return
            if self.book.has_pending() and self._replan_due():
                self._fire(Trigger.REPLAN_NEEDED)
                return
            self._finish_if_done()
            if changed:
                self._status()
            await asyncio.sleep(self.params.poll_s)

    def _replan_due(self) -> bool:
        due = self.clock() - self._last_replan_s >= self.params.replan_interval_mission_s
        return due or self.ground.idle() or not self.watch.busy()

    def _finish_if_done(self) -> None:
        if not self.book.open_tasks() and not self.book.has_pending():
            self.book.close_unplanned_requests()
            if not self.book.open_requests():
                self._fire(Trigger.WORK_DONE)
                return
        assert self._exec_start_s is not None
        if self.clock() - self._exec_start_s > self.params.max_mission_s:
            self.timed_out_s = self.clock() - self._exec_start_s
            self.events.emit("timeout", mission_s=round(self.timed_out_s, 1))
            self.book.leave_the_rest()
            self._fire(Trigger.WORK_DONE)

    async def _on_replan(self) -> None:
        b = self.book
        assert b.plan is not None
        new, removed = b.take_pending()
        if self.drone.home:  # the drone's halves of new tasks: nobody left to serve them
            b.report_unresolved(t.task_id for t in new if RobotKind.GROUND not in t.allowed_kinds)
            new = [t for t in new if RobotKind.GROUND in t.allowed_kinds]
        progress = self.team.progress()
        try:
            plan, latency = await self.planner.replan(b.plan, progress, new=new, removed=removed)
        except PlanningError as exc:
            self.events.emit("plan_error", error=str(exc))
            self.watch.check()  # a drone outside the fence cannot be planned for: the breach
            raise Abort(Trigger.FATAL, f"re-planning failed: {exc}") from exc
        b.record_plan(plan, latency_s=latency)
        self._last_replan_s = self.clock()
        await self.team.send(plan, first=False)
        self.events.emit(
            "replan_done",
            revision=plan.revision,
            latency_ms=round(latency * 1e3, 1),
            added=[t.task_id for t in new],
            removed=removed,
            serving={p.robot_id: p.current_task_id for p in progress},
        )
        self._fire(Trigger.REPLANNED)

    async def _drone_home(self) -> None:
        """The drone's endurance is spent: it returns, its own tasks are left unresolved,
        its ``either`` tasks go to the quadruped, which carries on."""
        await self.drone.send_home()
        if not self.ground.active:
            self.book.leave_the_rest()
            self._fire(Trigger.WORK_DONE)
            return
        keep, lost = self.book.hand_over(RobotKind.GROUND)
        await self._solo(keep, lost, RobotKind.GROUND, self.ground.robot_id or "")
        self.events.emit("drone_home", unresolved=lost, ground_takes=[t.task_id for t in keep])
        await self.team.send(self.book.plan, first=False)  # type: ignore[arg-type]
        self._last_replan_s = self.clock()

    async def _ground_lost(self) -> None:
        """The ground agent stayed unreachable: the drone takes what it can."""
        self.ground.degraded = True
        self.events.emit(
            "ground_lost", robot=self.ground.robot_id, after_s=self.params.ground_retry_s
        )
        self._fire(Trigger.GROUND_LOST)
        keep, lost = self.book.hand_over(RobotKind.AERIAL)
        self.book.close_requests(self.book.open_requests(), "unresolved: ground robot lost")
        await self._solo(keep, lost, RobotKind.AERIAL, self.drone.robot_id)
        self.events.emit("degraded", unresolved=lost, drone_takes=[t.task_id for t in keep])
        await self.team.send(self.book.plan, first=False)  # type: ignore[arg-type]
        self._fire(Trigger.REPLANNED)

    async def _solo(self, keep: list[Any], lost: list[str], kind: RobotKind, robot_id: str) -> None:
        assert self.book.plan is not None
        robots = [r for r in self.team.robots() if r.kind is kind]
        plan, latency_s = await self.planner.alone(
            self.book.plan,
            keep,
            robots,
            current=self.team.current_task(robot_id),
            robot_id=robot_id,
        )
        self.book.give_up(lost)
        self.book.record_plan(plan, latency_s=latency_s)

    # -- the end -------------------------------------------------------------------------
    async def _on_return(self) -> None:
        await self.drone.go_home()
        await self.ground.hold()
        await self.drone.wait_landed()
        self._fire(Trigger.LANDED)

    async def _abort(self, trigger: Trigger, reason: str) -> None:
        self.watch.flying_mission = False
        if self.machine.done:
            return
        with contextlib.suppress(Exception):
            self._fire(trigger, reason=reason)
        self.events.emit("abort", trigger=trigger.value, reason=reason)
        if trigger is not Trigger.DRONE_LOST:
            await self.drone.abort_return()
        try:
            await asyncio.wait_for(self.ground.hold(), 5.0)
        except Exception as exc:
            self.events.emit("command", command="hold", ok=False, error=str(exc))


def planned_occlusions(record: RunRecord) -> list[PlannedOcclusion]:
    """The run's locked occlusion tracks with the robot kinds that visited them."""
    kind_of = {r.robot_id: r.kind.value for r in record.spec.robots}
    return record.knowledge.planned_occlusions(
        [(v.task_id, v.robot_id) for v in record.summary.visits], kind_of
    )
