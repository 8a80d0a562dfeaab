"""Exact backend for small problems: Held-Karp per robot over every assignment.

For each robot, Held-Karp gives the cheapest open path from its start through exactly
each subset of the tasks it may serve (``O(2^N · N²)``). The subsets are then shared out
between robots, every task going to one robot or being dropped at its penalty, by a
subset min-plus convolution (``O(R · 3^N)``). The optimum is exact for the integer
matrices the heuristic backends see, so it is the oracle their tests compare against.

Only the pure objective (travel + drop penalties): budgets and the makespan term couple
the robots' paths in ways this decomposition does not cover, and raise.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from coglance.errors import PlanningError
from coglance.fleet.routing_costs import BIG, Matrices
from coglance.fleet.routing_params import SolveParams

__all__ = [
    "MAX_ENUMERATED_TASKS",
    "MAX_EXACT_TASKS",
    "held_karp_open_paths",
    "solve_enumerated",
    "solve_exact",
]

#: Held-Karp's table is 2^N × N per robot; beyond this it is no longer "small".
MAX_EXACT_TASKS = 12


def held_karp_open_paths(
    cost: np.ndarray, start: int, end: int, nodes: Sequence[int]
) -> tuple[np.ndarray, list[list[int]]]:
    """Cheapest open paths ``start → (every node of a subset) → end``.

    Parameters
    ----------
    cost
        ``(M, M)`` integer arc costs.
    start, end
        Matrix nodes where the path starts and ends.
    nodes
        The ``k`` matrix nodes that may be visited.

    Returns
    -------
    best, order
        ``best[mask]``: cost of the cheapest path visiting exactly the nodes whose bit is
        set in ``mask`` (bit ``j`` ↔ ``nodes[j]``); ``order[mask]``: that path as
        positions into ``nodes``.
    """
    k = len(nodes)
    c = np.asarray(cost, dtype=np.int64)
    nd = np.asarray(nodes, dtype=int)
    inner = c[np.ix_(nd, nd)] if k else np.zeros((0, 0), dtype=np.int64)
    full = 1 << k
    INF = np.iinfo(np.int64).max // 4
    dp = np.full((full, k), INF, dtype=np.int64)
    parent = np.full((full, k), -1, dtype=np.int64)
    for j in range(k):
        dp[1 << j, j] = c[start, nd[j]]
    bits = 1 << np.arange(k)
    for mask in range(1, full):
        row = dp[mask]
        live = row < INF
        if not live.any():
            continue
        # Extend every path ending at i (in mask) by each j not in mask.
        cand = np.where(live[:, None], row[:, None] + inner, INF)
        arg = np.argmin(cand, axis=0)
        val = cand[arg, np.arange(k)]
        for jj in np.flatnonzero((mask & bits) == 0):
            j = int(jj)
            nm = mask | (1 << j)
            if val[j] < dp[nm, j]:
                dp[nm, j] = val[j]
                parent[nm, j] = arg[j]
    best = np.full(full, INF, dtype=np.int64)
    last = np.full(full, -1, dtype=np.int64)
    best[0] = c[start, end]
    to_end = c[nd, end] if k else np.zeros(0, dtype=np.int64)
    for mask in range(1, full):
        tot = np.where(dp[mask] < INF, dp[mask] + to_end, INF)
        j = int(np.argmin(tot))
        best[mask] = tot[j]
        last[mask] = j
    order: list[list[int]] = [[] for _ in range(full)]
    for mask in range(1, full):
        if best[mask] >= INF:
            continue
        path = []
        m, j = mask, int(last[mask])
        while j >= 0:
            path.append(j)
            pj = int(parent[m, j])
            m &= ~(1 << j)
            j = pj
        order[mask] = path[::-1]
    return best, order


def _submasks(mask: int) -> np.ndarray:
    """Every subset of the bits of ``mask`` (as an int64 array, 2^popcount entries)."""
    pos = [b for b in range(mask.bit_length()) if mask >> b & 1]
    idx = np.arange(1 << len(pos), dtype=np.int64)
    out = np.zeros_like(idx)
    for j, b in enumerate(pos):
        out |= ((idx >> j) & 1) << b
    return out


def solve_exact(
    m: Matrices, params: SolveParams, initial: Sequence[Sequence[int]] | None = None
) -> list[list[int]]:
    """Optimal routes (task indices per robot) for ``m``.

    Raises
    ------
    PlanningError
        With more than :data:`MAX_EXACT_TASKS` tasks, budgets or a makespan term.
    """
    del params, initial  # exact: nothing to tune, nothing to warm-start
    R, N = m.n_robots, m.n_tasks
    if N > MAX_EXACT_TASKS:
        raise PlanningError(
            f"the exact backend handles at most {MAX_EXACT_TASKS} tasks, got {N}; "
            "use Solver.ORTOOLS or Solver.PYVRP"
        )
    if m.makespan_coef > 0 or m.needs_time or m.needs_dist:
        raise PlanningError(
            "the exact backend solves the pure travel objective only (no budgets, no makespan term)"
        )
    full = 1 << N
    INF = np.iinfo(np.int64).max // 4
    per_robot: list[tuple[np.ndarray, list[list[int]], list[int]]] = []
    for r in range(R):
        tasks = [i for i in range(N) if m.allowed[i, r]]
        best, order = held_karp_open_paths(
            m.cost[r], m.start(r), m.end(r), [m.node(i) for i in tasks]
        )
        best = np.where(best >= BIG, INF, best)
        per_robot.append((best, order, tasks))
    pen = np.zeros(full, dtype=np.int64)
    for mask in range(1, full):
        low = (mask & -mask).bit_length() - 1
        pen[mask] = pen[mask & (mask - 1)] + int(m.penalty[low])
    everything = np.arange(full, dtype=np.int64)
    # g[T]: cheapest way to serve-or-drop exactly the tasks of T with the robots so far.
    g = pen.copy()
    choices: list[np.ndarray] = []
    for best, _, tasks in per_robot:
        # The robot's cost for a subset given as a global task mask.
        local = np.zeros(full, dtype=np.int64)
        allowed_mask = 0
        for j, t in enumerate(tasks):
            local |= ((everything >> t) & 1) << j
            allowed_mask |= 1 << t
        own = np.where((everything & ~allowed_mask) == 0, best[local], INF)
        ng = np.minimum(g + own[0], INF)  # this robot serves nothing: start -> end
        pick = np.zeros(full, dtype=np.int64)
        for ss in np.flatnonzero(own < INF):
            s = int(ss)
            if s == 0:
                continue
            rest = _submasks((full - 1) & ~s)  # T = s | rest, T & ~s = rest
            cand = own[s] + g[rest]
            sup = rest | s
            better = cand < ng[sup]
            ng[sup[better]] = cand[better]
            pick[sup[better]] = s
        g = ng
        choices.append(pick)
    routes: list[list[int]] = [[] for _ in range(R)]
    T = full - 1
    for r in range(R - 1, -1, -1):
        s = int(choices[r][T])
        best, order, tasks = per_robot[r]
        local_of = {t: j for j, t in enumerate(tasks)}
        lm = sum(1 << local_of[t] for t in range(N) if s & (1 << t))
        routes[r] = [tasks[j] for j in order[lm]]
        T &= ~s
    return routes


#: Up to this many tasks every assignment and order is simply enumerated.
MAX_ENUMERATED_TASKS = 3


def solve_enumerated(m: Matrices) -> list[list[int]]:
    """Optimal routes for a tiny problem by enumerating every assignment and order.

    Unlike :func:`solve_exact` it honours budgets and the makespan term; it exists
    because local search has no neighbourhood to explore on a one-task problem
    (OR-Tools' guided local search with only a solution limit would never stop).

    Raises
    ------
    PlanningError
        With more than :data:`MAX_ENUMERATED_TASKS` tasks.
    """
    R, N = m.n_robots, m.n_tasks
    if N > MAX_ENUMERATED_TASKS:
        raise PlanningError(f"enumeration handles at most {MAX_ENUMERATED_TASKS} tasks, got {N}")
    best: tuple[int, list[list[int]]] | None = None
    options = [[-1, *(r for r in range(R) if m.allowed[i, r])] for i in range(N)]
    for choice in itertools.product(*options):
        groups = [[i for i in range(N) if choice[i] == r] for r in range(R)]
        for orders in itertools.product(*(itertools.permutations(g) for g in groups)):
            routes = [list(o) for o in orders]
            if not _within_budgets(m, routes):
                continue
            travel, span, pen = m.evaluate(routes)
            total = travel + span + pen
            if best is None or total < best[0]:
                best = (total, routes)
    assert best is not None  # serving nothing is always within budget
    return best[1]


def _within_budgets(m: Matrices, routes: list[list[int]]) -> bool:
    for r, route in enumerate(routes):
        seq = [m.start(r), *(m.node(i) for i in route), m.end(r)]
        for mat, cap in ((m.time, m.budget_time[r]), (m.dist, m.budget_dist[r])):
            if cap >= 0 and sum(int(mat[r, a, b]) for a, b in itertools.pairwise(seq)) > cap:
                return False
        if any(int(m.cost[r, a, b]) >= BIG for a, b in itertools.pairwise(seq)):
            return False
    return True
