"""What a visit costs each robot: viewpoints, leg lengths and the solver's integer matrices.

The routing problem a solver sees is a set of integer matrices, one per robot, over the
nodes ``[start_0 … start_{R-1}, end_0 … end_{R-1}, task_0 … task_{N-1}]``:

* **cost** — the paper's heuristic travel cost: leg length × the robot's weight per
  metre (1 aerial, 10 ground by default), optionally plus the visit's own flight (the
  sweep path) charged on the arc that leaves it; ×100 and rounded (centi-units).
* **time** — leg length / speed + the visit's service time (sweep flight and holds,
  or the ground hold), deciseconds; budgets and the makespan term use it.
* **dist** — leg length + sweep path (charged on leaving), centimetres; route-length
  budgets use it.

Routes are open: the arc to a robot's end node costs nothing unless the robot has a
``return_to_en``. A robot already on its way to a task (re-planning) starts *at* that
task; what it still has to do to get there is a constant prefix on every arc out of
its start, so costs, budgets and the makespan stay true.

Legs come from :class:`fleet.paths.PathPlanner`: ground robots walk around obstacles
grown by their body radius inside the fence shrunk by it; aerial robots fly straight
unless an exclusion zone (or an obstacle taller than the sweep) is in the way, then
around it. Aerial visits are routed at the sweep centre; ground visits at the ground
viewpoint. Everything expensive is memoised in a :class:`TravelModel` that successive
plan revisions share.
"""

from __future__ import annotations

import enum
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from coglance.errors import PlanningError
from coglance.fleet.geo import Geofence, Obstacles
from coglance.fleet.paths import PathPlanner, fence_blockers, fence_inclusion
from coglance.fleet.tasks import Robot, RobotKind, Task
from coglance.fleet.viewpoints import GroundView, SightIndex, Sweep, aerial_sweep, ground_viewpoint

__all__ = [
    "BIG",
    "COST_SCALE",
    "DIST_SCALE",
    "TIME_SCALE",
    "Matrices",
    "Site",
    "TravelModel",
    "UnservedReason",
    "Visit",
    "build_matrices",
]

#: Integer units per cost unit, per second and per metre in the solver's matrices.
COST_SCALE = 100
TIME_SCALE = 10
DIST_SCALE = 100
#: Arcs a robot may never take (into another robot's start, to a task it may not serve).
BIG = 10**12

#: Aerial viewpoints and legs keep this much height above an obstacle of known height.
AIR_VERTICAL_CLEARANCE_M = 2.0
#: A robot position this far past its clearance margin is moved onto free space (noise,
#: a cut corner); farther is refused.
POSITION_TOLERANCE_M = 1.5


class UnservedReason(enum.Enum):
    """Why a task is in no route."""

    NO_CAPABLE_ROBOT = "no_capable_robot"  # no robot of an allowed kind in the team
    NO_VIEWPOINT = "no_viewpoint"  # no usable sweep point / ground viewpoint
    UNREACHABLE = "unreachable"  # no obstacle-free path from the robot
    OVER_BUDGET = "over_budget"  # even alone it does not fit a robot's budget
    BUDGET_EXHAUSTED = "budget_exhausted"  # fits alone, not with the higher-priority tasks
    NOT_WORTH = "not_worth"  # its drop penalty is below its cheapest insertion


@dataclass(frozen=True, kw_only=True)
class Site:
    """The fixed world the plan lives in (ENU metres)."""

    fence: Geofence
    obstacles: Obstacles = field(default_factory=Obstacles)


@dataclass(frozen=True, kw_only=True)
class Visit:
    """How one robot serves one task.

    ``location_en`` is where routing legs end and start; ``service_m``/``service_s``
    the distance and time spent serving; ``unusable`` says why it cannot (``None``
    when it can).
    """

    location_en: tuple[float, float] | None
    service_m: float = 0.0
    service_s: float = 0.0
    sweep: Sweep | None = None
    ground: GroundView | None = None
    unusable: str | None = None


