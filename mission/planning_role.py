"""Planning for a run: the first plan, re-plans while the robots move, and hand-overs.

:class:`PlanningRole` wraps :mod:`coglance.fleet.routing` with the run's site, seed and
limits, and measures each solve. By default solves run off the event loop (telemetry
keeps flowing meanwhile); on a loop with virtual time they run on it, so that a solve
takes no mission time and the same inputs give the same events.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, TypeVar

from coglance.fleet.routing import Objective, Plan, Problem, RobotProgress, Site, SolveParams
from coglance.fleet.routing import replan as routing_replan
from coglance.fleet.routing import solve as routing_solve
from coglance.fleet.tasks import Robot, Task

__all__ = ["PlanningRole", "PlanningSettings"]

T = TypeVar("T")


@dataclass(frozen=True, kw_only=True)
class PlanningSettings:
    makespan_weight_per_s: float = 2.0
    solve_time_limit_s: float = 1.0
    seed: int = 0
    #: Solve in a worker thread (``False``: on the event loop, for virtual time).
    offload: bool = True


class PlanningRole:
    """See the module docstring."""

    def __init__(self, site: Site, settings: PlanningSettings | None = None) -> None:
        self.site = site
        self.settings = settings or PlanningSettings()

    async def _run(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> tuple[T, float]:
        t0 = time.perf_counter()
        if self.settings.offload:
            out = await asyncio.to_thread(fn, *args, **kwargs)
        else:
            out = fn(*args, **kwargs)
        return out, time.perf_counter() - t0

    async def fresh(
        self,
        tasks: Sequence[Task],
        robots: Sequence[Robot],
        committed: dict[str, str] | None = None,
    ) -> tuple[Plan, float]:
        """Solve ``tasks`` for ``robots`` from scratch; the plan and the solve's latency."""
        s = self.settings
        problem = Problem(
            tasks=tuple(tasks),
            robots=tuple(robots),
            site=self.site,
            objective=Objective(makespan_weight_per_s=s.makespan_weight_per_s),
            committed=committed or {},
        )
        params = SolveParams(seed=s.seed, time_limit_s=s.solve_time_limit_s)
        return await self._run(routing_solve, problem, params)

    async def replan(
        self,
        plan: Plan,
        progress: Sequence[RobotProgress],
        *,
        new: Sequence[Task],
        removed: Sequence[str],
    ) -> tuple[Plan, float]:
        """Re-plan ``plan`` from the robots' progress with tasks added and removed."""
        return await self._run(
            routing_replan, plan, list(progress), new_tasks=list(new), removed=list(removed)
        )

    async def alone(
        self,
        previous: Plan,
        tasks: Sequence[Task],
        robots: Sequence[Robot],
        *,
        current: str | None,
        robot_id: str,
    ) -> tuple[Plan, float]:
        """A fresh plan of ``tasks`` for the robots left (the one serving ``current``
        keeps it), one revision above ``previous``, its routes too: the ground agent
        refuses a route revision older than the one it runs (409 stale_revision)."""
        committed = {robot_id: current} if current in {t.task_id for t in tasks} else {}
        plan, latency_s = await self.fresh(tasks, robots, committed)
        rev = previous.revision + 1
        routes = tuple(replace(r, revision=rev) for r in plan.routes)
        return replace(plan, revision=rev, routes=routes), latency_s
