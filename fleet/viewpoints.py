"""Where each robot looks from: aerial camera sweeps and ground-level viewpoints.

Paper, appendix on uncertainty resolution: the aerial robot flies a fixed circular
sweep of eight viewpoints around each occlusion with the camera on it; the ground robot
gets one ground-level viewpoint per occlusion, chosen clear of known obstacles.

* :func:`aerial_sweep` — ``robot.sweep_points`` points on a circle around the target
  (radius: the robot's ``sweep_radius_m``, else the footprint's bounding radius plus
  ``sweep_margin_m``), at ``sweep_alt_m``, yaw at the centre. A point the drone may not
  occupy (outside the fence, in an exclusion zone, inside an obstacle taller than the
  sweep) is moved inward along its ray, down to ``min_radius_fraction`` of the radius,
  or dropped with a recorded reason; a sweep left with fewer than ``min_points`` is
  marked :attr:`Sweep.degraded`. :meth:`Sweep.ordered_from` starts the sweep at the
  point nearest the previous stop and goes round in the direction that skips the
  longest chord (then the one that continues the incoming heading).
* :func:`ground_viewpoint` — candidates on the footprint grown by ``standoff_m``
  (further out in steps if none is usable), kept when clear of obstacles grown by the
  body radius, inside the fence, reachable from the robot and seeing some of the
  footprint; the best has the clearest line of sight to the footprint (fraction of
  footprint samples not hidden by obstacles), then the shortest approach path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from coglance.errors import PlanningError
from coglance.fleet.geo import Geofence, Obstacles, bearing_deg
from coglance.fleet.paths import PathPlanner
from coglance.fleet.routes import Viewpoint
from coglance.fleet.tasks import Robot, RobotKind

__all__ = [
    "DroppedViewpoint",
    "GroundView",
    "MovedViewpoint",
    "SightIndex",
    "Sweep",
    "aerial_sweep",
    "ground_viewpoint",
    "sweep_radius_m",
]


# Obstacles this much beyond the reach of the sight lines are still merged in (the
# union and the 1 cm erosion then see the same shapes near every sight line).
_SIGHT_MARGIN_M = 0.5


@dataclass(frozen=True, kw_only=True)
class DroppedViewpoint:
    """A sweep point that could not be used, and why (``bearing_deg`` from the centre)."""

    bearing_deg: float
    reason: str


@dataclass(frozen=True, kw_only=True)
class MovedViewpoint:
    """A sweep point pulled inward along its ray to stay in the allowed region."""

    bearing_deg: float
    from_radius_m: float
    to_radius_m: float
    reason: str


@dataclass(frozen=True, kw_only=True)
class Sweep:
    """An aerial sweep around one target.

    Parameters
    ----------
    center_en
        The target looked at (ENU metres).
    radius_m
        Nominal sweep radius.
    viewpoints
        Usable viewpoints in angular order (compass bearing from the centre,
        clockwise), starting after the skipped chord when a chord is unflyable.
    bearings_deg
        Bearing from the centre of each viewpoint.
    dropped, moved
        What happened to the points that were not usable as placed.
    min_points
        Below this many usable points the sweep is :attr:`degraded`.
    cyclic
        Whether the flight may start anywhere (every chord of the ring is flyable);
        otherwise it must run from the first to the last viewpoint or back.
    """

    center_en: tuple[float, float]
    radius_m: float
    viewpoints: tuple[Viewpoint, ...]
    bearings_deg: tuple[float, ...]
    dropped: tuple[DroppedViewpoint, ...] = ()
    moved: tuple[MovedViewpoint, ...] = ()
    min_points: int = 5
    cyclic: bool = True

    @property
    def degraded(self) -> bool:
        """Fewer than ``min_points`` usable viewpoints."""
        return len(self.viewpoints) < self.min_points

    @property
    def usable(self) -> bool:
        return bool(self.viewpoints)

    def _chords(self) -> np.ndarray:
        xy = np.array([vp.en for vp in self.viewpoints])
        return np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1)  # chord k: k -> k+1

    @property
    def path_length_m(self) -> float:
        """Horizontal length of the sweep flight (the ring minus its skipped chord).

        The routing cost of a visit; :meth:`ordered_from` may skip a different chord,
        so the flown length differs from this by less than one chord.
        """
        if len(self.viewpoints) < 2:
            return 0.0
        chords = self._chords()
        if not self.cyclic:
            return float(chords[:-1].sum())
        return float(chords.sum() - chords.max())

    def ordered_from(
        self, previous_en: Sequence[float], heading_deg: float | None = None
    ) -> tuple[Viewpoint, ...]:
        """Viewpoints in flying order, starting on the side nearest ``previous_en``.

        Parameters
        ----------
        previous_en
            Where the drone comes from (previous stop's last viewpoint or its position).
        heading_deg
            Its heading on arrival, if known; breaks ties so the sweep continues it.
        """
        vps = self.viewpoints
        n = len(vps)
        if n <= 1:
            return vps
        xy = np.array([vp.en for vp in vps])
        p = np.asarray(previous_en[:2], float)
        if not self.cyclic:
            forward = np.linalg.norm(xy[0] - p) <= np.linalg.norm(xy[-1] - p)
            return vps if forward else tuple(reversed(vps))
        start = int(np.argmin(np.linalg.norm(xy - p, axis=1)))
        chords = self._chords()
        skip_fwd = chords[(start - 1) % n]  # going clockwise skips the chord into start
        skip_back = chords[start]  # going anticlockwise skips the chord out of start
        if abs(skip_fwd - skip_back) > 1e-6:
            clockwise = skip_fwd > skip_back
        elif heading_deg is not None:
            nxt = bearing_deg(xy[start], xy[(start + 1) % n])
            diff = abs((nxt - heading_deg + 180.0) % 360.0 - 180.0)
            clockwise = diff <= 90.0
        else:
            clockwise = True
        order = (
            [(start + k) % n for k in range(n)]
            if clockwise
            else [(start - k) % n for k in range(n)]
        )
        return tuple(vps[k] for k in order)


def sweep_radius_m(footprint: Polygon, robot: Robot) -> float:
    """The sweep radius for a footprint: the robot's fixed radius, else bounding + margin."""
    if robot.sweep_radius_m is not None:
        return robot.sweep_radius_m
    return float(shapely.minimum_bounding_radius(footprint)) + robot.sweep_margin_m


def _why_blocked(fence: Geofence, point: tuple[float, float], margin_m: float) -> str:
    if not fence.contains(point):
        for i, poly in enumerate(fence.exclusion_polygons):
            if poly.covers(shapely.Point(point)):
                return f"inside exclusion polygon {i}"
        for i, c in enumerate(fence.exclusion_circles):
            if math.hypot(point[0] - c.center_e_m, point[1] - c.center_n_m) < c.radius_m:
                return f"inside exclusion circle {i}"
        return "outside the geofence"
    if fence.distance_to_boundary(point) < margin_m:
        return f"within the {margin_m:g} m fence margin"
    return "inside an obstacle taller than the sweep"


def aerial_sweep(
    center_en: Sequence[float],
    footprint: Polygon,
    robot: Robot,
    *,
    fence: Geofence,
    air: PathPlanner,
    min_points: int = 5,
    min_radius_fraction: float = 0.5,
    radial_step_m: float = 0.25,
) -> Sweep:
    """The sweep of one aerial robot around one target.

    Parameters
    ----------
    center_en
        Target (occlusion centroid or request point), ENU metres.
    footprint
        The target's footprint (sizes the radius when the robot has none).
    robot
        An aerial robot.
    fence
        The geofence (for the altitude check and the drop reasons).
    air
        The robot's aerial free space (fence shrunk by its margin, minus exclusion
        zones and tall obstacles); see :meth:`fleet.routing_costs.TravelModel.planner`.
    min_points
        Fewer usable points than this marks the sweep degraded.
    min_radius_fraction
        How far inward (fraction of the radius) a point may be moved.
    radial_step_m
        Resolution of the inward search.

    Raises
    ------
    PlanningError
        If the robot is not aerial or its sweep altitude is outside the fence's band.
    """
    if robot.kind is not RobotKind.AERIAL:
        raise PlanningError(f"robot {robot.robot_id!r} is not aerial; it cannot fly a sweep")
    if not fence.alt_ok(robot.sweep_alt_m):
        raise PlanningError(
            f"robot {robot.robot_id!r}: sweep_alt_m {robot.sweep_alt_m} m is outside the "
            f"fence's altitude band [{fence.min_alt_m}, {fence.max_alt_m}] m"
        )
    c = (float(center_en[0]), float(center_en[1]))
    r = sweep_radius_m(footprint, robot)
    n = robot.sweep_points
    bearings = [360.0 * k / n for k in range(n)]
    radii = np.arange(r, r * min_radius_fraction - 1e-9, -radial_step_m)
    kept: list[tuple[float, tuple[float, float]]] = []
    dropped: list[DroppedViewpoint] = []
    moved: list[MovedViewpoint] = []
    # Every bearing's inward ray at once: (bearings, radii) points, one free-space test.
    sin = np.array([math.sin(math.radians(b)) for b in bearings])
    cos = np.array([math.cos(math.radians(b)) for b in bearings])
    rays = np.stack(
        [c[0] + radii[None, :] * sin[:, None], c[1] + radii[None, :] * cos[:, None]], axis=-1
    )
    free = air.is_free(rays.reshape(-1, 2)).reshape(len(bearings), len(radii))
    for b, ring, ok in zip(bearings, rays, free, strict=True):
        nominal = (float(ring[0, 0]), float(ring[0, 1]))
        if ok[0]:
            kept.append((b, nominal))
            continue
        why = _why_blocked(fence, nominal, air.clearance_m)
        if ok.any():
            k = int(np.argmax(ok))
            kept.append((b, (float(ring[k, 0]), float(ring[k, 1]))))
            moved.append(
                MovedViewpoint(
                    bearing_deg=b, from_radius_m=r, to_radius_m=float(radii[k]), reason=why
                )
            )
        else:
            dropped.append(
                DroppedViewpoint(
                    bearing_deg=b,
                    reason=f"{why}; no allowed point down to {r * min_radius_fraction:.1f} m",
                )
            )
    kept, cyclic, more = _cut_unflyable_chords(kept, air)
    dropped.extend(more)
    vps = tuple(
        Viewpoint(
            e_m=p[0],
            n_m=p[1],
            alt_m=robot.sweep_alt_m,
            yaw_deg=bearing_deg(p, c),
            hold_s=robot.hold_s,
        )
        for _, p in kept
    )
    return Sweep(
        center_en=c,
        radius_m=r,
        viewpoints=vps,
        bearings_deg=tuple(b for b, _ in kept),
        dropped=tuple(sorted(dropped, key=lambda d: d.bearing_deg)),
        moved=tuple(moved),
        min_points=min_points,
        cyclic=cyclic,
    )


def _cut_unflyable_chords(
    kept: list[tuple[float, tuple[float, float]]], air: PathPlanner
) -> tuple[list[tuple[float, tuple[float, float]]], bool, list[DroppedViewpoint]]:
    """Keep a flyable chain of sweep points.

    A chord between neighbouring points that leaves the free space cannot be flown.
    With no such chord the ring is cyclic; with one, the chain is cut there; with more,
    the longest flyable run is kept and the other points are dropped.
    """
    n = len(kept)
    if n < 2:
        return kept, True, []
    pts = np.array([p for _, p in kept])
    ok = air.segments_free(pts, np.roll(pts, -1, axis=0))  # chord k: k -> k+1
    if n == 2:
        ok[1] = ok[0]
    bad = [k for k in range(n) if not ok[k]]
    if not bad:
        return kept, True, []
    # A run starts after a bad chord and ends at the point before the next one.
    runs: list[list[int]] = []
    for j, k in enumerate(bad):
        nxt = bad[(j + 1) % len(bad)]
        runs.append([(k + 1 + m) % n for m in range((nxt - k - 1) % n + 1)])
    best = max(runs, key=lambda run: (len(run), -run[0]))
    drop = [kept[i] for i in range(n) if i not in best]
    return (
        [kept[i] for i in best],
        False,
        [
            DroppedViewpoint(
                bearing_deg=b, reason="the sweep chord to it leaves the allowed airspace"
            )
            for b, _ in drop
        ],
    )


@dataclass(frozen=True, kw_only=True)
class GroundView:
    """The ground robot's viewpoint for one target, or why there is none.

    Parameters
    ----------
    viewpoint
        Ground-level viewpoint facing the target, or ``None``.
    reason
        Why there is no viewpoint (``None`` when there is one).
    standoff_m
        Distance actually kept from the footprint.
    line_of_sight
        Fraction of footprint samples visible from the viewpoint, ``[0, 1]``.
    approach_m
        Length of the obstacle-free path from the robot's position.
    fresh
        Whether it looks from a side the target was not already looked at from.
    """

    viewpoint: Viewpoint | None
    reason: str | None = None
    standoff_m: float | None = None
    line_of_sight: float | None = None
    approach_m: float | None = None
    #: Whether the viewpoint looks from a side none of ``looked_from`` did (``True``
    #: when there was nothing to avoid).
    fresh: bool = True


class SightIndex:
    """The obstacle layer indexed for line-of-sight tests around one footprint at a time.

    Build it once per obstacle layer (a :class:`fleet.routing_costs.TravelModel` does)
    and pass it, with that same layer, to :func:`ground_viewpoint`; the blockers of a
    footprint are then made from the obstacles near it instead of the whole layer.
    Sight lines from a ring of candidates never leave the convex hull of the footprint
    and target grown by the ring's standoff, and the 1 cm erosion only looks 1 cm
    around a point, so along those lines the near obstacles give the same blockers.
    """

    def __init__(self, obstacles: Obstacles) -> None:
        self._polygons = [o.polygon for o in obstacles]
        self._tree = shapely.STRtree(self._polygons)

    def blockers(
        self, footprint: Polygon, target_en: Sequence[float], reach_m: float
    ) -> BaseGeometry:
        """Obstacles that hide ``footprint`` from up to ``reach_m`` away: their part
        outside it, shrunk 1 cm so that grazing a corner does not count as blocked."""
        if not self._polygons:
            return shapely.GeometryCollection()
        hull = shapely.union(footprint, shapely.Point(target_en[:2])).convex_hull
        near = np.sort(self._tree.query(hull.buffer(reach_m + _SIGHT_MARGIN_M)))
        if not len(near):
            return shapely.GeometryCollection()
        g = unary_union([self._polygons[k] for k in near]).difference(footprint).buffer(-0.01)
        shapely.prepare(g)
        return g


def _line_of_sight(cands: np.ndarray, samples: np.ndarray, blockers: BaseGeometry) -> np.ndarray:
    if blockers.is_empty:
        return np.ones(len(cands))
    a = np.repeat(cands, len(samples), axis=0)
    b = np.tile(samples, (len(cands), 1))
    hit = shapely.intersects(blockers, shapely.linestrings(np.stack([a, b], axis=1)))
    return 1.0 - hit.reshape(len(cands), len(samples)).mean(axis=1)


def ground_viewpoint(
    footprint: Polygon,
    target_en: Sequence[float],
    robot: Robot,
    *,
    ground: PathPlanner,
    obstacles: Obstacles,
    start_en: Sequence[float],
    candidates: int = 24,
    sight_samples: int = 16,
    max_standoff_factor: float = 3.0,
    standoff_step_m: float = 1.0,
    sight: SightIndex | None = None,
    looked_from: Sequence[Sequence[float]] = (),
    fresh_angle_deg: float = 60.0,
) -> GroundView:
    """The ground robot's viewpoint on one target.

    Parameters
    ----------
    footprint, target_en
        What is looked at (ENU metres); the yaw faces ``target_en``.
    robot
        A ground robot (standoff, body radius, hold).
    ground
        The robot's free space: fence shrunk by the body radius minus obstacles grown
        by it (see :meth:`fleet.routing_costs.TravelModel.planner`).
    obstacles
        The obstacle layer (unbuffered) for the line-of-sight test.
    start_en
        Where the robot approaches from (its position when the task is created).
    candidates
        Candidate points per standoff ring.
    sight_samples
        Points on the footprint boundary tested for line of sight (plus the target).
    max_standoff_factor, standoff_step_m
        If no candidate at ``standoff_m`` is usable, rings further out by the step
        are tried up to ``standoff_m * max_standoff_factor``.
    sight
        ``obstacles`` indexed (:class:`SightIndex` of the same layer); built here when
        not given. Pass one when choosing many viewpoints on the same layer.
    looked_from, fresh_angle_deg
        ``(east_m, north_m)`` points the target was already looked at from (an earlier
        attempt of an active-perception request). A candidate whose bearing from the
        target is within ``fresh_angle_deg`` of any of theirs repeats that view; fresh
        sides that see more than half of the footprint are searched first, on every
        ring, and a repeated side is taken only when there is none
        (:attr:`GroundView.fresh` says which it got).
    """
    if robot.kind is not RobotKind.GROUND:
        raise PlanningError(f"robot {robot.robot_id!r} is not a ground robot")
    t = (float(target_en[0]), float(target_en[1]))
    ring = footprint.exterior
    samples = np.vstack(
        [
            np.array(
                [
                    (p.x, p.y)
                    for p in shapely.line_interpolate_point(
                        ring, np.linspace(0, 1, sight_samples, endpoint=False), normalized=True
                    )
                ]
            ),
            [t],
        ]
    )
    standoffs = np.arange(
        robot.standoff_m, robot.standoff_m * max_standoff_factor + 1e-9, standoff_step_m
    )
    if sight is None:
        sight = SightIndex(obstacles)
    if not fresh_angle_deg >= 0.0:
        raise PlanningError(f"fresh_angle_deg must be >= 0 degrees, got {fresh_angle_deg}")
    seen = [bearing_deg(t, q) for q in looked_from if math.dist(t, q[:2]) > 1e-6]
    reason = "no candidate point around the footprint is clear of obstacles inside the fence"
    rings: dict[float, tuple[np.ndarray, np.ndarray] | None] = {}  # each ring seen once
    for fresh_only in (True, False) if seen else (False,):
        for d in map(float, standoffs):
            if d not in rings:
                rings[d] = _ring(footprint, t, d, candidates, samples, ground, sight)
            ring = rings[d]
            if ring is None:
                continue
            cands, frac = ring
            if fresh_only:
                b = np.degrees(np.arctan2(cands[:, 0] - t[0], cands[:, 1] - t[1]))
                keep = np.all([_angle_apart(b, a) >= fresh_angle_deg for a in seen], axis=0)
                cands, frac = cands[keep], frac[keep]
                if not len(cands):
                    continue
            got = _pick(cands, frac, ground, start_en, _FRESH_MIN_SIGHT if fresh_only else 0.0)
            if isinstance(got, str):
                reason = got
                continue
            k, approach = got
            p = (float(cands[k, 0]), float(cands[k, 1]))
            vp = Viewpoint(
                e_m=p[0], n_m=p[1], alt_m=0.0, yaw_deg=bearing_deg(p, t), hold_s=robot.hold_s
            )
            fresh = all(_angle_apart(bearing_deg(t, p), b) >= fresh_angle_deg for b in seen)
            return GroundView(
                viewpoint=vp,
                standoff_m=d,
                line_of_sight=float(frac[k]),
                approach_m=approach,
                fresh=fresh,
            )
    return GroundView(
        viewpoint=None,
        reason=f"{reason} (standoff {robot.standoff_m:g}-{standoffs[-1]:g} m)",
    )


#: A fresh side must see more than half of the footprint samples to be preferred over
#: a repeated one (a sliver of a view from elsewhere is not a better look).
_FRESH_MIN_SIGHT = 0.5


def _angle_apart(a_deg, b_deg):  # floats or numpy arrays
    """Smallest angle between two bearings, degrees in ``[0, 180]``."""
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


def _ring(
    footprint: Polygon,
    t: tuple[float, float],
    d: float,
    candidates: int,
    samples: np.ndarray,
    ground: PathPlanner,
    sight: SightIndex,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The free candidates on the standoff ring ``d`` and the share of the samples each
    sees, or ``None`` when none is free."""
    grown = footprint.buffer(d, quad_segs=8).exterior
    fr = np.linspace(0, 1, candidates, endpoint=False)
    cands = np.array(
        [(p.x, p.y) for p in shapely.line_interpolate_point(grown, fr, normalized=True)]
    )
    free = ground.is_free(cands)
    if not free.any():
        return None
    cands = cands[free]
    return cands, _line_of_sight(cands, samples, sight.blockers(footprint, t, d))


def _pick(
    cands: np.ndarray,
    frac: np.ndarray,
    ground: PathPlanner,
    start_en: Sequence[float],
    min_sight: float,
) -> tuple[int, float] | str:
    """``(index, approach length)`` of the most-seeing reachable candidate, then the
    shortest approach (then the first), among those seeing more than ``min_sight``; or
    why there is none. Approaches are computed best-seeing group first, and only as far
    as needed."""
    level = np.round(frac, 9)
    approach = np.full(len(cands), np.nan)
    for lev in np.unique(level[level > min_sight])[::-1]:
        grp = np.flatnonzero(level == lev)
        approach[grp] = ground.distances([start_en[:2]], cands[grp])[0]
        ok = grp[np.isfinite(approach[grp])]
        if len(ok):
            k = int(ok[np.lexsort((ok, approach[ok]))[0]])
            return k, float(approach[k])
    rest = np.flatnonzero(np.isnan(approach))
    if len(rest):
        approach[rest] = ground.distances([start_en[:2]], cands[rest])[0]
    if not np.isfinite(approach).any():
        return (
            "every clear candidate point is unreachable from the robot's position "
            f"({start_en[0]:.1f} E, {start_en[1]:.1f} N)"
        )
    return "no reachable candidate point has a line of sight to the footprint"