def _planner_key(robot: Robot) -> tuple[object, ...]:
    if robot.kind is RobotKind.GROUND:
        return ("ground", robot.body_radius_m)
    return ("air", robot.fence_margin_m, robot.sweep_alt_m)


class TravelModel:
    """Memoised planners, visits and leg lengths for one :class:`Site`.

    Visits are keyed by ``(task_id, robot_id)`` and kept for the life of the model, so
    a task keeps its viewpoints across plan revisions.
    """

    def __init__(self, site: Site) -> None:
        self.site = site
        self._planners: dict[tuple[object, ...], PathPlanner] = {}
        self._visits: dict[tuple[str, str], Visit] = {}
        self._sight: SightIndex | None = None

    def planner(self, robot: Robot) -> PathPlanner:
        """The robot's free space (shared by robots with the same key)."""
        key = _planner_key(robot)
        p = self._planners.get(key)
        if p is None:
            fence = self.site.fence
            if robot.kind is RobotKind.GROUND:
                blockers = [*fence_blockers(fence), *(o.polygon for o in self.site.obstacles)]
                clearance = robot.body_radius_m
            else:
                tall = [
                    o.polygon
                    for o in self.site.obstacles
                    if o.height_m is not None
                    and o.height_m + AIR_VERTICAL_CLEARANCE_M > robot.sweep_alt_m
                ]
                blockers = [*fence_blockers(fence), *tall]
                clearance = robot.fence_margin_m
            p = PathPlanner(
                inclusion=fence_inclusion(fence), blockers=blockers, clearance_m=clearance
            )
            self._planners[key] = p
        return p

    def start_point(self, robot: Robot, position: Sequence[float]) -> tuple[float, float]:
        """The robot's position, moved onto free space if within the tolerance.

        Free space keeps the robot's clearance (body radius, or the drone's fence margin)
        from the fence and obstacles; a robot may really be inside that margin (a drone
        cuts a corner), so the tolerance is the clearance plus ``POSITION_TOLERANCE_M``
        past it.

        Raises
        ------
        PlanningError
            If the position is further than that from free space.
        """
        planner = self.planner(robot)
        tolerance = POSITION_TOLERANCE_M + planner.clearance_m
        try:
            return planner.nearest_free(position, max_move_m=tolerance)
        except PlanningError as exc:
            raise PlanningError(f"robot {robot.robot_id!r}: {exc}") from exc

    def visit(self, task: Task, robot: Robot, approach_from: Sequence[float]) -> Visit:
        """How ``robot`` serves ``task`` (memoised; ``approach_from`` is used once)."""
        key = (task.task_id, robot.robot_id)
        v = self._visits.get(key)
        if v is None:
            v = self._make_visit(task, robot, approach_from)
            self._visits[key] = v
        return v

    def forget(self, task_id: str) -> None:
        """Drop the memoised visits of a task (it is being replaced)."""
        for key in [k for k in self._visits if k[0] == task_id]:
            del self._visits[key]

    def _make_visit(self, task: Task, robot: Robot, approach_from: Sequence[float]) -> Visit:
        planner = self.planner(robot)
        if robot.kind is RobotKind.AERIAL:
            sweep = aerial_sweep(
                task.target_en, task.footprint, robot, fence=self.site.fence, air=planner
            )
            if not sweep.usable:
                return Visit(
                    location_en=None,
                    sweep=sweep,
                    unusable=f"every sweep point dropped ({sweep.dropped[0].reason})",
                )
            loc = task.target_en
            if not planner.is_free([loc])[0]:
                xy = np.array([vp.en for vp in sweep.viewpoints])
                k = int(np.argmin(np.linalg.norm(xy - np.asarray(loc), axis=1)))
                loc = (float(xy[k, 0]), float(xy[k, 1]))
            length = sweep.path_length_m
            service_s = length / robot.speed_m_s + robot.hold_s * len(sweep.viewpoints)
            return Visit(location_en=loc, service_m=length, service_s=service_s, sweep=sweep)
        if self._sight is None:
            self._sight = SightIndex(self.site.obstacles)
        gv = ground_viewpoint(
            task.footprint,
            task.target_en,
            robot,
            ground=planner,
            obstacles=self.site.obstacles,
            start_en=approach_from,
            sight=self._sight,
            looked_from=task.looked_from_en,
        )
        if gv.viewpoint is None:
            return Visit(location_en=None, ground=gv, unusable=gv.reason)
        return Visit(location_en=gv.viewpoint.en, service_s=robot.hold_s, ground=gv)


