"""HVRP routing: allocation rules, optimality, unserved reasons, legs, re-planning."""

from __future__ import annotations

import itertools
from dataclasses import replace

import pytest
from shapely.geometry import LineString, box

from coglance.errors import PlanningError
from coglance.fleet.geo import Geofence
from coglance.fleet.routing import (
    Metaheuristic,
    Moved,
    Objective,
    Problem,
    RobotProgress,
    Site,
    SolveParams,
    Solver,
    UnservedReason,
    replan,
    solve,
)
from coglance.fleet.tasks import OcclusionTarget, Request, RobotKind, build_tasks
from coglance.labels import PlatformLabel
from tests.fleet.routing_scenarios import (
    drone,
    open_field,
    quadruped,
    random_problem,
    square,
    walled_yard,
)

#: Deterministic and quick: a solution limit, no clock.
FAST = SolveParams(time_limit_s=None, solution_limit=300)
PYVRP_FAST = SolveParams(solver=Solver.PYVRP, time_limit_s=None, solution_limit=300)


def occ(oid: str, c, label=PlatformLabel.EITHER, **kw) -> OcclusionTarget:
    return OcclusionTarget(occlusion_id=oid, footprint=square(*c), label=label, **kw)


def polyline(start, stop):
    return [start, *stop.approach_en, stop.viewpoints[0].en]


# -- allocation rules ------------------------------------------------------------------


@pytest.mark.parametrize("params", [FAST, PYVRP_FAST], ids=["ortools", "pyvrp"])
def test_each_node_is_served_only_by_the_kinds_its_label_allows(params) -> None:
    problem = random_problem(4, 30, abstain_p=0.2)
    plan = solve(problem, params)
    assert not plan.unserved
    assert plan.served == {t.task_id for t in problem.tasks}
    uav, spot = plan.route("uav").task_ids, plan.route("spot").task_ids
    for t in problem.tasks:
        if t.label is PlatformLabel.GROUND:
            assert t.task_id in spot and t.task_id not in uav
    for t in problem.tasks:
        if t.label in (PlatformLabel.BOTH, None):  # both and abstained: one node each
            base = f"occ-{t.source_id}"
            assert f"{base}/aerial" in uav and f"{base}/ground" in spot
    for route, robot in zip(plan.routes, problem.robots, strict=True):
        assert route.kind == robot.kind.value and route.revision == 0
        for stop in route.stops:
            task = problem.task(stop.task_id)
            assert robot.kind in task.allowed_kinds
            assert stop.reason == task.reason and stop.target_en == task.target_en


def test_stops_carry_eight_sweep_viewpoints_or_one_ground_viewpoint() -> None:
    problem = random_problem(1, 12)
    plan = solve(problem, FAST)
    for stop in plan.route("uav").stops:
        assert len(stop.viewpoints) == 8 and {vp.alt_m for vp in stop.viewpoints} == {10.0}
    for stop in plan.route("spot").stops:
        assert len(stop.viewpoints) == 1 and stop.viewpoints[0].alt_m == 0.0
    assert plan.makespan_s == max(plan.route_time_s.values())
    assert plan.cost == plan.travel_cost  # no makespan term


# -- optimality ------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(12))
def test_ortools_reaches_the_held_karp_optimum_on_small_instances(seed) -> None:
    problem = random_problem(seed, 4 + seed % 7, abstain_p=0.15)
    exact = solve(problem, SolveParams(solver=Solver.EXACT))
    found = solve(problem, replace(FAST, polish=False))
    assert found.objective_units == exact.objective_units
    assert not exact.unserved and not found.unserved


@pytest.mark.parametrize("seed", range(4))
def test_pyvrp_reaches_the_held_karp_optimum_on_small_instances(seed) -> None:
    problem = random_problem(100 + seed, 10)
    exact = solve(problem, SolveParams(solver=Solver.EXACT))
    assert solve(problem, PYVRP_FAST).objective_units == exact.objective_units


