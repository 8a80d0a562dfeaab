"""OR-Tools backend: the integer problem of :mod:`fleet.routing_costs` as a RoutingModel.

Facts of ortools 9.15 this relies on (checked, see docs/planning.md):

* ``SetAllowedVehiclesForIndex`` raises a ``TypeError`` from Python, so a task's
  allowed robots are set by restricting ``VehicleVar(index)`` to ``[-1] + allowed``
  (``-1``: not performed, which its disjunction allows).
* Cost matrices registered with ``RegisterTransitMatrix`` search 6–10× faster than
  Python transit callbacks (no Python call per arc evaluation).
* From SAVINGS, guided local search gets much closer at N = 200 than from
  PATH_CHEAPEST_ARC.

Every task is a disjunction with its penalty, so an infeasible or unaffordable task is
dropped, never a failed search. The makespan term is the time dimension's global span
cost (all starts are fixed at 0). Budgets are per-vehicle capacities of the time and
distance dimensions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from ortools.constraint_solver import pywrapcp, routing_enums_pb2

from coglance.errors import PlanningError
from coglance.fleet.routing_costs import Matrices
from coglance.fleet.routing_params import SolveParams

__all__ = ["build_model", "solve_ortools"]

# Capacity of a dimension without a budget: larger than any route, far below overflow.
_UNBOUNDED = 10**15


def _dimension(
    routing: pywrapcp.RoutingModel, mats: np.ndarray, budgets: np.ndarray, name: str
) -> pywrapcp.RoutingDimension:
    evaluators = [routing.RegisterTransitMatrix(np.minimum(m, _UNBOUNDED).tolist()) for m in mats]
    caps = [int(b) if b >= 0 else _UNBOUNDED for b in budgets]
    routing.AddDimensionWithVehicleTransitAndCapacity(evaluators, 0, caps, True, name)
    return routing.GetDimensionOrDie(name)


def _params(p: SolveParams) -> object:
    sp = pywrapcp.DefaultRoutingSearchParameters()
    sp.first_solution_strategy = getattr(
        routing_enums_pb2.FirstSolutionStrategy, p.first_solution.value
    )
    if p.first_solution_only:
        sp.solution_limit = 1
    else:
        sp.local_search_metaheuristic = getattr(
            routing_enums_pb2.LocalSearchMetaheuristic, p.metaheuristic.value
        )
        if p.solution_limit is not None:
            sp.solution_limit = p.solution_limit
    if p.time_limit_s is not None:
        sp.time_limit.FromMicroseconds(max(1, round(p.time_limit_s * 1e6)))
    return sp


def build_model(
    m: Matrices, *, python_callbacks: bool = False
) -> tuple[pywrapcp.RoutingIndexManager, pywrapcp.RoutingModel]:
    """The RoutingModel of ``m``: per-robot costs, disjunctions, allowed robots, dimensions.

    ``python_callbacks`` registers the arc costs as Python transit callbacks instead of
    matrices (same model, slower search); it exists to measure that difference
    (``bench/routing.py --only ortools``).
    """
    R, N = m.n_robots, m.n_tasks
    manager = pywrapcp.RoutingIndexManager(
        2 * R + N, R, [m.start(r) for r in range(R)], [m.end(r) for r in range(R)]
    )
    routing = pywrapcp.RoutingModel(manager)
    for r in range(R):
        rows = m.cost[r].tolist()
        if python_callbacks:
            ev = routing.RegisterTransitCallback(
                lambda i, j, rows=rows: rows[manager.IndexToNode(i)][manager.IndexToNode(j)]
            )
        else:
            ev = routing.RegisterTransitMatrix(rows)
        routing.SetArcCostEvaluatorOfVehicle(ev, r)
    for i in range(N):
        index = manager.NodeToIndex(m.node(i))
        routing.AddDisjunction([index], int(m.penalty[i]))
        allowed = [int(r) for r in np.flatnonzero(m.allowed[i])]
        if len(allowed) < R:
            routing.VehicleVar(index).SetValues([-1, *allowed])
    if m.needs_time:
        time_dim = _dimension(routing, m.time, m.budget_time, "time")
        if m.makespan_coef > 0:
            time_dim.SetGlobalSpanCostCoefficient(int(m.makespan_coef))
    if m.needs_dist:
        _dimension(routing, m.dist, m.budget_dist, "dist")
    return manager, routing


def solve_ortools(
    m: Matrices, params: SolveParams, initial: Sequence[Sequence[int]] | None = None
) -> list[list[int]]:
    """Routes (task indices per robot) for ``m``.

    Parameters
    ----------
    m
        The integer problem.
    params
        Seed, limits, strategy.
    initial
        Warm start: task indices per robot (tasks not listed start unperformed).

    Raises
    ------
    PlanningError
        If OR-Tools finds no solution at all (it always can: every task may be dropped).
    """
    R, N = m.n_robots, m.n_tasks
    manager, routing = build_model(m)
    sp = _params(params)
    routing.solver().ReSeed(int(params.seed))
    solution = None
    if initial is not None and N:
        routing.CloseModelWithParameters(sp)
        start = routing.ReadAssignmentFromRoutes(
            [[manager.NodeToIndex(m.node(i)) for i in route] for route in initial], True
        )
        if start is not None:
            solution = routing.SolveFromAssignmentWithParameters(start, sp)
    if solution is None:
        solution = routing.SolveWithParameters(sp)
    if solution is None:
        raise PlanningError(
            f"OR-Tools found no solution (status {routing.status()}); "
            "raise time_limit_s or use first_solution_only"
        )
    routes: list[list[int]] = []
    for r in range(R):
        idx = routing.Start(r)
        route: list[int] = []
        while True:
            idx = solution.Value(routing.NextVar(idx))
            if routing.IsEnd(idx):
                break
            route.append(manager.IndexToNode(idx) - 2 * R)
        routes.append(route)
    for r, route in enumerate(routes):
        for i in route:
            if not m.allowed[i, r]:
                raise PlanningError(  # pragma: no cover - would be an OR-Tools bug
                    f"OR-Tools put task {m.task_ids[i]!r} on robot {m.robot_ids[r]!r}"
                )
    return routes