@dataclass(frozen=True, kw_only=True)
class Matrices:
    """The integer problem a solver backend sees (see the module docstring).

    Shapes: ``cost``/``time``/``dist`` ``(R, M, M)`` with ``M = 2R + N``;
    ``allowed`` ``(N, R)``; ``penalty`` ``(N,)``; budgets ``(R,)`` with ``-1`` for none;
    ``weight_per_m`` ``(R,)``; ``makespan_coef`` cost per time unit of the longest route.
    Only tasks some robot can serve are included (``task_ids``).
    """

    robot_ids: tuple[str, ...]
    task_ids: tuple[str, ...]
    cost: np.ndarray
    time: np.ndarray
    dist: np.ndarray
    allowed: np.ndarray
    penalty: np.ndarray
    budget_time: np.ndarray
    budget_dist: np.ndarray
    weight_per_m: np.ndarray
    makespan_coef: int
    needs_time: bool
    needs_dist: bool

    @property
    def n_robots(self) -> int:
        return len(self.robot_ids)

    @property
    def n_tasks(self) -> int:
        return len(self.task_ids)

    def start(self, r: int) -> int:
        return r

    def end(self, r: int) -> int:
        return self.n_robots + r

    def node(self, i: int) -> int:
        """Matrix node of task index ``i``."""
        return 2 * self.n_robots + i

    def evaluate(self, routes: Sequence[Sequence[int]]) -> tuple[int, int, int]:
        """``(travel, makespan_term, penalty)`` of routes given as task indices per robot."""
        travel = 0
        span = 0
        served: set[int] = set()
        for r, route in enumerate(routes):
            seq = [self.start(r), *(self.node(i) for i in route), self.end(r)]
            travel += int(sum(self.cost[r, a, b] for a, b in itertools.pairwise(seq)))
            t = int(sum(self.time[r, a, b] for a, b in itertools.pairwise(seq)))
            span = max(span, t)
            served.update(route)
        pen = int(sum(int(self.penalty[i]) for i in range(self.n_tasks) if i not in served))
        return travel, span * self.makespan_coef, pen


@dataclass(frozen=True, kw_only=True)
class Candidates:
    """The matrices plus what was decided before solving: tasks no robot can serve
    (with reasons), each robot's visits and start, and committed stops that already
    exceed a budget (``(task_id, robot_id, "time" | "distance")``)."""

    matrices: Matrices
    unserved: Mapping[str, tuple[UnservedReason, str]]
    visits: Mapping[tuple[str, str], Visit]
    starts: Mapping[str, tuple[float, float]]
    over_budget_commits: tuple[tuple[str, str, str], ...] = ()


def _reason_for(reasons: list[tuple[UnservedReason, str]]) -> tuple[UnservedReason, str]:
    order = [
        UnservedReason.OVER_BUDGET,
        UnservedReason.UNREACHABLE,
        UnservedReason.NO_VIEWPOINT,
        UnservedReason.NO_CAPABLE_ROBOT,
    ]
    best = min(reasons, key=lambda rr: order.index(rr[0]))[0]
    return best, "; ".join(d for _, d in reasons)


