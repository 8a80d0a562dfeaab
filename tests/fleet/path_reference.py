"""Brute-force references for the planner's geometry (slow, obviously right).

* :class:`BruteForcePaths` — the textbook visibility graph: every pair of the
  planner's corners joined when ``free.covers(segment)``, all-pairs Dijkstra, and a
  pair of points joined through any two corners they see (or directly). No screening,
  no lazy search, no memo.
* :func:`reference_ground_viewpoint` — the ground-viewpoint rule spelt out: every
  candidate ring in turn, clear candidates, approach lengths from the brute-force
  paths, line of sight against the whole obstacle layer (minus the footprint, eroded
  1 cm), best sight then shortest approach then first.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from scipy.sparse.csgraph import shortest_path
from shapely import affinity
from shapely.geometry import Point, Polygon, box
from shapely.ops import unary_union

from coglance.fleet.geo import Geofence, Obstacle, Obstacles
from coglance.fleet.paths import PathPlanner
from coglance.fleet.tasks import Robot

__all__ = ["BruteForcePaths", "random_scene", "reference_ground_viewpoint"]


def _covered(free, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lines = shapely.linestrings(np.stack([a, b], axis=1))
    return np.asarray(shapely.covers(free, lines), dtype=bool)


class BruteForcePaths:
    """Shortest paths over the full visibility graph of ``planner.corners`` in
    ``planner.free`` (the same region and corners, none of the shortcuts)."""

    def __init__(self, planner: PathPlanner) -> None:
        self.free = planner.free
        self.corners = np.asarray(planner.corners, float).reshape(-1, 2)
        v = len(self.corners)
        dist = np.zeros((v, v))
        if v:
            i, j = np.triu_indices(v, k=1)
            ok = _covered(self.free, self.corners[i], self.corners[j])
            lens = np.linalg.norm(self.corners[i] - self.corners[j], axis=1)
            dist[i[ok], j[ok]] = lens[ok]
            dist[j[ok], i[ok]] = lens[ok]
        self.apsp = shortest_path(dist, method="D", directed=False) if v else dist

    def _seen(self, p: np.ndarray) -> np.ndarray:
        """``(V,)`` straight length to every corner ``p`` sees (``inf`` elsewhere)."""
        v = len(self.corners)
        if not v:
            return np.zeros(0)
        ok = _covered(self.free, np.repeat(p[None, :], v, axis=0), self.corners)
        return np.where(ok, np.linalg.norm(self.corners - p, axis=1), np.inf)

    def distances(self, a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> np.ndarray:
        A = np.asarray(a, float).reshape(-1, 2)
        B = np.asarray(b, float).reshape(-1, 2)
        out = np.full((len(A), len(B)), np.inf)
        free_a = shapely.covers(self.free, shapely.points(A))
        free_b = shapely.covers(self.free, shapely.points(B))
        seen_b = [self._seen(q) for q in B]
        for i, p in enumerate(A):
            if not free_a[i]:
                continue
            sp = self._seen(p)
            via = np.min(sp[:, None] + self.apsp, axis=0) if len(sp) else sp
            for j, q in enumerate(B):
                if not free_b[j]:
                    continue
                best = np.min(via + seen_b[j]) if len(via) else np.inf
                if np.array_equal(p, q):
                    best = 0.0
                elif _covered(self.free, p[None, :], q[None, :])[0]:
                    best = min(best, float(np.linalg.norm(p - q)))
                out[i, j] = best
        return out


def reference_ground_viewpoint(
    footprint,
    target_en: Sequence[float],
    robot: Robot,
    *,
    ground: PathPlanner,
    obstacles: Obstacles,
    start_en: Sequence[float],
    brute: BruteForcePaths | None = None,
    candidates: int = 24,
    sight_samples: int = 16,
    max_standoff_factor: float = 3.0,
    standoff_step_m: float = 1.0,
) -> tuple[tuple[float, float], float, float, float] | None:
    """``(point, standoff_m, line_of_sight, approach_m)`` of the rule's choice, or ``None``."""
    brute = brute or BruteForcePaths(ground)
    t = np.asarray(target_en[:2], float)
    ring = footprint.exterior
    fr = np.linspace(0, 1, sight_samples, endpoint=False)
    samples = np.vstack(
        [shapely.get_coordinates(shapely.line_interpolate_point(ring, fr, normalized=True)), t]
    )
    if len(obstacles):
        blockers = unary_union([o.polygon for o in obstacles]).difference(footprint).buffer(-0.01)
    else:
        blockers = shapely.GeometryCollection()
    standoffs = np.arange(
        robot.standoff_m, robot.standoff_m * max_standoff_factor + 1e-9, standoff_step_m
    )
    for d in standoffs:
        grown = footprint.buffer(float(d), quad_segs=8).exterior
        pos = np.linspace(0, 1, candidates, endpoint=False)
        cands = shapely.get_coordinates(shapely.line_interpolate_point(grown, pos, normalized=True))
        cands = cands[ground.is_free(cands)]
        if not len(cands):
            continue
        approach = brute.distances([start_en[:2]], cands)[0]
        if blockers.is_empty:
            sight = np.ones(len(cands))
        else:
            a = np.repeat(cands, len(samples), axis=0)
            b = np.tile(samples, (len(cands), 1))
            hit = shapely.intersects(blockers, shapely.linestrings(np.stack([a, b], axis=1)))
            sight = 1.0 - hit.reshape(len(cands), len(samples)).mean(axis=1)
        ok = np.isfinite(approach) & (sight > 0)
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        k = idx[np.lexsort((idx, approach[idx], -np.round(sight[idx], 9)))[0]]
        return (float(cands[k, 0]), float(cands[k, 1])), float(d), float(sight[k]), approach[k]
    return None


def random_scene(seed: int, n_max: int = 8) -> tuple[Geofence, Obstacles]:
    """A 50 m site with a notched fence, an exclusion box and 1–``n_max`` obstacles:
    rotated boxes, axis-aligned boxes and octagons (trunks), overlapping at random."""
    rng = np.random.default_rng(seed)
    items = []
    for k in range(int(rng.integers(1, n_max + 1))):
        c = rng.uniform(5, 45, 2)
        kind = int(rng.integers(3))
        if kind == 2:
            poly: Polygon = Point(c).buffer(float(rng.uniform(0.2, 3.0)), quad_segs=2)
        else:
            w, h = rng.uniform(0.5, 8.0, 2)
            poly = box(c[0] - w / 2, c[1] - h / 2, c[0] + w / 2, c[1] + h / 2)
            if kind == 0:
                poly = affinity.rotate(poly, float(rng.uniform(0, 180)))
        items.append(Obstacle(obstacle_id=f"o{k}", polygon=poly, height_m=2.0))
    fence = Geofence(
        inclusion_polygons=(Polygon([(0, 0), (50, 0), (50, 30), (30, 50), (0, 50)]),),
        exclusion_polygons=(box(2, 40, 8, 46),),
        max_alt_m=40.0,
    )
    return fence, Obstacles(items=tuple(items))
