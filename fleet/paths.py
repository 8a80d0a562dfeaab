"""Shortest collision-free paths in the plane: a visibility graph over a free region.

Ground legs walk around known obstacles grown by the robot's body radius and stay
inside the geofence; aerial legs fly straight unless an exclusion zone (or an obstacle
taller than the flight altitude) is in the way, then they fly around it. Both are the
same problem: the shortest path between two points of a polygonal free region, which
bends only at reflex corners of that region, so it is a shortest path in the graph of
those corners joined wherever they see each other (Lozano-Pérez & Wesley, 1979).

Obstacles are grown with a *mitred* offset (a superset of the round Minkowski sum, so
the result is conservative) and graph corners sit ``vertex_offset_m`` further out, so a
path that hugs a corner never touches the grown obstacle.

What keeps it fast with hundreds of obstacles (the construction site has ~175, ~900
graph corners, 400 000 corner pairs of which ~3 % see each other):

* **Certain blocks first, exact tests last.** From every source point the grown
  obstacles within 12 m (as convex pieces) are turned into angular cones, each with
  the distance of its farthest vertex: a target whose direction is strictly inside a
  cone and which lies beyond that distance is blocked for certain (the segment crosses
  the convex piece). Cones are painted into direction bins, so one ``arctan2`` and a
  table lookup per segment settle ~94 % of the corner pairs; only the rest go to
  shapely.
* **A cheaper exact test.** "The segment stays in the free region" is "inside the
  shrunk fence (a few vertices) and not meeting the grown obstacles (one prepared,
  indexed multipolygon)" rather than ``covers`` on the big free polygon, several times
  faster. Touching a grown obstacle counts as blocked; corners sit off it anyway.
* **One Dijkstra per point, no all-pairs table.** A point's row (the corners it sees
  and its graph distance to every corner, with predecessors) comes from one Dijkstra
  over the sparse corner graph with the point added; rows are memoised, so a distance
  matrix over ``n`` points is a sparse min-plus product of rows and re-planning after
  one new task costs one row.
* **Lazy one-to-many queries.** For one-off targets (viewpoint candidates) the ways of
  reaching a target — straight, or via each corner — are tested in order of length
  until the first clear one, which is then the shortest; a target costs a few segment
  tests instead of a row.

None of this changes the answer: the graph is the full visibility graph of the corners.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points, unary_union

from coglance.errors import PlanningError
from coglance.fleet.geo import Geofence

__all__ = ["PathPlanner", "fence_blockers", "fence_inclusion"]

# Circles in fences are drawn as polygons with this many sides *around* the circle
# (circumscribed), so the planner's view of an exclusion circle contains the true one.
_CIRCLE_SIDES = 16
# Obstacles this close to a source point take part in its certain-block test, metres
# (further ones are rarely the first thing a segment hits; more cost more to paint).
_HORIZON_RADIUS_M = 12.0
# ... and around a one-off target of a lazy query (only its nearest blockers matter).
_TARGET_HORIZON_RADIUS_M = 8.0
# Ranks of the options screened in the successive windows of a lazy query.
_LAZY_WINDOWS = (48, 256)
# Segments per shapely call (bounds temporary memory).
_SEG_CHUNK = 65536
# Safety margins of the certain-block test (radians, metres): a cone is shrunk and its
# far distance grown by these, so rounding can never declare a clear segment blocked.
_ANGLE_EPS = 1e-9
_FAR_EPS = 1e-9
_TWO_PI = 2.0 * math.pi
# Direction bins per turn of a horizon (finer: more certain blocks, more memory).
_BINS = 512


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


def _polygons_of(g: BaseGeometry) -> list[Polygon]:
    if g.is_empty:
        return []
    if isinstance(g, Polygon):
        return [g]
    return [p for p in getattr(g, "geoms", ()) if isinstance(p, Polygon) and not p.is_empty]


def _grown(blockers: Sequence[Polygon], c: float) -> list[BaseGeometry]:
    return [b.buffer(c, join_style="mitre") if c > 0 else b for b in blockers]


def _free_region(
    inclusion: BaseGeometry, grown: Sequence[BaseGeometry], c: float
) -> tuple[BaseGeometry, BaseGeometry, BaseGeometry]:
    """``(inside, blocked, free)``: the inclusion shrunk by ``c``, the union of the
    grown blockers, and the first minus the second."""
    inside = inclusion.buffer(-c, join_style="mitre") if c > 0 else inclusion
    if not grown:
        return inside, shapely.GeometryCollection(), inside
    blocked = unary_union(list(grown))
    return inside, blocked, inside.difference(blocked)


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


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + c) for s, c in zip(starts, counts)])``, vectorised."""
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offs = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return offs + np.arange(total)


