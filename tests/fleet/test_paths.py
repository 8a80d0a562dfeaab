"""Visibility-graph paths: shortest, obstacle-free, inside the fence."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, box

from coglance.errors import PlanningError
from coglance.fleet.geo import Geofence, Obstacle, Obstacles
from coglance.fleet.paths import PathPlanner, fence_blockers, fence_inclusion
from coglance.mission.spec import load_mission
from tests.fleet.path_reference import BruteForcePaths, random_scene
from tests.fleet.routing_scenarios import walled_yard

REPO = Path(__file__).resolve().parents[2]

R = 0.5


def ground_planner(site) -> PathPlanner:
    return planner_for(site.fence, site.obstacles)


def planner_for(fence: Geofence, obstacles: Obstacles, radius: float = R) -> PathPlanner:
    return PathPlanner(
        inclusion=fence_inclusion(fence),
        blockers=[*fence_blockers(fence), *(o.polygon for o in obstacles)],
        clearance_m=radius,
    )


def assert_clear(path, site) -> None:
    line = LineString(path)
    grown = site.obstacles.buffered(R).union()
    assert not line.intersects(grown), "path touches a grown obstacle"
    assert site.fence.region.covers(line), "path leaves the fence"


def test_a_clear_leg_is_a_straight_line() -> None:
    site = walled_yard()
    pp = ground_planner(site)
    assert pp.path((5, 5), (20, 30)) == ((5.0, 5.0), (20.0, 30.0))
    assert pp.distance((5, 5), (20, 30)) == pytest.approx(math.hypot(15, 25))


def test_a_leg_across_the_wall_walks_around_its_end() -> None:
    site = walled_yard()
    pp = ground_planner(site)
    a, b = (20.0, 5.0), (38.0, 5.0)
    path = pp.path(a, b)
    assert path is not None and len(path) >= 4  # two corners at the wall's north end
    assert max(y for _, y in path) > 30.0 + R
    assert_clear(path, site)
    assert LineString(path).length == pytest.approx(pp.distance(a, b))
    assert pp.distance(a, b) > 2 * (30.0 + R - 5.0)  # up past the wall end and back down


def test_unreachable_points_have_no_path() -> None:
    fence = Geofence(inclusion_polygons=(box(0, 0, 50, 50),))
    ring = box(20, 20, 30, 30).difference(box(21, 21, 29, 29))  # a closed pen
    obstacles = Obstacles(items=(Obstacle(obstacle_id="pen", polygon=ring),))
    pp = PathPlanner(inclusion=fence_inclusion(fence), blockers=[ring], clearance_m=R)
    assert np.isinf(pp.distance((5, 5), (25, 25)))
    assert pp.path((5, 5), (25, 25)) is None
    assert pp.path((5, 5), (20.2, 25)) is None  # inside the grown wall
    assert obstacles.blocked_points([(20.2, 25)])[0]


def test_distance_matrices_are_symmetric_and_memo_agrees() -> None:
    site = walled_yard()
    pp = ground_planner(site)
    rng = np.random.default_rng(3)
    pts = rng.uniform((1, 1), (59, 39), size=(40, 2))
    pts = pts[pp.is_free(pts)]
    cold = pp.distances(pts)
    warm = pp.distances(pts, memo=True)
    again = pp.distances(pts, memo=True)
    np.testing.assert_allclose(cold, warm)
    np.testing.assert_allclose(warm, again)
    np.testing.assert_allclose(warm, warm.T)
    euclid = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    assert (warm >= euclid - 1e-9).all()


def test_a_position_inside_the_clearance_is_moved_onto_free_space() -> None:
    site = walled_yard()
    pp = ground_planner(site)
    p = pp.nearest_free((29.2, 10.0), max_move_m=1.0)  # 0.3 m from the wall, radius 0.5
    assert pp.is_free([p])[0] and math.dist(p, (29.2, 10.0)) < 0.3
    with pytest.raises(PlanningError, match="from free space"):
        pp.nearest_free((30.0, 10.0), max_move_m=0.5)  # in the middle of the wall


@settings(max_examples=25, deadline=None)
@given(
    boxes=st.lists(
        st.tuples(st.floats(5, 40), st.floats(5, 40), st.floats(1, 8), st.floats(1, 8)),
        min_size=1,
        max_size=5,
    ),
    a=st.tuples(st.floats(1, 49), st.floats(1, 49)),
    b=st.tuples(st.floats(1, 49), st.floats(1, 49)),
)
def test_paths_never_touch_grown_obstacles_and_match_their_length(boxes, a, b) -> None:
    fence = Geofence(inclusion_polygons=(box(0, 0, 50, 50),))
    obs = Obstacles(
        items=tuple(
            Obstacle(obstacle_id=str(i), polygon=box(x, y, x + w, y + h))
            for i, (x, y, w, h) in enumerate(boxes)
        )
    )
    pp = PathPlanner(
        inclusion=fence_inclusion(fence), blockers=[o.polygon for o in obs], clearance_m=R
    )
    path = pp.path(a, b)
    d = pp.distance(a, b)
    ref = BruteForcePaths(pp).distances([a], [b])[0, 0]
    if path is None:
        assert np.isinf(d) and np.isinf(ref)
        return
    line = LineString(path) if len(set(path)) > 1 else None
    if line is not None:
        assert not line.intersects(obs.buffered(R).union())
        assert fence.region.covers(line)
        assert line.length == pytest.approx(d, abs=1e-6)
    assert d >= math.dist(a, b) - 1e-9
    assert d == pytest.approx(ref, abs=1e-6)  # never longer (nor shorter) than brute force


def free_points(pp: PathPlanner, rng: np.random.Generator, n: int, lo, hi) -> np.ndarray:
    pts = rng.uniform(lo, hi, size=(4 * n, 2))
    return pts[pp.is_free(pts)][:n]


@pytest.mark.parametrize("seed", range(12))
def test_distances_and_paths_equal_the_brute_force_visibility_graph(seed) -> None:
    fence, obstacles = random_scene(seed)
    pp = planner_for(fence, obstacles)
    rng = np.random.default_rng(100 + seed)
    pts = free_points(pp, rng, 14, (0.5, 0.5), (49.5, 49.5))
    ref = BruteForcePaths(pp).distances(pts, pts)
    memo = pp.distances(pts, memo=True)
    lazy = np.vstack([pp.distances([p], pts) for p in pts])  # one source, many targets
    for got in (memo, lazy):
        assert np.array_equal(np.isinf(got), np.isinf(ref))
        fin = np.isfinite(ref)
        np.testing.assert_allclose(got[fin], ref[fin], rtol=0, atol=1e-6)
    grown = obstacles.buffered(R).union()
    for i in range(0, len(pts) - 1, 2):
        path = pp.path(pts[i], pts[i + 1])
        if path is None:
            assert np.isinf(ref[i, i + 1])
            continue
        line = LineString(path)
        assert line.length == pytest.approx(ref[i, i + 1], abs=1e-6)
        assert not line.intersects(grown) and fence.region.covers(line)


@pytest.mark.slow
def test_on_the_construction_site_layer_distances_equal_the_brute_force_graph() -> None:
    spec = load_mission(REPO / "missions" / "construction-site")
    assert len(spec.obstacles) > 50  # the real layer: walls, shelters, trunks, cones ...
    pp = planner_for(spec.geofence, spec.obstacles)
    rng = np.random.default_rng(7)
    lo, hi = spec.geofence.bounds[:2], spec.geofence.bounds[2:]
    pts = free_points(pp, rng, 24, lo, hi)
    # points a centimetre off a grown obstacle, where a robot is put back on free space
    near = [pp.nearest_free(p, max_move_m=5.0) for p in rng.uniform(lo, hi, size=(40, 2))[:8]]
    pts = np.vstack([pts, near])
    ref = BruteForcePaths(pp).distances(pts, pts)
    memo = pp.distances(pts, memo=True)
    lazy = pp.distances(pts[:3], pts)
    assert np.isfinite(ref).mean() > 0.9
    for got in (memo, lazy):
        want = ref[: len(got)]
        assert np.array_equal(np.isinf(got), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(got[fin], want[fin], rtol=0, atol=1e-6)