def test_polish_never_makes_a_plan_worse() -> None:
    problem = random_problem(7, 40)
    rough = solve(problem, SolveParams(time_limit_s=None, solution_limit=20, polish=False))
    polished = solve(problem, SolveParams(time_limit_s=None, solution_limit=20))
    assert polished.objective_units <= rough.objective_units
    assert polished.served == rough.served


# -- what cannot be served -------------------------------------------------------------


def test_a_ground_task_without_a_ground_robot_is_reported_not_raised() -> None:
    tasks = build_tasks([occ("g", (30, 30), PlatformLabel.GROUND), occ("e", (20, 20))])
    plan = solve(Problem(tasks=tasks, robots=(drone(),), site=open_field()), FAST)
    (u,) = plan.unserved
    assert u.task_id == "occ-g" and u.reason is UnservedReason.NO_CAPABLE_ROBOT
    assert "uav" in u.detail and plan.route("uav").task_ids == ("occ-e",)


def test_tasks_beyond_every_budget_are_over_budget() -> None:
    tasks = build_tasks([occ("far", (90, 90))])
    robots = (drone(budget_s=20.0), quadruped(budget_m=30.0))
    plan = solve(Problem(tasks=tasks, robots=robots, site=open_field()), FAST)
    (u,) = plan.unserved
    assert u.reason is UnservedReason.OVER_BUDGET
    assert "uav: needs" in u.detail and "budget 20 s" in u.detail
    assert "spot: needs" in u.detail and "budget 30 m" in u.detail


def test_a_budget_keeps_the_high_priority_task_and_reports_the_other() -> None:
    # Tasks on either side of the quadruped; its budget affords one of them.
    spot = quadruped(budget_s=25.0, position_en=(50.0, 6.0))

    def run(east_priority: float):
        occs = [
            occ("w", (30, 6), PlatformLabel.GROUND),
            occ("e", (75, 6), PlatformLabel.GROUND, priority=east_priority),
        ]
        return solve(Problem(tasks=build_tasks(occs), robots=(spot,), site=open_field()), FAST)

    equal, east_first = run(1.0), run(5.0)
    assert equal.route("spot").task_ids == ("occ-w",)  # same priority: the nearer one
    assert east_first.route("spot").task_ids == ("occ-e",)
    (u,) = east_first.unserved
    assert u.task_id == "occ-w" and u.reason is UnservedReason.BUDGET_EXHAUSTED
    assert "budget 25 s" in u.detail
    assert east_first.route_time_s["spot"] <= 25.0


def test_a_task_across_a_closed_exclusion_band_is_unreachable() -> None:
    fence = Geofence(
        inclusion_polygons=(box(0, 0, 100, 100),), exclusion_polygons=(box(0, 40, 100, 60),)
    )
    tasks = build_tasks([occ("n", (50, 80)), occ("s", (50, 20))])
    plan = solve(Problem(tasks=tasks, robots=(drone(),), site=Site(fence=fence)), FAST)
    (u,) = plan.unserved
    assert u.task_id == "occ-n" and u.reason is UnservedReason.UNREACHABLE
    assert plan.route("uav").task_ids == ("occ-s",)


def test_a_ground_task_in_a_closed_pen_has_no_viewpoint() -> None:
    site = walled_yard()
    pen = box(2, 30, 12, 39).difference(box(3, 31, 11, 38))
    from coglance.fleet.geo import Obstacle, Obstacles

    site = Site(
        fence=site.fence,
        obstacles=Obstacles(
            items=(*site.obstacles.items, Obstacle(obstacle_id="pen", polygon=pen))
        ),
    )
    tasks = build_tasks([occ("p", (7, 34.5), PlatformLabel.GROUND)])
    plan = solve(Problem(tasks=tasks, robots=(drone(), quadruped()), site=site), FAST)
    (u,) = plan.unserved
    assert u.reason is UnservedReason.NO_VIEWPOINT and "spot: no reachable" in u.detail


# -- legs ------------------------------------------------------------------------------