class _Pieces:
    """The grown obstacles as convex pieces (non-convex ones triangulated), indexed."""

    def __init__(self, grown: Sequence[BaseGeometry]) -> None:
        parts: list[Polygon] = []
        for g in grown:
            for p in _polygons_of(g):
                if p.interiors or p.convex_hull.area - p.area > 1e-9 * max(p.area, 1.0):
                    tri = shapely.constrained_delaunay_triangles(p)
                    parts.extend(t for t in _polygons_of(tri) if t.area > 0)
                else:
                    parts.append(p)
        self.tree = shapely.STRtree(parts)
        verts = [np.asarray(p.exterior.coords)[:-1] for p in parts]
        self.count = np.array([len(v) for v in verts], dtype=np.int64)
        self.start = np.concatenate([[0], np.cumsum(self.count)[:-1]]).astype(np.int64)
        self.verts = np.concatenate(verts) if verts else np.zeros((0, 2))
        self.centre = (
            np.add.reduceat(self.verts, self.start) / self.count[:, None]
            if verts
            else np.zeros((0, 2))
        )


class _Horizon:
    """For each of ``m`` source points, how far each direction is certainly clear.

    Built from the pieces near each source: seen from a point outside a convex piece,
    a direction strictly between the piece's extreme vertex directions enters it and
    leaves it before the distance of its farthest vertex, so a target in that direction
    and further away is certainly hidden. Directions are binned (:data:`_BINS` per
    turn); a bin holds the smallest such distance over the cones that contain all of it
    (``inf``: none), so a lookup is arithmetic and one gather.
    """

    def __init__(self, src: np.ndarray, pieces: _Pieces | None, radius_m: float) -> None:
        self.src = np.asarray(src, float).reshape(-1, 2)
        m = len(self.src)
        self.far2 = np.full(m * _BINS, np.inf)  # squared distance per (source, bin)
        self.empty = True
        if pieces is None or m == 0 or len(pieces.count) == 0:
            return
        si, pk = pieces.tree.query(shapely.points(self.src), predicate="dwithin", distance=radius_m)
        if not len(si):
            return
        cnt = pieces.count[pk]
        first = np.concatenate([[0], np.cumsum(cnt)[:-1]]).astype(np.int64)
        e = np.repeat(np.arange(len(si)), cnt)
        d = pieces.verts[_ranges(pieces.start[pk], cnt)] - self.src[si[e]]
        dc = pieces.centre[pk] - self.src[si]
        ref = np.arctan2(dc[:, 1], dc[:, 0])
        rel = (np.arctan2(d[:, 1], d[:, 0]) - ref[e] + math.pi) % _TWO_PI - math.pi
        lo = np.minimum.reduceat(rel, first)
        hi = np.maximum.reduceat(rel, first)
        d2 = np.einsum("ij,ij->i", d, d)
        far2 = np.maximum.reduceat(d2, first)
        near2 = np.minimum.reduceat(d2, first)
        # A source on or in a piece sees it over >= 180 degrees (or sits on a vertex):
        # no cone from it. Cones are shrunk and distances grown by safety margins.
        w = _TWO_PI / _BINS
        start = (ref + lo + _ANGLE_EPS) % _TWO_PI
        b0 = np.ceil(start / w).astype(np.int64)
        b1 = np.floor((start + (hi - lo) - 2 * _ANGLE_EPS) / w).astype(np.int64)
        ok = (hi - lo < math.pi - 1e-6) & (near2 > 1e-18) & (b1 > b0)
        si, b0, n_bins = si[ok], b0[ok], (b1 - b0)[ok]
        val = (np.sqrt(far2[ok]) + _FAR_EPS) ** 2
        # Paint the bins, farthest cone first, so the nearest one is written last.
        order = np.argsort(-val, kind="stable")
        si, b0, n_bins, val = si[order], b0[order], n_bins[order], val[order]
        bins = _ranges(b0, n_bins) % _BINS + np.repeat(si * _BINS, n_bins)
        self.far2[bins] = np.repeat(val, n_bins)
        self.empty = False

    def blocked(self, s: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Whether each segment ``src[s[k]] → t[k]`` certainly meets a grown obstacle."""
        if self.empty:
            return np.zeros(len(s), dtype=bool)
        d = t - self.src[s]
        return np.einsum("ij,ij->i", d, d) > self.far2[s * _BINS + _bin_of(d)]

    def blocked_both(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Whether each segment between sources ``i[k]`` and ``j[k]`` is certainly
        blocked, judged from either end (one direction computation serves both)."""
        if self.empty:
            return np.zeros(len(i), dtype=bool)
        d = self.src[j] - self.src[i]
        d2 = np.einsum("ij,ij->i", d, d)
        b = _bin_of(d)
        # The reverse direction is half a turn round; a bin boundary rounding the other
        # way stays far inside the cones' safety margin.
        back = (b + _BINS // 2) % _BINS
        return (d2 > self.far2[i * _BINS + b]) | (d2 > self.far2[j * _BINS + back])


def _bin_of(d: np.ndarray) -> np.ndarray:
    """Direction bin of each ``(k, 2)`` vector (``[0, _BINS)``, counter-clockwise from east)."""
    ang = np.arctan2(d[:, 1], d[:, 0])
    return np.floor(ang * (_BINS / _TWO_PI)).astype(np.int64) % _BINS


@dataclass(frozen=True)
class _Row:
    """What one point sees and how far it is from every corner.

    ``idx`` (k,) the corners it sees, ``d`` (k,) their straight distances; ``via`` (V,)
    the shortest path length to every corner, ``pred`` (V,) each corner's predecessor on
    that path (``-1``: reached straight from the point).
    """

    idx: np.ndarray
    d: np.ndarray
    via: np.ndarray
    pred: np.ndarray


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
    Instances memoise per-point rows and point-pair distances; results do not depend
    on call order. ``free`` is the free region (prepared) and ``corners`` the
    ``(V, 2)`` graph corners.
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
        c = float(clearance_m)
        self.clearance_m = c
        grown = _grown(blockers, c)
        self._inside, self._blocked, self.free = _free_region(inclusion, grown, c)
        for g in (self.free, self._inside, self._blocked):
            shapely.prepare(g)
        off = _free_region(inclusion, _grown(blockers, c + vertex_offset_m), c + vertex_offset_m)
        corners = _reflex_corners(off[2])
        if len(corners):
            corners = corners[self._covers_points(corners)]
        self.corners = corners
        # Connected parts of the free region: no path joins points of different parts.
        self._parts = _polygons_of(self.free)
        self._part_tree = shapely.STRtree(self._parts)
        self._corner_part = self._part_of(corners)
        self._pieces = _Pieces(grown) if grown else None
        self._corner_horizon = _Horizon(corners, self._pieces, _HORIZON_RADIUS_M)
        self._edges = self._corner_edges()
        self._rows: dict[tuple[float, float], _Row] = {}
        self._horizons: dict[tuple[float, float], _Horizon] = {}
        self._index: dict[tuple[float, float], int] = {}
        self._pair = np.zeros((0, 0))

    def _corner_edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The visibility graph: ``(i, j, length)`` for every pair of corners in sight."""
        v = len(self.corners)
        i, j = np.triu_indices(v, k=1)
        k = np.flatnonzero(~self._corner_horizon.blocked_both(i, j))
        i, j = i[k], j[k]
        ok = self._visible(self.corners[i], self.corners[j])
        i, j = i[ok], j[ok]
        return i, j, np.linalg.norm(self.corners[j] - self.corners[i], axis=1)

    # -- geometry primitives -------------------------------------------------------
    def _covers_points(self, pts: np.ndarray) -> np.ndarray:
        pts = np.asarray(pts, float).reshape(-1, 2)
        return np.asarray(shapely.covers(self.free, shapely.points(pts)), dtype=bool)

    def _visible(
        self,
        a: np.ndarray,
        b: np.ndarray,
        *,
        src: np.ndarray | None = None,
        dst: np.ndarray | None = None,
        horizon: _Horizon | None = None,
        hsrc: np.ndarray | None = None,
    ) -> np.ndarray:
        """Whether each straight segment ``a[k] → b[k]`` stays in the free region.

        ``src``/``dst``: corner indices of the ends, where they are corners (``-1``
        where not), so their horizons can settle certain blocks; ``horizon``/``hsrc``:
        another horizon whose sources ``hsrc[k]`` are the ``a[k]``. A segment is clear
        when it is inside the shrunk fence and does not meet a grown obstacle; a
        zero-length one when its point is free.
        """
        a = np.asarray(a, float).reshape(-1, 2)
        b = np.asarray(b, float).reshape(-1, 2)
        n = len(a)
        out = np.zeros(n, dtype=bool)
        same = np.all(a == b, axis=1)
        if same.any():
            out[same] = self._covers_points(a[same])
        todo = ~same
        ch = self._corner_horizon
        for idx, end in ((src, b), (dst, a)):
            if idx is not None and not ch.empty:
                k = np.flatnonzero(todo & (idx >= 0))
                todo[k[ch.blocked(idx[k], end[k])]] = False
        if horizon is not None and hsrc is not None and not horizon.empty:
            k = np.flatnonzero(todo & (hsrc >= 0))
            todo[k[horizon.blocked(hsrc[k], b[k])]] = False
        rest = np.flatnonzero(todo)
        out[rest] = self._exact_visible(a[rest], b[rest])
        return out

    def _exact_visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The exact test of :meth:`_visible` for segments of positive length."""
        out = np.zeros(len(a), dtype=bool)
        for s in range(0, len(a), _SEG_CHUNK):
            lines = shapely.linestrings(
                np.stack([a[s : s + _SEG_CHUNK], b[s : s + _SEG_CHUNK]], axis=1)
            )
            ok = ~shapely.intersects(self._blocked, lines)
            sub = np.flatnonzero(ok)
            ok[sub] = shapely.covers(self._inside, lines[sub])
            out[s : s + _SEG_CHUNK] = ok
        return out

    def _part_of(self, pts: np.ndarray) -> np.ndarray:
        """Index of the free part containing each point (``-1``: none)."""
        pts = np.asarray(pts, float).reshape(-1, 2)
        out = np.full(len(pts), -1, dtype=np.int64)
        if len(pts) and self._parts:
            pi, part = self._part_tree.query(shapely.points(pts), predicate="covered_by")
            out[pi[::-1]] = part[::-1]  # the lowest part index wins on a shared point
        return out

    def is_free(self, points: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
        """Boolean ``(n,)``: which ``(n, 2)`` points the robot may occupy."""
        return self._covers_points(np.asarray(points, float).reshape(-1, 2))

    def segment_free(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """Whether the straight segment ``a → b`` stays in the free region."""
        return bool(self._visible(np.asarray([a[:2]]), np.asarray([b[:2]]))[0])

    def segments_free(
        self, a: Sequence[Sequence[float]] | np.ndarray, b: Sequence[Sequence[float]] | np.ndarray
    ) -> np.ndarray:
        """Boolean ``(n,)``: which segments ``a[k] → b[k]`` (``(n, 2)`` each) stay free."""
        return self._visible(np.asarray(a, float), np.asarray(b, float))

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
        # Step a centimetre past the boundary so segments from it stay clear.
        for extra in (0.01, 0.001, 0.0):
            s = (d + extra) / d
            cand = (p[0] + (q.x - p[0]) * s, p[1] + (q.y - p[1]) * s)
            if self.is_free([cand])[0]:
                return cand
        return (q.x, q.y)

    # -- rows ----------------------------------------------------------------------
    def _row(self, p: tuple[float, float]) -> _Row:
        row = self._rows.get(p)
        if row is None:
            row = self._rows_of([p])[p]
        return row

    def _rows_of(self, pts: Sequence[tuple[float, float]]) -> dict[tuple[float, float], _Row]:
        """Rows of ``pts`` (computed once per point, then memoised)."""
        uniq = dict.fromkeys(pts)
        out = {p: self._rows[p] for p in uniq if p in self._rows}
        todo = [p for p in uniq if p not in out]
        if not todo:
            return out
        v = len(self.corners)
        arr = np.asarray(todo, float).reshape(-1, 2)
        n = len(arr)
        free = self.is_free(arr)
        pi, ci = np.nonzero(np.broadcast_to(free[:, None], (n, v)))
        hz = _Horizon(arr[free], self._pieces, _HORIZON_RADIUS_M)
        hsrc = np.cumsum(free) - 1  # index of each free point among the horizon's sources
        vis = self._visible(arr[pi], self.corners[ci], dst=ci, horizon=hz, hsrc=hsrc[pi])
        pi, ci = pi[vis], ci[vis]
        dist = np.linalg.norm(arr[pi] - self.corners[ci], axis=1)
        # One Dijkstra from each new point over the corner graph plus its own edges
        # (out of the point only, so no path passes through another query point).
        ei, ej, el = self._edges
        rows = np.concatenate([ei, ej, v + pi])
        cols = np.concatenate([ej, ei, ci])
        graph = csr_matrix((np.concatenate([el, el, dist]), (rows, cols)), shape=(v + n, v + n))
        via, pred = dijkstra(
            graph, directed=True, indices=v + np.arange(n), return_predecessors=True
        )
        cuts = np.searchsorted(pi, np.arange(n + 1))
        for k, p in enumerate(todo):
            pr = pred[k, :v].astype(np.int64)
            pr[pr >= v] = -1
            row = _Row(ci[cuts[k] : cuts[k + 1]], dist[cuts[k] : cuts[k + 1]], via[k, :v], pr)
            out[p] = self._rows[p] = row
        return out

    # -- distances -----------------------------------------------------------------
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
        ``b`` defaults to ``a``. With ``memo`` the pairs (and both ends' rows) are kept,
        so asking again (re-planning with the same points) costs a lookup; without it
        only the rows of ``a`` are kept and ``b`` is reached lazily, which suits one
        source and many one-off targets (viewpoint candidates).
        """
        pa = [(float(x), float(y)) for x, y in np.asarray(a, float).reshape(-1, 2)]
        pb = (
            pa
            if b is None
            else [(float(x), float(y)) for x, y in np.asarray(b, float).reshape(-1, 2)]
        )
        if not memo:
            Q = np.asarray(pb, float).reshape(-1, 2)
            out = np.empty((len(pa), len(pb)))
            for k, p in enumerate(pa):
                out[k] = self._lazy_from(p, Q)
            return out
        ia, ib = self._ids(pa), self._ids(pb)
        sub = self._pair[np.ix_(ia, ib)]
        rows, cols = np.nonzero(np.isnan(sub))
        if len(rows):
            # One entry per unordered pair: the matrix is symmetric.
            gi, gj = ia[rows], ib[cols]
            n = len(self._index)
            key = np.unique(np.minimum(gi, gj) * n + np.maximum(gi, gj))
            ki, kj = key // n, key % n
            d = self._pair_distances(ki, kj)
            self._pair[ki, kj] = d
            self._pair[kj, ki] = d
            sub = self._pair[np.ix_(ia, ib)]
        return sub.copy()

    def _pair_distances(self, ki: np.ndarray, kj: np.ndarray) -> np.ndarray:
        """Shortest free-path length for each pair of memo points ``ki[k] → kj[k]``
        (rows memoised)."""
        pts = list(self._index)  # insertion order = index order
        u, inv = np.unique(np.concatenate([ki, kj]), return_inverse=True)
        iu, ju = inv[: len(ki)], inv[len(ki) :]  # pair ends as indices into u
        keys = [pts[k] for k in u]
        xy = np.asarray(keys, float).reshape(-1, 2)
        free = self.is_free(xy)
        out = np.full(len(ki), np.inf)
        both = free[iu] & free[ju]
        if not both.any():
            return out
        if len(self.corners):
            rows = self._rows_of(keys)
            via = np.stack([rows[p].via for p in keys])  # (len(u), V)
            # Via corners: min over the corners q sees of (p's path there + last leg),
            # one gather per distinct q.
            order = np.flatnonzero(both)
            order = order[np.argsort(ju[order], kind="stable")]
            cuts = np.flatnonzero(np.diff(ju[order])) + 1
            for ks in np.split(order, cuts):
                rq = rows[keys[ju[ks[0]]]]
                if len(rq.idx):
                    out[ks] = np.min(via[np.ix_(iu[ks], rq.idx)] + rq.d[None, :], axis=1)
        straight = np.linalg.norm(xy[iu] - xy[ju], axis=1)
        test = np.flatnonzero(both & (straight < out))
        if len(test):
            src, hsrc = np.unique(iu[test], return_inverse=True)
            hz = _Horizon(xy[src], self._pieces, _HORIZON_RADIUS_M)
            vis = self._visible(xy[iu[test]], xy[ju[test]], horizon=hz, hsrc=hsrc.reshape(-1))
            out[test[vis]] = straight[test[vis]]
        return out

    def _lazy_from(self, p: tuple[float, float], Q: np.ndarray) -> np.ndarray:
        """Shortest lengths from ``p`` to each of ``Q`` ``(m, 2)`` without their rows.

        Every way to reach a target is straight from ``p`` or via a corner ``c`` (the
        path to ``c`` + the last straight leg); its length is known before its last leg
        is tested. Ways are taken in increasing length, a window at a time: those whose
        last leg is certainly blocked (horizons of both ends) are dropped, the rest
        tested exactly, and the first clear one is the answer.
        """
        m, v = len(Q), len(self.corners)
        out = np.full(m, np.inf)
        if m == 0 or not self.is_free([p])[0]:
            return out
        part = self._part_of(Q)
        # A target in another part of the free region (or in none) is out of reach.
        live = np.flatnonzero((part >= 0) & (part == self._part_of(np.asarray([p]))[0]))
        if not len(live):
            return out
        hz = self._horizons.get(p)
        if hz is None:
            hz = self._horizons[p] = _Horizon(np.asarray([p]), self._pieces, _HORIZON_RADIUS_M)
        # Option 0: straight from p; option 1 + c: via corner c. Lengths (m, 1 + V).
        starts = np.vstack([np.asarray(p)[None, :], self.corners])
        dx = Q[:, 0, None] - starts[None, :, 0]
        dy = Q[:, 1, None] - starts[None, :, 1]
        opt = np.hypot(dx, dy)
        if v:
            opt[:, 1:] += self._row(p).via[None, :]
            opt[:, 1:][self._corner_part[None, :] != part[:, None]] = np.inf
        hq: _Horizon | None = None
        done = np.ones(m, dtype=bool)
        done[live] = False
        done[~np.isfinite(opt).any(axis=1)] = True
        prev = np.full(m, -np.inf)  # options up to this length are tested
        for hi in (*_LAZY_WINDOWS, v + 1):
            rows = np.flatnonzero(~done)
            if not len(rows):
                break
            # This window: the options longer than the last window's and at most as
            # long as the hi-th shortest (all ties included), in order of length.
            sub = opt[rows]
            top = (
                np.partition(sub, hi - 1, axis=1)[:, hi - 1]
                if hi < v + 1
                else np.full(len(rows), np.inf)
            )
            r, c = np.nonzero((sub > prev[rows, None]) & (sub <= top[:, None]))
            order = np.lexsort((c, sub[r, c], r))
            tq, tk = rows[r[order]], c[order]
            prev[rows] = top
            spent = rows[~np.isfinite(top)]  # nothing left after this window
            # Drop the certain blocks, judged from both ends of the last leg.
            if hq is None:
                hq = _Horizon(Q, self._pieces, _TARGET_HORIZON_RADIUS_M)
            sure = hq.blocked(tq, starts[tk])
            k = np.flatnonzero(~sure & (tk > 0))
            sure[k] = self._corner_horizon.blocked(tk[k] - 1, Q[tq[k]])
            k = np.flatnonzero(~sure & (tk == 0))
            sure[k] = hz.blocked(np.zeros(len(k), dtype=np.int64), Q[tq[k]])
            tq, tk = tq[~sure], tk[~sure]
            # Test the rest exactly in rank order, 2, 4, 8 ... per target at a time.
            head = np.flatnonzero(np.concatenate([[True], tq[1:] != tq[:-1]])) if len(tq) else tq
            nth = np.arange(len(tq)) - np.repeat(head, np.diff(np.append(head, len(tq))))
            j, step = 0, 2
            while True:
                sel = np.flatnonzero((nth >= j) & (nth < j + step) & ~done[tq])
                if not len(sel):
                    break
                ok = sel[self._visible(starts[tk[sel]], Q[tq[sel]])]
                # Options are in rank order, so the shortest clear one is the answer.
                best = np.full(m, np.inf)
                np.minimum.at(best, tq[ok], opt[tq[ok], tk[ok]])
                hit = np.isfinite(best)
                out[hit] = best[hit]
                done |= hit
                j, step = j + step, 2 * step
            done[spent] = True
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
        if not len(rq.idx):
            return None
        total = rp.via[rq.idx] + rq.d
        k = int(np.argmin(total))
        if not np.isfinite(total[k]):
            return None
        chain = [int(rq.idx[k])]
        while rp.pred[chain[-1]] >= 0:
            chain.append(int(rp.pred[chain[-1]]))
        chain.reverse()
        mids = tuple((float(self.corners[i, 0]), float(self.corners[i, 1])) for i in chain)
        return (p, *mids, q)
