"""Heterogeneous robot routing (HVRP) with re-planning: the planner's public face.

The paper (§Uncertainty Resolution) feeds certified allocation labels and the robots'
positions into an HVRP solved with OR-Tools, minimising total heuristic travel cost
with ground traversal weighted 10× aerial and Euclidean distances. Here the distances
are true obstacle-free path lengths (:mod:`fleet.paths`), routes are open, each robot
may have a time or length budget, every visit has its service time, and tasks that no
route can take are reported with a reason instead of silently disappearing.

The mission controller calls::

    tasks = build_tasks(occlusions, requests)                  # fleet.tasks
    problem = Problem(tasks=tasks, robots=robots, site=Site(fence=..., obstacles=...))
    plan = solve(problem, SolveParams(seed=0, time_limit_s=1.0))
    ...                                                        # robots move
    plan = replan(plan, progress, new_tasks=more, removed=gone)

``plan.routes`` are :class:`fleet.routes.RobotRoute` with the viewpoints of every stop
and, for each leg that must go around something, the detour in ``Stop.approach_en``;
``plan.unserved`` says which tasks are in no route and why; ``plan.diff`` (re-plans)
says what moved between robots and what was added or dropped.

Nothing here reads a clock or does I/O: a time limit is a parameter, and with a
``solution_limit`` and no time limit the same input and seed give the same plan.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType

from coglance.errors import PlanningError
from coglance.fleet.geo import bearing_deg
from coglance.fleet.routes import RobotRoute, Stop, Viewpoint
from coglance.fleet.routing_costs import (
    COST_SCALE,
    TIME_SCALE,
    Candidates,
    Matrices,
    Site,
    TravelModel,
    UnservedReason,
    Visit,
    build_matrices,
)
from coglance.fleet.routing_exact import MAX_ENUMERATED_TASKS, solve_enumerated, solve_exact
from coglance.fleet.routing_ortools import solve_ortools
from coglance.fleet.routing_params import FirstSolution, Metaheuristic, SolveParams, Solver
from coglance.fleet.routing_polish import polish_routes
from coglance.fleet.routing_pyvrp import solve_pyvrp
from coglance.fleet.tasks import Robot, RobotKind, Task

__all__ = [
    "REPLAN_PARAMS",
    "FirstSolution",
    "Metaheuristic",
    "Moved",
    "Objective",
    "Plan",
    "PlanDiff",
    "PlanNote",
    "Problem",
    "RobotProgress",
    "Site",
    "SolveParams",
    "Solver",
    "Unserved",
    "UnservedReason",
    "matrices",
    "replan",
    "solve",
]

_BACKENDS = {Solver.ORTOOLS: solve_ortools, Solver.PYVRP: solve_pyvrp, Solver.EXACT: solve_exact}

#: Re-planning default: OR-Tools local search from the warm start (the previous routes)
#: down to a local optimum, capped at 0.25 s. On the bench's 50-node re-plans this
#: returned in ~60 ms within 0.1 % of a 10 s run (docs/planning.md).
REPLAN_PARAMS = SolveParams(metaheuristic=Metaheuristic.GREEDY_DESCENT, time_limit_s=0.25)


@dataclass(frozen=True, kw_only=True)
class Objective:
    """What the plan minimises besides weighted travel.

    Parameters
    ----------
    makespan_weight_per_s
        Cost units per second of the longest route. ``0`` is the paper's pure sum;
        with the 10× ground weight that sends nearly every ``either`` task to the
        drone while the ground robot idles, so mission time needs a positive weight.
    drop_penalty
        Cost units per unit of priority for leaving a task out. ``None``: above any
        insertion cost, so a task is dropped only when no route can take it (budget).
    charge_sweep_flight
        Also charge the drone's flight *around* a sweep (its path length × weight). The
        paper's objective is travel between occlusions only (``False``); the sweep's
        time and distance always count for budgets and the makespan.
    """

    makespan_weight_per_s: float = 0.0
    drop_penalty: float | None = None
    charge_sweep_flight: bool = False

    def __post_init__(self) -> None:
        if not self.makespan_weight_per_s >= 0:
            raise PlanningError(
                f"makespan_weight_per_s must be >= 0, got {self.makespan_weight_per_s}"
            )
        if self.drop_penalty is not None and not self.drop_penalty > 0:
            raise PlanningError(f"drop_penalty must be > 0 or None, got {self.drop_penalty}")


def _frozen_map(m: Mapping[str, object] | None) -> Mapping[str, object]:
    return MappingProxyType(dict(m or {}))


@dataclass(frozen=True, kw_only=True)
class Problem:
    """One routing problem: tasks, robots (at their current positions) and the site.

    Parameters
    ----------
    tasks
        Nodes to visit (:func:`fleet.tasks.build_tasks`).
    robots
        The team, at their current positions.
    site
        Fence and obstacles.
    objective
        Makespan weight and drop penalty.
    committed
        ``robot_id → task_id`` each robot is already heading to (re-planning): it stays
        that robot's first stop.
    used_s, used_m
        Budget each robot has already spent (seconds, metres).
    travel
        Memoised planners, viewpoints and legs; shared by successive revisions
        (created when not given).

    Raises
    ------
    PlanningError
        For duplicate ids, an unknown committed task or robot, or a task committed
        to a robot that may not serve it.
    """

    tasks: tuple[Task, ...]
    robots: tuple[Robot, ...]
    site: Site
    objective: Objective = field(default_factory=Objective)
    committed: Mapping[str, str] = field(default_factory=dict)
    used_s: Mapping[str, float] = field(default_factory=dict)
    used_m: Mapping[str, float] = field(default_factory=dict)
    travel: TravelModel | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "tasks", tuple(self.tasks))
        object.__setattr__(self, "robots", tuple(self.robots))
        for name in ("committed", "used_s", "used_m"):
            object.__setattr__(self, name, _frozen_map(getattr(self, name)))
        if not self.robots:
            raise PlanningError("a routing problem needs at least one robot")
        _unique([t.task_id for t in self.tasks], "task")
        _unique([r.robot_id for r in self.robots], "robot")
        robots = {r.robot_id: r for r in self.robots}
        tasks = {t.task_id: t for t in self.tasks}
        for rid, tid in self.committed.items():
            if rid not in robots:
                raise PlanningError(f"committed: unknown robot {rid!r}; robots: {sorted(robots)}")
            if tid not in tasks:
                raise PlanningError(f"committed: robot {rid!r} is heading to unknown task {tid!r}")
            if not tasks[tid].allows(robots[rid]):
                raise PlanningError(
                    f"committed: robot {rid!r} ({robots[rid].kind.value}) may not serve "
                    f"{tid!r} (allowed: {sorted(k.value for k in tasks[tid].allowed_kinds)})"
                )
        _unique(list(self.committed.values()), "committed task")
        for name in ("used_s", "used_m"):
            for rid, v in getattr(self, name).items():
                if rid not in robots or not v >= 0:
                    raise PlanningError(f"{name}: {rid!r} → {v!r}; need a known robot and >= 0")
        if self.travel is None:
            object.__setattr__(self, "travel", TravelModel(self.site))

    def task(self, task_id: str) -> Task:
        for t in self.tasks:
            if t.task_id == task_id:
                return t
        raise KeyError(task_id)

    def robot(self, robot_id: str) -> Robot:
        for r in self.robots:
            if r.robot_id == robot_id:
                return r
        raise KeyError(robot_id)


def _unique(ids: list[str], what: str) -> None:
    seen: set[str] = set()
    dup = sorted({i for i in ids if i in seen or seen.add(i)})  # type: ignore[func-returns-value]
    if dup:
        raise PlanningError(f"duplicate {what} ids: {dup}")


@dataclass(frozen=True, kw_only=True)
class RobotProgress:
    """Where a robot is in its route when a re-plan is asked for.

    Parameters
    ----------
    robot_id
        Which robot.
    position_en
        Where it is now (ENU).
    visited
        Tasks it has completed since the plan was made (they leave the problem).
    current_task_id
        The task it is heading to or serving now; it stays its first stop.
    used_s, used_m
        Budget spent so far in the mission (seconds, metres).
    """

    robot_id: str
    position_en: tuple[float, float]
    visited: frozenset[str] = frozenset()
    current_task_id: str | None = None
    used_s: float = 0.0
    used_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "visited", frozenset(self.visited))
        if self.current_task_id is not None and self.current_task_id in self.visited:
            raise PlanningError(
                f"robot {self.robot_id!r}: current task {self.current_task_id!r} is also "
                "listed as visited"
            )


@dataclass(frozen=True, kw_only=True)
class Unserved:
    """A task in no route, and why (``detail`` names each robot's obstacle)."""

    task_id: str
    reason: UnservedReason
    detail: str


@dataclass(frozen=True, kw_only=True)
class PlanNote:
    """Something the operator should know about a served task (degraded sweep …)."""

    task_id: str
    robot_id: str
    message: str


@dataclass(frozen=True, kw_only=True)
class Moved:
    task_id: str
    from_robot: str
    to_robot: str


@dataclass(frozen=True, kw_only=True)
class PlanDiff:
    """What changed from the previous revision.

    ``added``: new tasks; ``removed``: tasks taken out on request; ``completed``:
    tasks reported visited; ``moved``: served in both and by another robot now;
    ``newly_unserved``/``newly_served``: old tasks that left/joined the routes.
    """

    previous_revision: int
    added: tuple[str, ...] = ()
    removed: tuple[str, ...] = ()
    completed: tuple[str, ...] = ()
    moved: tuple[Moved, ...] = ()
    newly_unserved: tuple[str, ...] = ()
    newly_served: tuple[str, ...] = ()

    @property
    def reassigned(self) -> bool:
        """Whether any task changed robot or left/joined the routes."""
        return bool(self.moved or self.newly_unserved or self.newly_served)


@dataclass(frozen=True, kw_only=True)
class Plan:
    """A solved plan revision.

    Parameters
    ----------
    revision
        0 for :func:`solve`, previous + 1 for :func:`replan`.
    routes
        One :class:`RobotRoute` per robot, in the problem's robot order.
    unserved
        Tasks in no route, with reasons.
    cost
        Objective without drop penalties, cost units (weighted metres): travel plus
        the makespan term.
    travel_cost
        Weighted travel, cost units (the paper's objective).
    makespan_s
        Longest route time from now (travel + service), seconds.
    route_time_s
        Route time per robot, seconds.
    objective_units
        ``cost`` in the solver's integer units (×100), for exact comparisons.
    notes
        Degraded sweeps, moved viewpoints, larger standoffs.
    diff
        Changes from the previous revision (``None`` for revision 0).
    problem
        The problem solved (carries the shared memo for re-planning).
    params
        How it was searched.
    """

    revision: int
    routes: tuple[RobotRoute, ...]
    unserved: tuple[Unserved, ...]
    cost: float
    travel_cost: float
    makespan_s: float
    route_time_s: Mapping[str, float]
    objective_units: int
    notes: tuple[PlanNote, ...]
    diff: PlanDiff | None
    problem: Problem = field(repr=False, compare=False)
    params: SolveParams = field(repr=False, compare=False)

    def route(self, robot_id: str) -> RobotRoute:
        for r in self.routes:
            if r.robot_id == robot_id:
                return r
        raise KeyError(robot_id)

    @property
    def assignment(self) -> dict[str, tuple[str, ...]]:
        """``robot_id → task ids`` in visiting order."""
        return {r.robot_id: r.task_ids for r in self.routes}

    @property
    def served(self) -> frozenset[str]:
        return frozenset(t for r in self.routes for t in r.task_ids)

    def visit(self, task_id: str, robot_id: str) -> Visit:
        """How ``robot_id`` serves ``task_id``: its sweep or ground view (why not, if not)."""
        assert self.problem.travel is not None
        robot = self.problem.robot(robot_id)
        return self.problem.travel.visit(self.problem.task(task_id), robot, robot.position_en)

    def robot_of(self, task_id: str) -> str | None:
        for r in self.routes:
            if task_id in r.task_ids:
                return r.robot_id
        return None


# -- solving ---------------------------------------------------------------------------


def _candidates(problem: Problem) -> Candidates:
    assert problem.travel is not None
    return build_matrices(
        problem.travel,
        problem.tasks,
        problem.robots,
        positions={r.robot_id: r.position_en for r in problem.robots},
        committed=problem.committed,
        used_s=problem.used_s,
        used_m=problem.used_m,
        makespan_weight_per_s=problem.objective.makespan_weight_per_s,
        drop_penalty=problem.objective.drop_penalty,
        charge_service=problem.objective.charge_sweep_flight,
    )


def matrices(problem: Problem) -> Matrices:
    """The integer problem the solver backends see (for explanations and oracles)."""
    return _candidates(problem).matrices


def solve(problem: Problem, params: SolveParams | None = None) -> Plan:
    """Plan revision 0 for ``problem``.

    Raises
    ------
    PlanningError
        For an unusable setup (e.g. a sweep altitude above the fence ceiling, a robot
        far inside an obstacle, a solver option the problem does not support). A
        feasible-but-hard instance never raises: what cannot be served is reported.
    """
    return _solve(problem, params or SolveParams(), initial=None, revision=0, previous=None)


def _solve(
    problem: Problem,
    params: SolveParams,
    *,
    initial: Mapping[str, Sequence[str]] | None,
    revision: int,
    previous: tuple[Plan, PlanDiff] | None,
) -> Plan:
    cand = _candidates(problem)
    m = cand.matrices
    warm = None
    if initial is not None and params.warm_start:
        pos = {t: i for i, t in enumerate(m.task_ids)}
        warm = [
            [pos[t] for t in initial.get(rid, ()) if t in pos and m.allowed[pos[t], r]]
            for r, rid in enumerate(m.robot_ids)
        ]
    if m.n_tasks <= MAX_ENUMERATED_TASKS:
        routes_idx = solve_enumerated(m)  # nothing for a local search to explore
    else:
        routes_idx = _BACKENDS[params.solver](m, params, warm)
    if params.polish and not params.first_solution_only and params.solver is not Solver.EXACT:
        routes_idx = polish_routes(m, routes_idx)
    travel, span_term, _ = m.evaluate(routes_idx)
    unserved = _unserved(problem, cand, m, routes_idx)
    routes, notes = _routes(problem, cand, m, routes_idx, revision)
    notes = (
        *(
            PlanNote(
                task_id=tid,
                robot_id=rid,
                message=f"the committed stop alone exceeds {rid}'s remaining {what} budget",
            )
            for tid, rid, what in cand.over_budget_commits
        ),
        *notes,
    )
    times = {
        rid: _route_time(m, r, routes_idx[r]) / TIME_SCALE for r, rid in enumerate(m.robot_ids)
    }
    plan = Plan(
        revision=revision,
        routes=routes,
        unserved=unserved,
        cost=(travel + span_term) / COST_SCALE,
        travel_cost=travel / COST_SCALE,
        makespan_s=max(times.values(), default=0.0),
        route_time_s=MappingProxyType(times),
        objective_units=travel + span_term,
        notes=notes,
        diff=None,
        problem=problem,
        params=params,
    )
    if previous is not None:
        plan = replace(plan, diff=_diff(previous[0], plan, previous[1]))
    return plan


def _route_time(m: Matrices, r: int, route: Sequence[int]) -> int:
    seq = [m.start(r), *(m.node(i) for i in route), m.end(r)]
    return int(sum(int(m.time[r, a, b]) for a, b in itertools.pairwise(seq)))


def _unserved(
    problem: Problem, cand: Candidates, m: Matrices, routes: list[list[int]]
) -> tuple[Unserved, ...]:
    served = {i for route in routes for i in route}
    out = [Unserved(task_id=t, reason=r, detail=d) for t, (r, d) in cand.unserved.items()]
    budgets = [
        f"{rid} (budget {_budget_text(problem.robot(rid))})"
        for r, rid in enumerate(m.robot_ids)
        if m.budget_time[r] >= 0 or m.budget_dist[r] >= 0
    ]
    for i, tid in enumerate(m.task_ids):
        if i in served:
            continue
        able = [m.robot_ids[r] for r in range(m.n_robots) if m.allowed[i, r]]
        if budgets and problem.objective.drop_penalty is None:
            out.append(
                Unserved(
                    task_id=tid,
                    reason=UnservedReason.BUDGET_EXHAUSTED,
                    detail=(
                        f"fits {', '.join(able)} alone but not with the tasks kept; "
                        f"budgets: {', '.join(budgets)}"
                    ),
                )
            )
        else:
            out.append(
                Unserved(
                    task_id=tid,
                    reason=UnservedReason.NOT_WORTH,
                    detail=(
                        f"its drop penalty ({m.penalty[i] / COST_SCALE:.1f}) is below the "
                        f"cheapest way to add it to {', '.join(able)}"
                    ),
                )
            )
    order = {t.task_id: k for k, t in enumerate(problem.tasks)}
    return tuple(sorted(out, key=lambda u: order[u.task_id]))


def _budget_text(robot: Robot) -> str:
    parts = []
    if robot.budget_s is not None:
        parts.append(f"{robot.budget_s:g} s")
    if robot.budget_m is not None:
        parts.append(f"{robot.budget_m:g} m")
    return ", ".join(parts)


def _routes(
    problem: Problem, cand: Candidates, m: Matrices, routes_idx: list[list[int]], revision: int
) -> tuple[tuple[RobotRoute, ...], tuple[PlanNote, ...]]:
    assert problem.travel is not None
    out: list[RobotRoute] = []
    notes: list[PlanNote] = []
    for r, robot in enumerate(problem.robots):
        order = [m.task_ids[i] for i in routes_idx[r]]
        c = problem.committed.get(robot.robot_id)
        if c is not None:
            order.insert(0, c)
        planner = problem.travel.planner(robot)
        prev = cand.starts[robot.robot_id]
        heading: float | None = None
        stops: list[Stop] = []
        for tid in order:
            task = problem.task(tid)
            visit = problem.travel.visit(task, robot, prev)
            vps = _viewpoints(visit, prev, heading)
            path = planner.path(prev, vps[0].en)
            approach = path[1:-1] if path is not None else ()
            if path is None:
                notes.append(
                    PlanNote(
                        task_id=tid,
                        robot_id=robot.robot_id,
                        message="no obstacle-free leg found to the first viewpoint; straight",
                    )
                )
            stops.append(
                Stop(
                    task_id=tid,
                    reason=task.reason,
                    target_e_m=task.target_en[0],
                    target_n_m=task.target_en[1],
                    viewpoints=vps,
                    approach_en=approach,
                )
            )
            notes.extend(_visit_notes(tid, robot, visit))
            if len(vps) > 1:
                heading = bearing_deg(vps[-2].en, vps[-1].en)
            elif path is not None and len(path) > 1:
                heading = bearing_deg(path[-2], path[-1])
            prev = vps[-1].en
        out.append(
            RobotRoute(
                robot_id=robot.robot_id,
                kind=robot.kind.value,
                revision=revision,
                stops=tuple(stops),
            )
        )
    return tuple(out), tuple(notes)


def _viewpoints(
    visit: Visit, prev: tuple[float, float], heading: float | None
) -> tuple[Viewpoint, ...]:
    if visit.sweep is not None:
        return visit.sweep.ordered_from(prev, heading)
    assert visit.ground is not None and visit.ground.viewpoint is not None
    return (visit.ground.viewpoint,)


def _visit_notes(tid: str, robot: Robot, visit: Visit) -> list[PlanNote]:
    out: list[PlanNote] = []
    rid = robot.robot_id
    if visit.sweep is not None:
        s = visit.sweep
        if s.degraded:
            out.append(
                PlanNote(
                    task_id=tid,
                    robot_id=rid,
                    message=(
                        f"degraded sweep: {len(s.viewpoints)} usable viewpoints "
                        f"(< {s.min_points}); dropped: "
                        + "; ".join(f"{d.bearing_deg:g}°: {d.reason}" for d in s.dropped)
                    ),
                )
            )
        elif s.dropped:
            out.append(
                PlanNote(
                    task_id=tid,
                    robot_id=rid,
                    message=f"{len(s.dropped)} sweep viewpoint(s) dropped: "
                    + "; ".join(f"{d.bearing_deg:g}°: {d.reason}" for d in s.dropped),
                )
            )
        if s.moved:
            out.append(
                PlanNote(
                    task_id=tid,
                    robot_id=rid,
                    message=f"{len(s.moved)} sweep viewpoint(s) moved inward: "
                    + "; ".join(
                        f"{mv.bearing_deg:g}° to {mv.to_radius_m:.1f} m ({mv.reason})"
                        for mv in s.moved
                    ),
                )
            )
    elif visit.ground is not None and robot.kind is RobotKind.GROUND:
        g = visit.ground
        if g.standoff_m is not None and g.standoff_m > robot.standoff_m + 1e-9:
            out.append(
                PlanNote(
                    task_id=tid,
                    robot_id=rid,
                    message=(
                        f"ground viewpoint at {g.standoff_m:g} m standoff (nothing usable at "
                        f"{robot.standoff_m:g} m)"
                    ),
                )
            )
    return out


# -- re-planning -----------------------------------------------------------------------


def _committed(
    previous: Plan, prog: dict[str, RobotProgress], *, gone: set[str], remaining: set[str]
) -> dict[str, str]:
    """Which task each robot stays committed to as its first stop.

    A robot heading to a task that is already done (another robot visited it while this
    one was on its way) or removed is held to nothing. Two robots heading to one task
    (a robot still flying its old route to a task a re-plan gave the other one) leave it
    to the robot the previous plan routed it to.
    """
    owner = {tid: r.robot_id for r in previous.routes for tid in r.task_ids}
    heading: dict[str, list[str]] = {}
    for rid in sorted(prog):
        cur = prog[rid].current_task_id
        if cur is None or cur in gone:
            continue
        if cur not in remaining:
            raise PlanningError(f"robot {rid!r} is heading to unknown task {cur!r}")
        heading.setdefault(cur, []).append(rid)
    committed: dict[str, str] = {}
    for tid, rids in heading.items():
        if len(rids) > 1:
            if owner.get(tid) not in rids:
                raise PlanningError(
                    f"robots {rids} are all heading to {tid!r}, which the plan gave to "
                    f"{owner.get(tid)!r}"
                )
            rids = [owner[tid]]
        committed[rids[0]] = tid
    return committed


def replan(
    previous: Plan,
    progress: Mapping[str, RobotProgress] | Iterable[RobotProgress],
    *,
    new_tasks: Iterable[Task] = (),
    removed: Iterable[str] = (),
    params: SolveParams | None = None,
) -> Plan:
    """The next revision of ``previous`` after the robots moved and the task set changed.

    Visited tasks leave the problem; each robot keeps the task it is heading to as its
    first stop; the previous routes warm-start the search (``params.warm_start``); the
    new plan's ``diff`` says what changed.

    Parameters
    ----------
    previous
        The plan being executed.
    progress
        Per robot: position, visited tasks, current task, budget spent. A robot
        without an entry has not moved and visited nothing.
    new_tasks
        Tasks to add. Their ids must be new, unless the same id is in ``removed``:
        that replaces the task (e.g. a refined footprint) and recomputes its viewpoints.
    removed
        Task ids to take out (e.g. an occlusion found to be a false positive). A
        removed task is not kept as a first stop even if a robot is heading to it.
    params
        Search parameters; ``None``: :data:`REPLAN_PARAMS` with the previous plan's seed.

    Raises
    ------
    PlanningError
        For unknown robots or task ids, a new task whose id exists, a task two robots
        are heading to that the plan gave to neither, or a current task the robot may
        not serve. Nothing is changed (plans are values). A robot heading to a task
        another robot has visited is held to nothing; two robots heading to one task
        leave it to the one the plan routed it to.
    """
    prob = previous.problem
    prog = _progress_map(progress)
    robots = {r.robot_id: r for r in prob.robots}
    unknown = sorted(set(prog) - set(robots))
    if unknown:
        raise PlanningError(f"progress for unknown robots {unknown}; robots: {sorted(robots)}")
    known = {t.task_id for t in prob.tasks}
    visited: set[str] = set()
    for p in prog.values():
        bad = sorted(p.visited - known)
        if bad:
            raise PlanningError(f"robot {p.robot_id!r} reports unknown visited tasks {bad}")
        visited |= p.visited
    removed_set = set(removed)
    bad = sorted(removed_set - known)
    if bad:
        raise PlanningError(f"cannot remove unknown tasks {bad}")
    added = tuple(new_tasks)
    clash = sorted({t.task_id for t in added} & (known - removed_set))
    if clash:
        raise PlanningError(
            f"new tasks reuse existing ids {clash}; give new ids, or remove the old task "
            "in the same call to replace it"
        )
    gone = visited | removed_set
    assert prob.travel is not None
    for t in added:
        if t.task_id in removed_set:  # replaced: its viewpoints must be recomputed
            prob.travel.forget(t.task_id)
    tasks = tuple(t for t in prob.tasks if t.task_id not in gone) + added
    remaining = {t.task_id for t in tasks}
    committed = _committed(previous, prog, gone=gone, remaining=remaining)
    new_robots = tuple(
        replace(r, position_en=prog[r.robot_id].position_en) if r.robot_id in prog else r
        for r in prob.robots
    )
    used_s = {rid: p.used_s for rid, p in prog.items()}
    used_m = {rid: p.used_m for rid, p in prog.items()}
    problem = Problem(
        tasks=tasks,
        robots=new_robots,
        site=prob.site,
        objective=prob.objective,
        committed=committed,
        used_s={**prob.used_s, **used_s},
        used_m={**prob.used_m, **used_m},
        travel=prob.travel,
    )
    skip = gone | set(committed.values())
    initial = {r.robot_id: [t for t in r.task_ids if t not in skip] for r in previous.routes}
    diff_seed = PlanDiff(
        previous_revision=previous.revision,
        added=tuple(t.task_id for t in added),
        removed=tuple(sorted(removed_set)),
        completed=tuple(sorted(visited)),
    )
    return _solve(
        problem,
        params or replace(REPLAN_PARAMS, seed=previous.params.seed),
        initial=initial,
        revision=previous.revision + 1,
        previous=(previous, diff_seed),
    )


def _progress_map(
    progress: Mapping[str, RobotProgress] | Iterable[RobotProgress],
) -> dict[str, RobotProgress]:
    items = list(progress.values()) if isinstance(progress, Mapping) else list(progress)
    out: dict[str, RobotProgress] = {}
    for p in items:
        if p.robot_id in out:
            raise PlanningError(f"two progress entries for robot {p.robot_id!r}")
        out[p.robot_id] = p
    return out


def _diff(previous: Plan, plan: Plan, seed: PlanDiff) -> PlanDiff:
    before = {t: r for r, ts in previous.assignment.items() for t in ts}
    after = {t: r for r, ts in plan.assignment.items() for t in ts}
    old_tasks = (
        {t.task_id for t in previous.problem.tasks} - set(seed.removed) - set(seed.completed)
    )
    moved = tuple(
        Moved(task_id=t, from_robot=before[t], to_robot=after[t])
        for t in sorted(before.keys() & after.keys())
        if before[t] != after[t]
    )
    return replace(
        seed,
        moved=moved,
        newly_unserved=tuple(sorted(t for t in old_tasks if t in before and t not in after)),
        newly_served=tuple(sorted(t for t in old_tasks if t not in before and t in after)),
    )
