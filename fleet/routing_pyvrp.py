"""PyVRP backend: the same integer problem as a prize-collecting multi-depot VRP.

Each robot is a vehicle type with its own routing profile (its cost and time
matrices), starting at its own depot and ending at its own end depot (a zero-cost sink
for open routes). Tasks are optional clients whose prize is the drop penalty; a task a
robot may not serve costs ``BIG`` to enter in that robot's profile, so it is never on
that route. Budgets map to ``shift_duration`` (time) and ``max_distance`` (the route
length budget in the profile's weighted units). PyVRP has no makespan objective:
asking for one raises.

PyVRP (MIT, https://github.com/PyVRP/PyVRP) is pinned to 0.14.1 in pyproject.toml.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from coglance.errors import PlanningError
from coglance.fleet.routing_costs import BIG, COST_SCALE, DIST_SCALE, Matrices
from coglance.fleet.routing_params import SolveParams
from coglance.fleet.routing_polish import polish_routes

__all__ = ["solve_pyvrp"]


def _data(m: Matrices):  # type: ignore[no-untyped-def]
    import pyvrp

    R, N = m.n_robots, m.n_tasks
    size = 2 * R + N
    locations = [pyvrp.Location(x=0, y=0) for _ in range(size)]
    depots = [pyvrp.Depot(location=k) for k in range(2 * R)]
    clients = [
        pyvrp.Client(location=m.node(i), prize=int(m.penalty[i]), required=False) for i in range(N)
    ]
    dist_mats = []
    dur_mats = []
    for r in range(R):
        c = m.cost[r].copy()
        c[:, : 2 * R] = BIG  # never into a depot ...
        c[:, m.end(r)] = m.cost[r][:, m.end(r)]  # ... except this robot's end
        c[m.end(r), :] = BIG
        np.fill_diagonal(c, 0)
        dist_mats.append(c)
        if m.needs_time:
            t = m.time[r].copy()
            t[c >= BIG] = 0  # forbidden by cost; keep durations small to avoid overflow
            np.fill_diagonal(t, 0)
            dur_mats.append(t)
        else:
            dur_mats.append(np.zeros_like(c))
    vehicle_types = []
    for r in range(R):
        kw: dict[str, Any] = {}
        if m.budget_time[r] >= 0:
            kw["shift_duration"] = int(m.budget_time[r])
        if m.budget_dist[r] >= 0:
            kw["max_distance"] = int(
                np.floor(m.budget_dist[r] / DIST_SCALE * m.weight_per_m[r] * COST_SCALE)
            )
        vehicle_types.append(
            pyvrp.VehicleType(
                num_available=1,
                start_depot=m.start(r),
                end_depot=m.end(r),
                profile=r,
                name=m.robot_ids[r],
                **kw,
            )
        )
    return pyvrp.ProblemData(
        locations=locations,
        clients=clients,
        depots=depots,
        vehicle_types=vehicle_types,
        distance_matrices=dist_mats,
        duration_matrices=dur_mats,
    )


def solve_pyvrp(
    m: Matrices, params: SolveParams, initial: Sequence[Sequence[int]] | None = None
) -> list[list[int]]:
    """Routes (task indices per robot) for ``m`` with PyVRP.

    Raises
    ------
    PlanningError
        If a makespan term is asked for, or PyVRP returns an infeasible solution.
    """
    if m.makespan_coef > 0:
        raise PlanningError(
            "the PyVRP backend has no makespan objective; use Solver.ORTOOLS or set "
            "makespan_weight_per_s = 0"
        )
    R, N = m.n_robots, m.n_tasks
    if N == 0:
        return [[] for _ in range(R)]
    data = _data(m)
    # Two halves with a 2-opt/Or-opt polish between: PyVRP has no intra-route 2-opt,
    # and restarting its search from the polished routes measured better than one run.
    rounds = 1 if params.first_solution_only else 2
    routes = [list(r) for r in initial] if initial is not None else None
    for k in range(rounds):
        routes = _run(data, m, params, routes, rounds, seed=int(params.seed) + k)
        if k + 1 < rounds and params.polish:
            routes = polish_routes(m, routes)
    assert routes is not None
    return routes


def _run(
    data,  # type: ignore[no-untyped-def]
    m: Matrices,
    params: SolveParams,
    initial: list[list[int]] | None,
    rounds: int,
    *,
    seed: int,
) -> list[list[int]]:
    import pyvrp
    from pyvrp.stop import MaxIterations, MaxRuntime, MultipleCriteria

    R = m.n_robots
    criteria: list[Any] = []
    if params.first_solution_only:
        criteria.append(MaxIterations(1))
    else:
        if params.solution_limit is not None:
            criteria.append(MaxIterations(max(1, params.solution_limit // rounds)))
        if params.time_limit_s is not None:
            criteria.append(MaxRuntime(params.time_limit_s / rounds))
    stop = criteria[0] if len(criteria) == 1 else MultipleCriteria(criteria)
    init = None
    if initial is not None:
        routes = [
            pyvrp.Route(data, [int(i) for i in route], r)
            for r, route in enumerate(initial)
            if len(route)
        ]
        try:
            init = pyvrp.Solution(data, routes)
        except (RuntimeError, ValueError):
            init = None
    search = pyvrp.SolveParams(neighbourhood=_neighbourhood(m.n_tasks))
    result = pyvrp.solve(
        data,
        stop=stop,
        seed=seed,
        collect_stats=False,
        display=False,
        params=search,
        initial_solution=init,
    )
    best = result.best
    if not best.is_feasible():
        raise PlanningError("PyVRP returned an infeasible solution; raise the time limit")
    out: list[list[int]] = [[] for _ in range(R)]
    for found in best.routes():
        out[int(found.vehicle_type())] = [
            int(a.idx) for a in found if a.type == pyvrp.ActivityType.CLIENT
        ]
    for r, visits in enumerate(out):
        for i in visits:
            if not m.allowed[i, r]:
                raise PlanningError(  # pragma: no cover - would be a modelling bug
                    f"PyVRP put task {m.task_ids[i]!r} on robot {m.robot_ids[r]!r}"
                )
    return out


def _neighbourhood(n_tasks: int):  # type: ignore[no-untyped-def]
    from pyvrp.search import NeighbourhoodParams

    # Few long routes: a small granular neighbourhood lets the ILS iterate more often,
    # which measured better at equal time on these instances (bench/routing.py).
    return NeighbourhoodParams(num_neighbours=max(1, min(20, n_tasks - 1)))
