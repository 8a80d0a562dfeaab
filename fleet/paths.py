"""Shortest collision-free paths in the plane: a visibility graph over a free region.

Ground legs walk around known obstacles grown by the robot's body radius and stay
inside the geofence; aerial legs fly straight unless an exclusion zone (or an obstacle
taller than the flight altitude) is in the way, then they fly around it. Both are the
same problem: the shortest path between two points of a polygonal free region, which
bends only at reflex corners of that region, so it is a shortest path in the graph of
those corners joined wherever they see each other (Lozano-Pérez & Wesley, 1979).

Obstacles are grown with a *mitred* offset (a superset of the round Minkowski sum, so
the result is conservative) and graph corners sit ``vertex_offset_m`` further out, so a
path that hugs a corner never touches the grown obstacle. Distances are computed for
whole point sets at once with vectorised shapely predicates and min-plus products over
the all-pairs corner distances, and memoised per point, so re-planning after one new
task costs one row.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse.csgraph import shortest_path
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points, unary_union

from coglance.errors import PlanningError
from fleet.geo import Geofence

__all__ = ["PathPlanner", "fence_blockers", "fence_inclusion"]

# Circles in fences are drawn as polygons with this many sides *around* the circle
# (circumscribed), so the planner's view of an exclusion circle contains the true one.
_CIRCLE_SIDES = 16
# Rows of the min-plus products processed together (bounds temporary memory).
_CHUNK = 64


def fence_inclusion(fence: Geofence) -> BaseGeometry:
    """The intersection of a fence's inclusion shapes (circles as fine polygons)."""
    shapes: list[BaseGeometry] = [*fence.inclusion_polygons]
    shapes += [c.as_polygon() for c in fence.inclusion_circles]
    region = shapes[0]
    for s in shapes[1:]:
        region = region.intersection(s)
    return region


def fence_blockers(fence: Geofence) -> list[Polygon]:
    """A fence's exclusion shapes; circles as circumscribed 16-gons (conservative)."""
    out: list[Polygon] = list(fence.exclusion_polygons)
    k = _CIRCLE_SIDES
    for c in fence.exclusion_circles:
        r = c.radius_m / math.cos(math.pi / k)
        out.append(
            Polygon(
                [
                    (
                        c.center_e_m + r * math.cos(2 * math.pi * (i + 0.5) / k),
                        c.center_n_m + r * math.sin(2 * math.pi * (i + 0.5) / k),
                    )
                    for i in range(k)
                ]
            )
        )
    return out


def _free_region(inclusion: BaseGeometry, blockers: Sequence[Polygon], c: float) -> BaseGeometry:
    region = inclusion.buffer(-c, join_style="mitre") if c > 0 else inclusion
    if blockers:
        grown = [b.buffer(c, join_style="mitre") if c > 0 else b for b in blockers]
        region = region.difference(unary_union(grown))
    return region


def _polygons_of(g: BaseGeometry) -> list[Polygon]:
    if g.is_empty:
        return []
    if isinstance(g, Polygon):
        return [g]
    return [p for p in getattr(g, "geoms", ()) if isinstance(p, Polygon) and not p.is_empty]


def _reflex_corners(region: BaseGeometry) -> np.ndarray:
    """Corners of ``region`` whose interior angle exceeds 180° (shape ``(k, 2)``)."""
    pts: list[np.ndarray] = []
    for poly in _polygons_of(region):
        poly = orient(poly, sign=1.0)  # free side on the left of every ring
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords)[:-1]
            if len(xy) < 3:
                continue
            prev = np.roll(xy, 1, axis=0)
            nxt = np.roll(xy, -1, axis=0)
            a, b = xy - prev, nxt - xy
            cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
            pts.append(xy[cross < -1e-12])
    return np.concatenate(pts) if pts else np.zeros((0, 2))


@dataclass(frozen=True)
class _Row:
    to_corner: np.ndarray  # (V,) straight distance to each visible corner, inf otherwise
    via: np.ndarray  # (V,) shortest distance to each corner through the graph