def build_matrices(
    travel: TravelModel,
    tasks: Sequence[Task],
    robots: Sequence[Robot],
    *,
    positions: Mapping[str, tuple[float, float]],
    committed: Mapping[str, str],
    used_s: Mapping[str, float],
    used_m: Mapping[str, float],
    makespan_weight_per_s: float,
    drop_penalty: float | None,
    charge_service: bool = False,
) -> Candidates:
    """The solver's matrices for ``tasks`` (minus committed ones) and ``robots``.

    Parameters
    ----------
    positions
        Each robot's current position (ENU).
    committed
        ``robot_id → task_id`` the robot is already heading to; its route starts there.
    used_s, used_m
        Budget already spent per robot (seconds, metres).
    makespan_weight_per_s
        Cost units per second of the longest route.
    drop_penalty
        Cost units per unit of priority for leaving a task out; ``None``: large enough
        that a task is dropped only when no route can take it.
    charge_service
        Whether the visit's own flight (the sweep path) is in the cost (it is always in
        the time and distance matrices).
    """
    by_id = {t.task_id: t for t in tasks}
    committed_ids = set(committed.values())
    free_tasks = [t for t in tasks if t.task_id not in committed_ids]
    R = len(robots)
    starts: dict[str, tuple[float, float]] = {}
    # Committed leg + service (part of the route), and budget already spent (not).
    commit_m = np.zeros(R)
    commit_c = np.zeros(R)
    commit_s = np.zeros(R)
    spent_m = np.zeros(R)
    spent_s = np.zeros(R)
    start_loc: list[tuple[float, float]] = []
    for r, robot in enumerate(robots):
        pos = travel.start_point(robot, positions[robot.robot_id])
        starts[robot.robot_id] = pos
        loc = pos
        spent_m[r] = used_m.get(robot.robot_id, 0.0)
        spent_s[r] = used_s.get(robot.robot_id, 0.0)
        cid = committed.get(robot.robot_id)
        if cid is not None:
            v = travel.visit(by_id[cid], robot, pos)
            if v.location_en is None:
                raise PlanningError(
                    f"robot {robot.robot_id!r} is committed to {cid!r}, which it cannot serve: "
                    f"{v.unusable}"
                )
            d = travel.planner(robot).distance(pos, v.location_en)
            if not np.isfinite(d):
                d = float(np.hypot(*(np.subtract(pos, v.location_en))))  # already on its way
            commit_m[r] = d + v.service_m
            commit_c[r] = d + (v.service_m if charge_service else 0.0)
            commit_s[r] = d / robot.speed_m_s + v.service_s
            loc = v.location_en
        start_loc.append(loc)

    N = len(free_tasks)
    M = 2 * R + N
    cost = np.full((R, M, M), BIG, dtype=np.int64)
    time = np.full((R, M, M), BIG, dtype=np.int64)
    dist = np.full((R, M, M), BIG, dtype=np.int64)
    allowed = np.zeros((N, R), dtype=bool)
    why: list[list[tuple[UnservedReason, str]]] = [[] for _ in range(N)]
    visits: dict[tuple[str, str], Visit] = {}
    budget_time = np.full(R, -1, dtype=np.int64)
    budget_dist = np.full(R, -1, dtype=np.int64)
    warnings: list[tuple[str, str, str]] = []
    for r, robot in enumerate(robots):
        w = robot.weight_per_m
        idx: list[int] = []
        locs: list[tuple[float, float]] = []
        svc_m: list[float] = []
        svc_s: list[float] = []
        for i, t in enumerate(free_tasks):
            if not t.allows(robot):
                why[i].append(
                    (UnservedReason.NO_CAPABLE_ROBOT, f"{robot.robot_id}: not a {_kinds(t)} robot")
                )
                continue
            v = travel.visit(t, robot, starts[robot.robot_id])
            visits[(t.task_id, robot.robot_id)] = v
            if v.location_en is None:
                why[i].append((UnservedReason.NO_VIEWPOINT, f"{robot.robot_id}: {v.unusable}"))
                continue
            idx.append(i)
            locs.append(v.location_en)
            svc_m.append(v.service_m)
            svc_s.append(v.service_s)
        ret = robot.return_to_en
        pts = [start_loc[r], *locs, *([ret] if ret is not None else [])]
        D = travel.planner(robot).distances(pts, memo=True)
        k = len(idx)
        d_start = D[0, 1 : 1 + k]
        d_tt = D[1 : 1 + k, 1 : 1 + k]
        d_ret = D[1 : 1 + k, -1] if ret is not None else np.zeros(k)
        d_start_ret = D[0, -1] if ret is not None else 0.0
        sm = np.asarray(svc_m)
        ss = np.asarray(svc_s)
        charged = sm if charge_service else np.zeros_like(sm)
        # Budget of a single visit: go there, serve, (return).
        alone_m = spent_m[r] + commit_m[r] + d_start + sm + d_ret
        alone_s = spent_s[r] + commit_s[r] + (d_start + d_ret) / robot.speed_m_s + ss
        ok = np.isfinite(d_start) & np.isfinite(d_ret)
        for j, i in enumerate(idx):
            name = robot.robot_id
            if not ok[j]:
                why[i].append(
                    (UnservedReason.UNREACHABLE, f"{name}: no obstacle-free path from its position")
                )
            elif robot.budget_s is not None and alone_s[j] > robot.budget_s:
                why[i].append(
                    (
                        UnservedReason.OVER_BUDGET,
                        f"{name}: needs {alone_s[j]:.0f} s alone, budget {robot.budget_s:.0f} s",
                    )
                )
                ok[j] = False
            elif robot.budget_m is not None and alone_m[j] > robot.budget_m:
                why[i].append(
                    (
                        UnservedReason.OVER_BUDGET,
                        f"{name}: needs {alone_m[j]:.0f} m alone, budget {robot.budget_m:.0f} m",
                    )
                )
                ok[j] = False
        keep = np.flatnonzero(ok)
        gi = np.asarray(idx, dtype=int)[keep]
        allowed[gi, r] = True
        nodes = 2 * R + gi
        s, e = r, R + r
        # task -> task (the visit's own flight charged on leaving it)
        eye = np.eye(len(keep), dtype=bool)
        dtt = d_tt[np.ix_(keep, keep)] + sm[keep][:, None]
        ctt = d_tt[np.ix_(keep, keep)] + charged[keep][:, None]
        dtt_s = d_tt[np.ix_(keep, keep)] / robot.speed_m_s + ss[keep][:, None]
        for a in (dtt, ctt, dtt_s):
            a[eye] = 0.0
        _put(cost, r, nodes, nodes, ctt * w * COST_SCALE)
        _put(time, r, nodes, nodes, dtt_s * TIME_SCALE)
        _put(dist, r, nodes, nodes, dtt * DIST_SCALE)
        # start -> task (the committed prefix rides on every arc out of the start;
        # budgets also count what was spent before this revision)
        ds = commit_m[r] + d_start[keep]
        ds_s = commit_s[r] + d_start[keep] / robot.speed_m_s
        cs = commit_c[r] + d_start[keep]
        _put(cost, r, [s], nodes, (cs * w * COST_SCALE)[None, :])
        _put(time, r, [s], nodes, (ds_s * TIME_SCALE)[None, :])
        _put(dist, r, [s], nodes, (ds * DIST_SCALE)[None, :])
        # task -> end, start -> end
        de = d_ret[keep] + sm[keep]
        ce = d_ret[keep] + charged[keep]
        de_s = d_ret[keep] / robot.speed_m_s + ss[keep]
        _put(cost, r, nodes, [e], (ce * w * COST_SCALE)[:, None])
        _put(time, r, nodes, [e], (de_s * TIME_SCALE)[:, None])
        _put(dist, r, nodes, [e], (de * DIST_SCALE)[:, None])
        cost[r, s, e] = round((commit_c[r] + d_start_ret) * w * COST_SCALE)
        time[r, s, e] = round((commit_s[r] + d_start_ret / robot.speed_m_s) * TIME_SCALE)
        dist[r, s, e] = round((commit_m[r] + d_start_ret) * DIST_SCALE)
        for mat in (cost, time, dist):
            mat[r, s, s] = mat[r, e, e] = 0
        # A committed stop stays even if it no longer fits the remaining budget (the
        # robot is on its way); the budget then only forbids adding anything after it.
        if robot.budget_s is not None:
            left = int(np.floor((robot.budget_s - spent_s[r]) * TIME_SCALE))
            budget_time[r] = max(0, left, int(time[r, s, e]))
            if left < time[r, s, e] and robot.robot_id in committed:
                warnings.append((committed[robot.robot_id], robot.robot_id, "time"))
        if robot.budget_m is not None:
            left = int(np.floor((robot.budget_m - spent_m[r]) * DIST_SCALE))
            budget_dist[r] = max(0, left, int(dist[r, s, e]))
            if left < dist[r, s, e] and robot.robot_id in committed:
                warnings.append((committed[robot.robot_id], robot.robot_id, "distance"))

    coef = round(makespan_weight_per_s * COST_SCALE / TIME_SCALE)
    served: np.ndarray = np.asarray(allowed.any(axis=1), dtype=bool)
    priorities = np.array([t.priority for t in free_tasks]) if N else np.zeros(0)
    penalty = _penalties(cost, time, priorities, coef, drop_penalty)
    unserved: dict[str, tuple[UnservedReason, str]] = {}
    for i, t in enumerate(free_tasks):
        if not served[i]:
            unserved[t.task_id] = _reason_for(why[i])
    keep_t = np.flatnonzero(served)
    nodes_keep = np.concatenate([np.arange(2 * R), 2 * R + keep_t]).astype(int)
    mats = Matrices(
        robot_ids=tuple(r.robot_id for r in robots),
        task_ids=tuple(free_tasks[i].task_id for i in keep_t),
        cost=cost[:, nodes_keep][:, :, nodes_keep],
        time=time[:, nodes_keep][:, :, nodes_keep],
        dist=dist[:, nodes_keep][:, :, nodes_keep],
        allowed=allowed[keep_t],
        penalty=penalty[keep_t],
        budget_time=budget_time,
        budget_dist=budget_dist,
        weight_per_m=np.array([r.weight_per_m for r in robots]),
        makespan_coef=coef,
        needs_time=bool(coef > 0 or (budget_time >= 0).any()),
        needs_dist=bool((budget_dist >= 0).any()),
    )
    return Candidates(
        matrices=mats,
        unserved=unserved,
        visits=visits,
        starts=starts,
        over_budget_commits=tuple(warnings),
    )


