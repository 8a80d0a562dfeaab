"""The exact backend is itself checked against plain enumeration.

The oracle the heuristic backends are compared with must be right: here every
assignment of the ``either`` nodes is enumerated and each robot's open path is found
by trying every order, on the same integer matrices the solvers see.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from coglance.fleet.routing import SolveParams, Solver, matrices, solve
from coglance.fleet.routing_exact import held_karp_open_paths, solve_enumerated, solve_exact
from tests.fleet.routing_scenarios import random_problem


def brute_force(m) -> int:
    best = None
    choices = [[r for r in range(m.n_robots) if m.allowed[i, r]] for i in range(m.n_tasks)]
    for assign in itertools.product(*choices):
        total = 0
        for r in range(m.n_robots):
            mine = [i for i in range(m.n_tasks) if assign[i] == r]
            total += min(
                m.evaluate([list(order) if k == r else [] for k in range(m.n_robots)])[0]
                - sum(int(m.cost[k, m.start(k), m.end(k)]) for k in range(m.n_robots) if k != r)
                for order in itertools.permutations(mine)
            )
        best = total if best is None else min(best, total)
    assert best is not None
    return best


@pytest.mark.parametrize("seed", range(6))
def test_held_karp_plus_assignment_equals_enumeration(seed) -> None:
    m = matrices(random_problem(200 + seed, 4 + seed % 4))
    routes = solve_exact(m, SolveParams(solver=Solver.EXACT))
    travel, span, pen = m.evaluate(routes)
    assert pen == 0 and span == 0
    assert travel == brute_force(m)
    assert sorted(i for r in routes for i in r) == list(range(m.n_tasks))


def test_held_karp_tables_match_every_order() -> None:
    rng = np.random.default_rng(0)
    cost = rng.integers(1, 100, size=(8, 8))
    nodes = [2, 3, 4, 5, 6]
    best, order = held_karp_open_paths(cost, 0, 1, nodes)
    for mask in range(1, 1 << len(nodes)):
        sub = [j for j in range(len(nodes)) if mask >> j & 1]
        want = min(
            cost[0, nodes[p[0]]]
            + sum(cost[nodes[a], nodes[b]] for a, b in itertools.pairwise(p))
            + cost[nodes[p[-1]], 1]
            for p in itertools.permutations(sub)
        )
        assert best[mask] == want
        p = order[mask]
        got = cost[0, nodes[p[0]]] + sum(cost[nodes[a], nodes[b]] for a, b in itertools.pairwise(p))
        assert got + cost[nodes[p[-1]], 1] == want and sorted(p) == sub


def test_enumeration_agrees_with_held_karp_on_tiny_problems() -> None:
    for seed in range(4):
        m = matrices(random_problem(300 + seed, 3))
        a = m.evaluate(solve_enumerated(m))
        b = m.evaluate(solve_exact(m, SolveParams(solver=Solver.EXACT)))
        assert a == b


def test_the_exact_plan_is_a_plan() -> None:
    problem = random_problem(11, 8)
    plan = solve(problem, SolveParams(solver=Solver.EXACT))
    assert plan.served == {t.task_id for t in problem.tasks} and not plan.unserved
