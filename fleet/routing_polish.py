"""Intra-route polish: 2-opt and Or-opt on each route of a solution, to a local optimum.

These plans have few, long routes (one drone, one quadruped, tens of stops each), so
the order *within* a route carries most of the cost. PyVRP 0.14 has no intra-route
2-opt operator, and OR-Tools' guided local search has not converged at N = 200 in a
second; polishing their 1 s routes with segment reversal (2-opt) and segment moves of
1–3 stops (Or-opt, either direction) gained 0.04–3.4 % on the N = 200 bench instances
in under 10 ms. Moves are evaluated on the robot's exact integer cost matrix
(asymmetric: a visit's own flight is charged on the arc leaving it), best improvement
first, fully vectorised; a polished route is kept only if it respects the robot's
budgets and does not worsen the objective (travel + makespan term).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from coglance.fleet.routing_costs import Matrices

__all__ = ["polish_path", "polish_routes"]

_MAX_MOVES = 10_000


def _two_opt_best(c: np.ndarray, s: np.ndarray) -> tuple[int, int, int]:
    """Best reversal of ``s[i..j]`` (1 ≤ i < j ≤ n-2): ``(delta, i, j)``."""
    n = len(s)
    fwd = np.concatenate([[0], np.cumsum(c[s[:-1], s[1:]])])
    bwd = np.concatenate([[0], np.cumsum(c[s[1:], s[:-1]])])
    i = np.arange(1, n - 1)[:, None]
    j = np.arange(1, n - 1)[None, :]
    a = s[i - 1]
    b = s[j + 1]
    old = c[a, s[i]] + c[s[j], b] + (fwd[j] - fwd[i])
    new = c[a, s[j]] + c[s[i], b] + (bwd[j] - bwd[i])
    delta = np.where(j > i, new - old, 0)
    k = np.unravel_index(int(np.argmin(delta)), delta.shape)
    return int(delta[k]), int(k[0]) + 1, int(k[1]) + 1


def _or_opt_best(
    c: np.ndarray, s: np.ndarray, max_len: int
) -> tuple[int, tuple[int, int, int, bool]]:
    """Best move of a segment of 1..max_len stops elsewhere (maybe reversed)."""
    n = len(s)
    best = (0, (0, 0, 0, False))
    fwd = np.concatenate([[0], np.cumsum(c[s[:-1], s[1:]])])
    bwd = np.concatenate([[0], np.cumsum(c[s[1:], s[:-1]])])
    k = np.arange(n - 1)  # insert between s[k] and s[k+1]
    p, q = s[k], s[k + 1]
    base = c[p, q]
    for length in range(1, max_len + 1):
        i = np.arange(1, n - length)  # segment s[i .. i+length-1], never the end node
        if not len(i):
            break
        e = i + length - 1
        gain = c[s[i - 1], s[i]] + c[s[e], s[e + 1]] - c[s[i - 1], s[e + 1]]
        internal_f = fwd[e] - fwd[i]
        internal_b = bwd[e] - bwd[i]
        add_f = c[p[None, :], s[i][:, None]] + c[s[e][:, None], q[None, :]] - base[None, :]
        add_b = (
            c[p[None, :], s[e][:, None]]
            + c[s[i][:, None], q[None, :]]
            - base[None, :]
            + (internal_b - internal_f)[:, None]
        )
        # Edges touching the segment are not insertion points (k from i-1 to e).
        bad = (k[None, :] >= (i - 1)[:, None]) & (k[None, :] <= e[:, None])
        for add, rev in ((add_f, False), (add_b, True)):
            if rev and length == 1:
                continue
            d = np.where(bad, 0, add - gain[:, None])
            a, b = np.unravel_index(int(np.argmin(d)), d.shape)
            if d[a, b] < best[0]:
                best = (int(d[a, b]), (int(i[a]), length, int(k[b]), rev))
    return best


def polish_path(cost: np.ndarray, seq: Sequence[int], *, max_segment: int = 3) -> list[int]:
    """Improve an open path's order with 2-opt and Or-opt until neither helps.

    Parameters
    ----------
    cost
        ``(M, M)`` integer arc costs.
    seq
        Matrix nodes from start to end; both ends stay fixed.
    max_segment
        Longest segment Or-opt moves.

    Returns
    -------
    list
        The improved sequence (same nodes, same ends).
    """
    s = np.asarray(seq, dtype=int)
    if len(s) < 4:
        return [int(x) for x in s]
    c = np.asarray(cost, dtype=np.int64)
    for _ in range(_MAX_MOVES):
        d2, i, j = _two_opt_best(c, s)
        if d2 < 0:
            s = np.concatenate([s[:i], s[i : j + 1][::-1], s[j + 1 :]])
            continue
        d3, (i, length, k, rev) = _or_opt_best(c, s, max_segment)
        if d3 < 0:
            seg = s[i : i + length]
            seg = seg[::-1] if rev else seg
            rest_before = s[: k + 1] if k < i else np.concatenate([s[:i], s[i + length : k + 1]])
            rest_after = np.concatenate([s[k + 1 : i], s[i + length :]]) if k < i else s[k + 1 :]
            s = np.concatenate([rest_before, seg, rest_after])
            continue
        break
    return [int(x) for x in s]


def _route_sum(mat: np.ndarray, seq: Sequence[int]) -> int:
    return int(sum(int(mat[a, b]) for a, b in itertools.pairwise(seq)))


def polish_routes(m: Matrices, routes: Sequence[Sequence[int]]) -> list[list[int]]:
    """:func:`polish_path` on every route (task indices per robot).

    A polished route replaces the original only if the robot's budgets still hold and
    the objective (travel + makespan term) does not get worse.
    """
    out = [list(r) for r in routes]
    for r, route in enumerate(routes):
        seq = [m.start(r), *(m.node(i) for i in route), m.end(r)]
        new = polish_path(m.cost[r], seq)
        if new == seq:
            continue
        if m.budget_time[r] >= 0 and _route_sum(m.time[r], new) > m.budget_time[r]:
            continue
        if m.budget_dist[r] >= 0 and _route_sum(m.dist[r], new) > m.budget_dist[r]:
            continue
        trial = [*out[:r], [x - 2 * m.n_robots for x in new[1:-1]], *out[r + 1 :]]
        if sum(m.evaluate(trial)[:2]) <= sum(m.evaluate(out)[:2]):
            out = trial
    return out