def test_ground_legs_walk_around_the_wall() -> None:
    site = walled_yard()
    tasks = build_tasks([occ("east", (38, 5), PlatformLabel.GROUND)])
    spot = quadruped(position_en=(20.0, 5.0))
    plan = solve(Problem(tasks=tasks, robots=(spot,), site=site), FAST)
    (stop,) = plan.route("spot").stops
    assert stop.approach_en, "the leg must bend round the wall's end"
    line = LineString(polyline(spot.position_en, stop))
    assert not line.intersects(site.obstacles.buffered(0.5).union())
    assert site.fence.region.covers(line)


@pytest.mark.parametrize("seed", [3, 4])
def test_no_ground_leg_crosses_a_grown_obstacle(seed) -> None:
    site = walled_yard()
    problem = random_problem(seed, 24, site=site, robots=(drone(), quadruped()))
    plan = solve(problem, FAST)
    grown = site.obstacles.buffered(0.5).union()
    prev = problem.robot("spot").position_en
    for stop in plan.route("spot").stops:
        line = LineString(polyline(prev, stop))
        assert not line.intersects(grown)
        prev = stop.viewpoints[-1].en


def test_air_legs_fly_around_an_exclusion_zone() -> None:
    site = walled_yard()  # exclusion x 40-50, y 10-25
    tasks = build_tasks([occ("n", (45, 33))])
    uav = drone(position_en=(45.0, 4.0))
    plan = solve(Problem(tasks=tasks, robots=(uav,), site=site), FAST)
    (stop,) = plan.route("uav").stops
    assert stop.approach_en
    pts = polyline(uav.position_en, stop) + [vp.en for vp in stop.viewpoints[1:]]
    for a, b in itertools.pairwise(pts):
        assert site.fence.contains_segment(a, b), (a, b)


# -- objective -------------------------------------------------------------------------