def _kinds(t: Task) -> str:
    return "/".join(sorted(k.value for k in t.allowed_kinds))


def _put(
    mat: np.ndarray,
    r: int,
    rows: Sequence[int] | np.ndarray,
    cols: Sequence[int] | np.ndarray,
    vals: np.ndarray,
) -> None:
    if len(rows) == 0 or len(cols) == 0:
        return
    v = np.where(np.isfinite(vals), np.rint(vals), BIG).astype(np.int64)
    mat[r][np.ix_(np.asarray(rows, int), np.asarray(cols, int))] = np.minimum(v, BIG)


def _penalties(
    cost: np.ndarray,
    time: np.ndarray,
    priorities: np.ndarray,
    coef: int,
    drop_penalty: float | None,
) -> np.ndarray:
    n = len(priorities)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if drop_penalty is not None:
        return np.maximum(1, np.rint(priorities * drop_penalty * COST_SCALE)).astype(np.int64)
    finite_c = cost[cost < BIG]
    finite_t = time[time < BIG]
    max_c = int(finite_c.max()) if finite_c.size else 1
    max_t = int(finite_t.max()) if finite_t.size else 1
    # Serving a task can add at most two arcs and two arcs' time to the makespan, so a
    # penalty above that makes dropping it worse than any feasible insertion.
    unit = 1 + 2 * max_c + 2 * coef * max_t
    return np.rint(unit * priorities / priorities.min()).astype(np.int64)
