"""Visibility-graph paths: shortest, obstacle-free, inside the fence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, box

from coglance.errors import PlanningError
from fleet.geo import Geofence, Obstacle, Obstacles
from fleet.paths import PathPlanner, fence_blockers, fence_inclusion
from tests.fleet.routing_scenarios import walled_yard

R = 0.5


def ground_planner(site) -> PathPlanner:
    return PathPlanner(
        inclusion=fence_inclusion(site.fence),
        blockers=[*fence_blockers(site.fence), *(o.polygon for o in site.obstacles)],
        clearance_m=R,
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
    if path is None:
        assert np.isinf(d)
        return
    line = LineString(path) if len(set(path)) > 1 else None
    if line is not None:
        assert not line.intersects(obs.buffered(R).union())
        assert fence.region.covers(line)
        assert line.length == pytest.approx(d, abs=1e-6)
    assert d >= math.dist(a, b) - 1e-9