def test_a_makespan_weight_gives_the_idle_ground_robot_work() -> None:
    occs = [occ(str(k), (70 + 6 * (k % 3), 70 + 6 * (k // 3))) for k in range(9)]
    robots = (drone(position_en=(5.0, 5.0)), quadruped(position_en=(60.0, 60.0)))

    def run(w: float):
        p = Problem(
            tasks=build_tasks(occs),
            robots=robots,
            site=open_field(),
            objective=Objective(makespan_weight_per_s=w),
        )
        return solve(p, FAST)

    pure, timed = run(0.0), run(50.0)
    assert pure.route("spot").task_ids == ()  # 10x ground cost: all to the drone
    assert timed.route("spot").task_ids  # ... unless mission time counts
    assert timed.makespan_s < pure.makespan_s
    assert timed.travel_cost > pure.travel_cost
    assert timed.cost == pytest.approx(timed.travel_cost + 50.0 * timed.makespan_s, abs=0.1)


# -- re-planning -----------------------------------------------------------------------


def progress_after_one(plan):
    """Each robot finished its first stop and is heading to its second."""
    out = []
    for r in plan.routes:
        first = r.stops[0]
        out.append(
            RobotProgress(
                robot_id=r.robot_id,
                position_en=first.viewpoints[-1].en,
                visited=frozenset({first.task_id}),
                current_task_id=r.stops[1].task_id,
            )
        )
    return out


def test_replan_drops_visited_keeps_committed_first_stops_and_reports_the_diff() -> None:
    problem = random_problem(2, 20)
    plan = solve(problem, FAST)
    prog = progress_after_one(plan)
    new = build_tasks(requests=[Request(request_id="p9", point_en=(30.0, 30.0))])
    nxt = replan(plan, prog, new_tasks=new, params=FAST)
    assert nxt.revision == 1 and {r.revision for r in nxt.routes} == {1}
    visited = {t for p in prog for t in p.visited}
    assert not visited & nxt.served and not visited & {u.task_id for u in nxt.unserved}
    for p in prog:
        assert nxt.route(p.robot_id).task_ids[0] == p.current_task_id
    assert "req-p9" in nxt.route("spot").task_ids
    remaining = {t.task_id for t in problem.tasks} - visited
    assert nxt.served == remaining | {"req-p9"}
    assert nxt.diff is not None and nxt.diff.previous_revision == 0
    assert nxt.diff.added == ("req-p9",) and set(nxt.diff.completed) == visited
    assert not nxt.diff.newly_unserved


def test_the_committed_stop_is_approached_from_where_the_robot_is() -> None:
    site = walled_yard()
    tasks = build_tasks(
        [occ("w", (10, 10), PlatformLabel.GROUND), occ("e", (38, 5), PlatformLabel.GROUND)]
    )
    plan = solve(Problem(tasks=tasks, robots=(quadruped(position_en=(5, 20)),), site=site), FAST)
    prog = [RobotProgress(robot_id="spot", position_en=(20.0, 5.0), current_task_id="occ-e")]
    nxt = replan(plan, prog, params=FAST)
    first = nxt.route("spot").stops[0]
    assert first.task_id == "occ-e" and first.approach_en  # round the wall from (20, 5)


def test_removed_tasks_leave_and_a_removed_current_task_is_not_kept() -> None:
    plan = solve(random_problem(5, 14), FAST)
    target = plan.route("uav").task_ids[0]
    prog = [RobotProgress(robot_id="uav", position_en=(5.0, 5.0), current_task_id=target)]
    nxt = replan(plan, prog, removed=[target], params=FAST)
    assert target not in nxt.served and nxt.diff.removed == (target,)
    assert target not in {t.task_id for t in nxt.problem.tasks}


@pytest.mark.parametrize("params", [FAST, PYVRP_FAST], ids=["ortools", "pyvrp"])
def test_same_input_seed_and_solution_limit_give_the_same_plan(params) -> None:
    problem = random_problem(6, 30)
    a, b = solve(problem, params), solve(problem, params)
    assert a.assignment == b.assignment and a.objective_units == b.objective_units
    prog = progress_after_one(a)
    new = build_tasks(requests=[Request(request_id="q", point_en=(12.0, 40.0))])
    ra = replan(a, prog, new_tasks=new, params=params)
    rb = replan(b, prog, new_tasks=new, params=params)
    assert ra.assignment == rb.assignment and ra.routes == rb.routes


def test_the_previous_routes_warm_start_the_search() -> None:
    plan = solve(random_problem(8, 30), FAST)
    stay = [
        RobotProgress(robot_id=r.robot_id, position_en=robot.position_en)
        for r, robot in zip(plan.routes, plan.problem.robots, strict=True)
    ]
    # With one solution allowed, the search returns its start: the previous routes.
    same = replan(plan, stay, params=SolveParams(time_limit_s=None, first_solution_only=True))
    assert same.assignment == plan.assignment
    # Local search from there can only improve on it.
    better = replan(
        plan,
        stay,
        params=SolveParams(metaheuristic=Metaheuristic.GREEDY_DESCENT, time_limit_s=None),
    )
    assert better.objective_units <= plan.objective_units


def test_tasks_move_to_the_other_robot_when_the_drone_runs_out_of_battery() -> None:
    occs = [occ(str(k), (30 + 8 * k, 10)) for k in range(4)]
    occs.append(occ("b", (5, 70), PlatformLabel.BOTH))  # the quadruped's work is north
    robots = (drone(budget_s=600.0), quadruped())
    plan = solve(Problem(tasks=build_tasks(occs), robots=robots, site=open_field()), FAST)
    either = {f"occ-{k}" for k in range(4)}
    assert either <= set(plan.route("uav").task_ids)
    prog = [RobotProgress(robot_id="uav", position_en=(10.0, 10.0), used_s=595.0)]
    nxt = replan(plan, prog, params=FAST)
    assert set(nxt.route("spot").task_ids) >= either
    assert {Moved(task_id=t, from_robot="uav", to_robot="spot") for t in either} <= set(
        nxt.diff.moved
    )
    assert nxt.diff.newly_unserved == ("occ-b/aerial",)
    (u,) = nxt.unserved
    assert u.reason is UnservedReason.OVER_BUDGET


def test_a_task_can_be_replaced_under_its_id() -> None:
    plan = solve(
        Problem(tasks=build_tasks([occ("m", (20, 20))]), robots=(drone(),), site=open_field()), FAST
    )
    moved = build_tasks([occ("m", (60, 60))])
    nxt = replan(plan, [], new_tasks=moved, removed=["occ-m"], params=FAST)
    (stop,) = nxt.route("uav").stops
    assert stop.target_en == (60.0, 60.0)
    assert all(abs(vp.e_m - 60.0) <= 4.0 + 1e-9 for vp in stop.viewpoints)  # new sweep
    assert nxt.diff.added == ("occ-m",) and nxt.diff.removed == ("occ-m",)


def test_replan_rejects_inconsistent_progress() -> None:
    plan = solve(random_problem(9, 12), FAST)
    ground_only = next(
        t.task_id for t in plan.problem.tasks if t.allowed_kinds == {RobotKind.GROUND}
    )
    with pytest.raises(PlanningError, match="unknown robots"):
        replan(plan, [RobotProgress(robot_id="ghost", position_en=(0, 0))])
    with pytest.raises(PlanningError, match="may not serve"):
        replan(
            plan, [RobotProgress(robot_id="uav", position_en=(5, 5), current_task_id=ground_only)]
        )
    with pytest.raises(PlanningError, match="reuse existing ids"):
        replan(plan, [], new_tasks=[plan.problem.tasks[0]])
    with pytest.raises(PlanningError, match="unknown visited"):
        replan(plan, [RobotProgress(robot_id="uav", position_en=(5, 5), visited={"nope"})])
    assert plan.revision == 0  # nothing changed


def _either_task_and_its_robot(plan):
    both = {RobotKind.AERIAL, RobotKind.GROUND}
    for r in plan.routes:
        for tid in r.task_ids:
            if plan.problem.task(tid).allowed_kinds == both:
                other = next(x.robot_id for x in plan.routes if x.robot_id != r.robot_id)
                return tid, r.robot_id, other
    raise AssertionError("the scenario has no `either` task in a route")


def test_replan_survives_a_robot_racing_to_a_task_the_other_one_took() -> None:
    """The drone flies on through its old mission while a new one uploads: it may visit,
    or head to, a task the re-plan gave the quadruped at the same moment."""
    plan = solve(random_problem(9, 12), FAST)
    tid, owner, other = _either_task_and_its_robot(plan)
    pos = {r.robot_id: r.position_en for r in plan.problem.robots}
    # the other robot visited it while the owner was still on its way: done, nobody holds it
    done = replan(
        plan,
        [
            RobotProgress(robot_id=owner, position_en=pos[owner], current_task_id=tid),
            RobotProgress(robot_id=other, position_en=pos[other], visited={tid}),
        ],
        params=FAST,
    )
    assert tid not in done.served and owner not in done.problem.committed
    # both heading to it: the robot the plan gave it to keeps it as its first stop
    both = replan(
        plan,
        [
            RobotProgress(robot_id=owner, position_en=pos[owner], current_task_id=tid),
            RobotProgress(robot_id=other, position_en=pos[other], current_task_id=tid),
        ],
        params=FAST,
    )
    assert both.route(owner).task_ids[0] == tid
    assert tid not in both.route(other).task_ids
    assert dict(both.problem.committed) == {owner: tid}


# -- parameters ------------------------------------------------------------------------


def test_search_parameters_are_checked() -> None:
    with pytest.raises(PlanningError, match="never stops"):
        SolveParams(time_limit_s=None)
    SolveParams(time_limit_s=None, metaheuristic=Metaheuristic.GREEDY_DESCENT)
    with pytest.raises(PlanningError, match="time_limit_s"):
        SolveParams(time_limit_s=0.0)
    big = random_problem(0, 14)
    with pytest.raises(PlanningError, match="at most 12 tasks"):
        solve(big, SolveParams(solver=Solver.EXACT))
    timed = replace(big, objective=Objective(makespan_weight_per_s=1.0))
    with pytest.raises(PlanningError, match="no makespan objective"):
        solve(timed, PYVRP_FAST)


def test_first_solution_only_is_a_complete_plan() -> None:
    problem = random_problem(3, 40)
    first = solve(problem, SolveParams(time_limit_s=None, first_solution_only=True))
    best = solve(problem, FAST)
    assert not first.unserved and first.served == best.served
    assert first.objective_units >= best.objective_units
