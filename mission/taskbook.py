"""The task book: every task and request state of a run, and the only place it changes.

The plan in force and its history, which robot served which task, the tasks given up
(unresolved without a visit), the work waiting for the next re-plan (new tasks, tasks
to drop), and the closing of active-perception requests. Each change is one typed
event in the run's log (``plan``, ``visit``, ``unresolved``, ``request_resolved``), so
the log says everything the book decided. Pure bookkeeping: no links, no clock of
its own (mission time comes from the injected clock).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from coglance.fleet.routing import Plan
from coglance.fleet.tasks import RobotKind, Task, request_task_id
from coglance.mission.events import EventLog
from coglance.mission.knowledge import Knowledge
from coglance.mission.pipeline import FrameResult
from coglance.mission.sightings import ActiveRequest, RequestStatus

__all__ = ["TaskBook", "Visit"]


@dataclass(frozen=True, kw_only=True)
class Visit:
    """A robot served a task (its last viewpoint flown or walked)."""

    task_id: str
    robot_id: str
    time_s: float
    reason: str


class TaskBook:
    """Tasks and requests of one run (see the module docstring).

    Parameters
    ----------
    knowledge
        Tracks, sightings and the task mapping (requests live in its ledger).
    events
        The run's event log.
    clock
        Mission seconds.
    """

    def __init__(
        self, *, knowledge: Knowledge, events: EventLog, clock: Callable[[], float]
    ) -> None:
        self.know = knowledge
        self.events = events
        self.clock = clock
        #: The plan in force and every plan of the run, in order.
        self.plan: Plan | None = None
        self.plans: list[Plan] = []
        self.plan_latency_ms: list[float] = []
        self.visits: list[Visit] = []
        self.visited: dict[str, set[str]] = {}  # robot id -> tasks it has served
        #: Tasks closed unresolved without a visit (time limit, a robot lost or home).
        self.given_up: set[str] = set()
        #: Tasks reported unresolved, in the order reported (each once).
        self.unresolved: list[str] = []
        self._pending: list[Task] = []
        self._pending_removed: list[str] = []

    # -- queries ---------------------------------------------------------------------
    @property
    def request_task(self) -> dict[str, str]:
        """task id -> request id."""
        return self.know.request_task

    def done(self) -> set[str]:
        """Tasks no longer open: served by a robot, or given up."""
        return set(self.given_up).union(*self.visited.values())

    def open_tasks(self) -> set[str]:
        """Tasks of the plan in force not yet done."""
        return set() if self.plan is None else set(self.plan.served) - self.done()

    def has_pending(self) -> bool:
        return bool(self._pending or self._pending_removed)

    @property
    def pending_count(self) -> int:
        return len(self._pending)

    def open_requests(self) -> list[ActiveRequest]:
        return self.know.ledger.open_requests()

    def served_by(self, robot_id: str) -> set[str]:
        return self.visited.setdefault(robot_id, set())

    def task_reason(self, task_id: str) -> str:
        """Why a task exists, from the newest plan that held it (a route pushed before a
        re-plan dropped the task can still report passing it)."""
        for plan in reversed(self.plans):
            for t in plan.problem.tasks:
                if t.task_id == task_id:
                    return t.reason
        return ""

    def request_of(self, task_id: str) -> ActiveRequest | None:
        rid = self.request_task.get(task_id)
        return None if rid is None else self.know.ledger.requests.get(rid)

    # -- changes ---------------------------------------------------------------------
    def record_plan(self, plan: Plan, *, latency_s: float) -> None:
        """A new plan is in force; what it leaves out is reported unresolved."""
        self.plan = plan
        self.plans.append(plan)
        self.plan_latency_ms.append(latency_s * 1e3)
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
        self.report_unresolved(u.task_id for u in plan.unserved)

    def visit(self, task_id: str, robot_id: str) -> bool:
        """``robot_id`` served ``task_id`` (once; ``False`` if it had already)."""
        served = self.served_by(robot_id)
        if task_id in served:
            return False
        served.add(task_id)
        reason = self.task_reason(task_id)
        self.visits.append(
            Visit(task_id=task_id, robot_id=robot_id, time_s=self.clock(), reason=reason)
        )
        self.events.emit("visit", task_id=task_id, robot=robot_id, reason=reason)
        return True

    def report_unresolved(self, task_ids: Iterable[str]) -> None:
        """List tasks as unresolved (each once)."""
        for tid in task_ids:
            if tid not in self.unresolved:
                self.unresolved.append(tid)

    def give_up(self, task_ids: Iterable[str]) -> None:
        """Close tasks unresolved without a visit."""
        ids = list(task_ids)
        self.report_unresolved(ids)
        self.given_up.update(ids)

    def add(self, tasks: Iterable[Task]) -> None:
        """New tasks for the next re-plan."""
        self._pending.extend(tasks)

    def drop(self, task_id: str) -> None:
        """A task of the plan to take out at the next re-plan (its request settled)."""
        if task_id not in self._pending_removed:
            self._pending_removed.append(task_id)

    def is_dropping(self, task_id: str) -> bool:
        return task_id in self._pending_removed

    def take_pending(self) -> tuple[list[Task], list[str]]:
        """The new tasks and the tasks to drop since the last re-plan (then cleared);
        drops of tasks the plan does not hold are forgotten."""
        assert self.plan is not None
        known = {t.task_id for t in self.plan.problem.tasks}
        new = list(self._pending)
        removed = [t for t in self._pending_removed if t in known]
        self._pending.clear()
        self._pending_removed.clear()
        return new, removed

    def hand_over(self, kind: RobotKind) -> tuple[list[Task], list[str]]:
        """Open tasks when only robots of ``kind`` are left: the ones they can serve, and
        the ids of the rest, reported unresolved. Pending tasks are taken in."""
        assert self.plan is not None
        done = self.done()
        open_tasks = [
            t for t in (*self.plan.problem.tasks, *self._pending) if t.task_id not in done
        ]
        keep = [t for t in open_tasks if kind in t.allowed_kinds]
        lost = [t.task_id for t in open_tasks if kind not in t.allowed_kinds]
        self._pending.clear()
        self._pending_removed.clear()
        self.report_unresolved(lost)
        return keep, lost

    def close_requests(self, requests: Iterable[ActiveRequest], detail: str) -> None:
        """Close requests as unresolved, each with its ``request_resolved`` event."""
        for r in requests:
            r.status = RequestStatus.UNRESOLVED
            self.events.emit("request_resolved", ref=r.request_id, detail=detail)

    def close_unplanned_requests(self) -> None:
        """With nothing else left to do, close the open requests no route serves: no
        robot will ever look (e.g. no ground viewpoint sees the spot), so waiting for
        them would only run the mission to its time limit."""
        if self.plan is None:
            return
        why: dict[str, str] = {}  # the newest plan's word on each task left out
        for plan in self.plans:
            why.update((u.task_id, f"{u.reason.value}: {u.detail}") for u in plan.unserved)
        for r in self.open_requests():
            tid = request_task_id(r.task_request_id)
            if tid not in self.plan.served:
                self.report_unresolved([tid])
                self.close_requests([r], f"unresolved: not planned ({why.get(tid, 'in no route')})")

    def take_in(
        self,
        res: FrameResult,
        *,
        ground_available: bool,
        current_task: Callable[[str], str | None],
    ) -> bool:
        """Fuse a frame's observations (while executing) and book what follows: new
        occlusions and requests become pending tasks (requests only with a ground robot
        available, else closed unresolved); a request settled meanwhile drops its task
        unless its robot is on it now (``current_task(robot_id)``). Whether anything
        changed."""
        _new, new_reqs = self.know.absorb(res, executing=True)
        occ = self.know.occlusions
        ready = [t.occlusion_id for t in occ.ready(require_confirmation=True)]
        changed = False
        if ready:
            occ.lock(ready)
            for oid in ready:
                self.know.certification_event(oid)
            self.add(self.know.tasks_for(ready, []))
            self.events.emit("new_occlusions", occlusions=ready)
            changed = True
        if new_reqs and ground_available:
            self.add(self.know.tasks_for([], new_reqs))
            changed = True
        elif new_reqs:
            reqs = [self.know.ledger.requests[rid] for rid in new_reqs]
            self.close_requests(reqs, "unresolved: no ground robot")
        open_tasks = self.open_tasks()
        for tid, rid in list(self.request_task.items()):
            req = self.know.ledger.requests.get(rid)
            if req is None or req.open or tid not in open_tasks or self.is_dropping(tid):
                continue
            robot = self.plan.robot_of(tid) if self.plan else None
            if robot is not None and current_task(robot) != tid:
                self.drop(tid)  # settled meanwhile: no visit needed any more
                changed = True
        return changed

    def request_served(self, task_id: str, robot_id: str) -> None:
        """The ground robot passed a request's viewpoint: the request is settled by what
        it saw, or asked again (a new task, from another side)."""
        rid = self.request_task.get(task_id)
        if rid is None:
            return
        ev = self.know.ledger.visited(rid)
        if ev is None:
            return
        if ev.kind == "resolved":
            self.events.emit("request_resolved", ref=rid, detail=ev.detail, robot=robot_id)
            return
        self.events.emit("request", ref=rid, detail=ev.detail, robot=robot_id)
        self.add(self.know.tasks_for([], [rid]))

    def leave_the_rest(self) -> None:
        """End with what is left: open tasks and requests are reported unresolved."""
        left = self.open_tasks()
        self.give_up(sorted(left))
        self.close_requests(self.open_requests(), "unresolved: the mission ended first")
        self._pending.clear()