class PathPlanner:
    """Shortest paths inside ``inclusion`` avoiding ``blockers`` with a clearance.

    Parameters
    ----------
    inclusion
        Where the robot may be (ENU metres), e.g. :func:`fence_inclusion`.
    blockers
        Polygons it may not enter: exclusion zones, obstacle footprints.
    clearance_m
        Kept from every blocker and from the inclusion boundary (robot radius or margin).
    vertex_offset_m
        How much further out the graph corners sit (keeps paths off the boundary).

    Notes
    -----
    Instances memoise per-point rows; results do not depend on call order.
    """

    def __init__(
        self,
        *,
        inclusion: BaseGeometry,
        blockers: Iterable[Polygon] = (),
        clearance_m: float = 0.0,
        vertex_offset_m: float = 0.02,
    ) -> None:
        if not clearance_m >= 0 or not vertex_offset_m > 0:
            raise PlanningError(
                f"clearance_m must be >= 0 and vertex_offset_m > 0, got {clearance_m}, "
                f"{vertex_offset_m}"
            )
        blockers = [b for b in blockers if not b.is_empty]
        self.clearance_m = float(clearance_m)
        self.free = _free_region(inclusion, blockers, clearance_m)
        shapely.prepare(self.free)
        corners = _reflex_corners(_free_region(inclusion, blockers, clearance_m + vertex_offset_m))
        if len(corners):
            corners = corners[self._covers_points(corners)]
        self.corners = corners
        v = len(corners)
        dist = np.full((v, v), np.inf)
        if v:
            i, j = np.triu_indices(v, k=1)
            ok = self._visible(corners[i], corners[j])
            lens = np.linalg.norm(corners[i] - corners[j], axis=1)
            dist[i[ok], j[ok]] = lens[ok]
            dist[j[ok], i[ok]] = lens[ok]
            np.fill_diagonal(dist, 0.0)
            graph = np.where(np.isfinite(dist), dist, 0.0)
            self._apsp, self._pred = shortest_path(
                graph, method="D", directed=False, return_predecessors=True
            )
        else:
            self._apsp = np.zeros((0, 0))
            self._pred = np.zeros((0, 0), dtype=int)
        self._rows: dict[tuple[float, float], _Row] = {}
        self._index: dict[tuple[float, float], int] = {}
        self._pair = np.zeros((0, 0))

    # -- geometry primitives -------------------------------------------------------
    def _covers_points(self, pts: np.ndarray) -> np.ndarray:
        return np.asarray(shapely.covers(self.free, shapely.points(pts)), dtype=bool)

    def _visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each straight segment ``a[k] → b[k]`` stays in the free region."""
        a = np.asarray(a, float).reshape(-1, 2)
        b = np.asarray(b, float).reshape(-1, 2)
        out = np.zeros(len(a), dtype=bool)
        same = np.all(a == b, axis=1)
        if same.any():
            out[same] = self._covers_points(a[same])
        rest = ~same
        if rest.any():
            lines = shapely.linestrings(np.stack([a[rest], b[rest]], axis=1))
            out[rest] = shapely.covers(self.free, lines)
        return out

    def is_free(self, points: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
        """Boolean ``(n,)``: which ``(n, 2)`` points the robot may occupy."""
        return self._covers_points(np.asarray(points, float).reshape(-1, 2))

    def segment_free(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """Whether the straight segment ``a → b`` stays in the free region."""
        return bool(self._visible(np.asarray([a[:2]]), np.asarray([b[:2]]))[0])

    def nearest_free(self, point: Sequence[float], *, max_move_m: float) -> tuple[float, float]:
        """``point`` if free, else the nearest free point within ``max_move_m``.

        Raises
        ------
        PlanningError
            If no free point is that close (the robot is inside an obstacle or
            outside the fence by more than the tolerance).
        """
        p = (float(point[0]), float(point[1]))
        if self.is_free([p])[0]:
            return p
        if self.free.is_empty:
            raise PlanningError("the free region is empty (fence minus grown obstacles)")
        q = nearest_points(self.free, Point(p))[0]
        d = math.hypot(q.x - p[0], q.y - p[1])
        if d > max_move_m:
            raise PlanningError(
                f"position ({p[0]:.2f} E, {p[1]:.2f} N) is {d:.2f} m from free space "
                f"(clearance {self.clearance_m} m); at most {max_move_m} m can be corrected"
            )
        # Step a centimetre past the boundary so segments from it stay covered.
        for extra in (0.01, 0.001, 0.0):
            s = (d + extra) / d
            cand = (p[0] + (q.x - p[0]) * s, p[1] + (q.y - p[1]) * s)
            if self.is_free([cand])[0]:
                return cand
        return (q.x, q.y)

    # -- distances -----------------------------------------------------------------
    def _row(self, p: tuple[float, float]) -> _Row:
        row = self._rows.get(p)
        if row is None:
            row = self._rows_of([p], store=True)[p]
        return row

    def _rows_of(
        self, pts: Sequence[tuple[float, float]], *, store: bool
    ) -> dict[tuple[float, float], _Row]:
        """Corner rows of ``pts`` (memoised ones reused; new ones kept if ``store``)."""
        out = {p: self._rows[p] for p in pts if p in self._rows}
        todo = [p for p in dict.fromkeys(pts) if p not in out]
        if not todo:
            return out
        v = len(self.corners)
        arr = np.asarray(todo, float)
        a = np.repeat(arr, v, axis=0)
        b = np.tile(self.corners, (len(arr), 1))
        vis = self._visible(a, b).reshape(len(arr), v) if v else np.zeros((len(arr), 0), bool)
        vis &= self.is_free(arr)[:, None]
        lens = np.linalg.norm(a - b, axis=1).reshape(len(arr), v)
        to_c = np.where(vis, lens, np.inf)
        via = np.empty_like(to_c)
        for s in range(0, len(arr), _CHUNK):
            blk = to_c[s : s + _CHUNK]
            via[s : s + _CHUNK] = (
                np.min(blk[:, :, None] + self._apsp[None, :, :], axis=1) if v else blk
            )
        for k, p in enumerate(todo):
            out[p] = _Row(to_c[k], via[k])
            if store:
                self._rows[p] = out[p]
        return out

    def _ids(self, pts: Sequence[tuple[float, float]]) -> np.ndarray:
        """Indices of points in the pair memo (new points get NaN rows and columns)."""
        out = np.empty(len(pts), dtype=int)
        for k, p in enumerate(pts):
            idx = self._index.get(p)
            if idx is None:
                idx = len(self._index)
                self._index[p] = idx
            out[k] = idx
        n = len(self._index)
        if n > len(self._pair):
            cap = max(64, 2 * n)
            grown = np.full((cap, cap), np.nan)
            old = len(self._pair)
            grown[:old, :old] = self._pair
            self._pair = grown
        return out

    def distances(
        self,
        a: Sequence[Sequence[float]] | np.ndarray,
        b: Sequence[Sequence[float]] | np.ndarray | None = None,
        *,
        memo: bool = False,
    ) -> np.ndarray:
        """Shortest free-path lengths, metres, shape ``(len(a), len(b))``.

        ``inf`` where no path exists (either end not free, or different components).
        ``b`` defaults to ``a``. With ``memo`` the pairs are kept, so asking again
        (re-planning with the same points) costs a lookup; leave it off for one-off
        queries (viewpoint candidates) so the memo stays small.
        """
        pa = [(float(x), float(y)) for x, y in np.asarray(a, float).reshape(-1, 2)]
        pb = (
            pa
            if b is None
            else [(float(x), float(y)) for x, y in np.asarray(b, float).reshape(-1, 2)]
        )
        if not memo:
            P = np.asarray(pa, float).reshape(-1, 2)
            Q = np.asarray(pb, float).reshape(-1, 2)
            ai = np.repeat(np.arange(len(P)), len(Q))
            bi = np.tile(np.arange(len(Q)), len(P))
            return self._pair_distances(P[ai], Q[bi], store=False).reshape(len(P), len(Q))
        ia, ib = self._ids(pa), self._ids(pb)
        sub = self._pair[np.ix_(ia, ib)]
        rows, cols = np.nonzero(np.isnan(sub))
        if len(rows):
            # One entry per unordered pair: the matrix is symmetric.
            gi, gj = ia[rows], ib[cols]
            key = np.unique(np.stack([np.minimum(gi, gj), np.maximum(gi, gj)], axis=1), axis=0)
            pts = list(self._index)  # insertion order = index order
            P = np.asarray([pts[k] for k in key[:, 0]], float)
            Q = np.asarray([pts[k] for k in key[:, 1]], float)
            d = self._pair_distances(P, Q, store=True)
            self._pair[key[:, 0], key[:, 1]] = d
            self._pair[key[:, 1], key[:, 0]] = d
            sub = self._pair[np.ix_(ia, ib)]
        return sub.copy()

    def _pair_distances(self, P: np.ndarray, Q: np.ndarray, *, store: bool) -> np.ndarray:
        """Shortest free-path length for each pair ``P[k] → Q[k]``."""
        vis = self._visible(P, Q)
        out = np.where(vis, np.linalg.norm(P - Q, axis=1), np.inf)
        if len(self.corners):
            keys_p = [(float(x), float(y)) for x, y in P]
            keys_q = [(float(x), float(y)) for x, y in Q]
            rows = self._rows_of(keys_p + keys_q, store=store)
            step = 4 * _CHUNK
            for s in range(0, len(P), step):
                via = np.stack([rows[p].via for p in keys_p[s : s + step]])
                to_q = np.stack([rows[q].to_corner for q in keys_q[s : s + step]])
                out[s : s + step] = np.minimum(out[s : s + step], np.min(via + to_q, axis=1))
        return out

    def distance(self, a: Sequence[float], b: Sequence[float]) -> float:
        """Shortest free-path length from ``a`` to ``b``, metres (``inf``: none)."""
        return float(self.distances([a[:2]], [b[:2]])[0, 0])

    def path(
        self, a: Sequence[float], b: Sequence[float]
    ) -> tuple[tuple[float, float], ...] | None:
        """The shortest free polyline from ``a`` to ``b`` including both ends.

        ``None`` if there is none.
        """
        p = (float(a[0]), float(a[1]))
        q = (float(b[0]), float(b[1]))
        if not self.is_free([p, q]).all():
            return None
        if self.segment_free(p, q):
            return (p, q)
        if not len(self.corners):
            return None
        rp, rq = self._row(p), self._row(q)
        total = rp.via + rq.to_corner
        end = int(np.argmin(total))
        if not np.isfinite(total[end]):
            return None
        start = int(np.argmin(rp.to_corner + self._apsp[:, end]))
        chain = [end]
        while chain[-1] != start:
            prev = int(self._pred[start, chain[-1]])
            if prev < 0:  # pragma: no cover - scipy marks unreachable as -9999
                return None
            chain.append(prev)
        chain.reverse()
        mids = tuple((float(self.corners[k, 0]), float(self.corners[k, 1])) for k in chain)
        return (p, *mids, q)
