"""The robots of a run and what they report, turned into the task book's terms.

:class:`Team` holds the drone's and the quadruped's roles, the task book and the
perception pipeline: it sends a plan to both robots, runs perception on every frame
they bring back and books what follows (sightings, requests, new occlusions, visits),
and tells the planner where each robot is and what it serves now.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from coglance.clock import Clock
from coglance.fleet.routing import Plan, RobotProgress
from coglance.fleet.tasks import Robot
from coglance.mission.controller import State
from coglance.mission.drone_role import DroneRole, Passed
from coglance.mission.drone_watch import DroneWatch
from coglance.mission.ground_role import GroundLook, GroundRole, GroundServed, PushRefused
from coglance.mission.knowledge import Knowledge
from coglance.mission.pipeline import Pipeline
from coglance.mission.run_types import RunSummary
from coglance.mission.survey import SURVEY_TASK
from coglance.mission.taskbook import TaskBook

__all__ = ["Team"]


class Team:
    """See the module docstring. ``margin_m``: the drone's planning margin inside the
    fence."""

    def __init__(
        self,
        *,
        drone: DroneRole,
        ground: GroundRole,
        book: TaskBook,
        knowledge: Knowledge,
        pipeline: Pipeline,
        clock: Clock,
        margin_m: float,
    ) -> None:
        self.drone = drone
        self.ground = ground
        self.book = book
        self.know = knowledge
        self.pipeline = pipeline
        self.clock = clock
        self.margin_m = margin_m

    @property
    def watch(self) -> DroneWatch:
        return self.drone.watch

    def robots(self) -> list[Robot]:
        out = [self.drone.robot(self.margin_m)]
        if self.ground.active:
            out.append(self.ground.robot())
        return out

    async def send(self, plan: Plan, *, first: bool) -> None:
        """Send a plan to both robots (the drone's mission, the ground route)."""
        b = self.book
        if not self.drone.home:
            aerial = plan.route(self.drone.robot_id)
            self.drone_passed(
                await self.drone.fly(aerial, first=first, served=b.served_by(self.drone.robot_id))
            )
        if self.ground.active and self.ground.robot_id is not None:
            groute = plan.route(self.ground.robot_id)
            if groute.stops:
                self.ground_did(
                    await self.ground.push(groute, request_tasks=set(b.request_task), done=b.done())
                )

    def ground_available(self) -> bool:
        return self.ground.active

    def current_task(self, robot_id: str) -> str | None:
        served = self.book.served_by(robot_id)
        if robot_id != self.drone.robot_id:
            return self.ground.current_task(served)
        tid, _vp = self.watch.current_item()
        if not self.watch.busy() or tid is None or tid == SURVEY_TASK or tid in served:
            return None
        return tid

    def take_in(self, frame: Any, robot_id: str) -> bool:
        res = self.pipeline.process(frame, robot_id=robot_id, time_s=self.clock())
        return self.book.take_in(
            res, ground_available=self.ground_available(), current_task=self.current_task
        )

    def drone_passed(self, passed: Iterable[Passed]) -> bool:
        changed = False
        for p in passed:
            if p.frame is not None:
                changed |= self.take_in(p.frame, self.drone.robot_id)
            if p.served is not None:
                changed |= self.book.visit(p.served, self.drone.robot_id)
        return changed

    def ground_did(self, outcomes: Iterable[Any]) -> bool:
        b, rid = self.book, self.ground.robot_id or ""
        changed = False
        for o in outcomes:
            if isinstance(o, GroundLook):
                req = b.request_of(o.task_id) if o.task_id is not None else None
                if req is not None and o.frame.pose is not None:
                    self.know.ledger.looked(
                        req.request_id, (o.frame.pose.east_m, o.frame.pose.north_m)
                    )
                changed |= self.take_in(o.frame, rid)
            elif isinstance(o, GroundServed):
                b.visit(o.task_id, rid)
                b.request_served(o.task_id, rid)
                changed = True
            elif isinstance(o, PushRefused):
                b.give_up(o.task_ids)
                reqs = [r for t in o.task_ids if (r := b.request_of(t)) is not None and r.open]
                b.close_requests(reqs, "unresolved: the ground agent refused the route")
        return changed

    async def poll_ground(self) -> bool:
        b = self.book
        rid = self.ground.robot_id or ""

        def still_open(task_id: str) -> bool:
            req = b.request_of(task_id)
            return req is not None and req.open

        outcomes = await self.ground.poll(
            request_tasks=set(b.request_task),
            request_open=still_open,
            served=b.served_by(rid),
            done=b.done(),
        )
        return self.ground_did(outcomes)

    def progress(self) -> list[RobotProgress]:
        plan = self.book.plan
        assert plan is not None
        known = {t.task_id for t in plan.problem.tasks}
        now = {r.robot_id: r for r in self.robots()}
        out = []
        for r in plan.problem.robots:
            en = now[r.robot_id].position_en if r.robot_id in now else r.position_en
            visited = frozenset(self.book.served_by(r.robot_id) & known)
            cur = self.current_task(r.robot_id)
            out.append(
                RobotProgress(
                    robot_id=r.robot_id,
                    position_en=en,
                    visited=visited,
                    # done, or a task an earlier re-plan dropped that the robot's
                    # route (pushed before that re-plan reached it) still leads to
                    current_task_id=None if cur in visited or cur not in known else cur,
                )
            )
        return out

    def status(self, state: str, note: str) -> dict[str, Any]:
        """A small status dict for the live view."""
        pose, gs = self.watch.pose, self.ground.status
        pos = None if pose is None else pose.position
        return {
            "t_s": self.clock(),
            "state": state,
            "drone": None if pos is None else (pos.e_m, pos.n_m, pos.alt_rel_m),
            "ground": None if gs is None else (gs.e_m, gs.n_m, gs.state.value),
            "tasks_left": len(self.book.open_tasks()),
            "requests_open": len(self.book.open_requests()),
            "finds": len(self.know.ledger.people()),
            "note": note,
        }

    def summary(self, state: State, reason: str) -> RunSummary:
        """What the run did (replacements judged now, at its end)."""
        d, g, b = self.drone, self.ground, self.book
        reflown, skipped = d.outcomes(b.served_by(d.robot_id))
        return RunSummary(
            final_state=state,
            reason=reason,
            plans=b.plans,
            visits=b.visits,
            replans=d.replacements,
            perception_ms=self.know.perception_ms,
            plan_latency_ms=b.plan_latency_ms,
            drone_track=self.watch.track,
            ground_track=g.track,
            aerial_missions=d.missions,
            ground_routes=g.routes,
            unresolved_tasks=b.unresolved,
            ground_degraded=g.degraded,
            mission_time_s=self.clock(),
            reflown_viewpoints=reflown,
            skipped_viewpoints=skipped,
        )
