"""Viewpoints: aerial sweeps on the occlusion, ground viewpoints clear and in sight."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from coglance.errors import PlanningError
from coglance.fleet.geo import Geofence, Obstacle, Obstacles, bearing_deg
from coglance.fleet.routing import Site, SolveParams, solve
from coglance.fleet.routing_costs import TravelModel
from coglance.fleet.viewpoints import SightIndex, aerial_sweep, ground_viewpoint, sweep_radius_m
from coglance.mission.spec import load_mission
from tests.fleet.path_reference import BruteForcePaths, random_scene, reference_ground_viewpoint
from tests.fleet.routing_scenarios import (
    drone,
    open_field,
    quadruped,
    random_problem,
    square,
    walled_yard,
)


def sweep_at(site: Site, center, robot=None, footprint=None):
    robot = robot or drone()
    tm = TravelModel(site)
    return aerial_sweep(
        center,
        footprint or square(*center),
        robot,
        fence=site.fence,
        air=tm.planner(robot),
    )


def yaw_error_deg(vp, target) -> float:
    return abs((vp.yaw_deg - bearing_deg(vp.en, target) + 180.0) % 360.0 - 180.0)


def test_a_free_sweep_has_eight_points_on_the_circle_looking_at_the_centre() -> None:
    s = sweep_at(open_field(), (50.0, 50.0))
    assert len(s.viewpoints) == 8 and not s.dropped and not s.moved and s.cyclic
    for vp in s.viewpoints:
        assert math.dist(vp.en, (50, 50)) == pytest.approx(4.0)
        assert vp.alt_m == 10.0 and vp.hold_s == 1.0
        assert yaw_error_deg(vp, (50, 50)) < 1.0
    assert s.bearings_deg == tuple(45.0 * k for k in range(8))
    assert s.path_length_m == pytest.approx(7 * 2 * 4.0 * math.sin(math.pi / 8))


def test_the_radius_comes_from_the_footprint_when_the_robot_has_none() -> None:
    fp = box(40, 40, 46, 48)  # bounding radius 5
    r = drone(sweep_radius_m=None, sweep_margin_m=3.0)
    assert sweep_radius_m(fp, r) == pytest.approx(8.0)
    s = sweep_at(open_field(), (43.0, 44.0), robot=r, footprint=fp)
    assert all(math.dist(vp.en, (43, 44)) == pytest.approx(8.0) for vp in s.viewpoints)


def test_points_outside_the_fence_move_inward_or_are_dropped_with_a_reason() -> None:
    site = open_field()
    moved = sweep_at(site, (3.0, 50.0))  # west points would be at x = -1
    assert {m.bearing_deg for m in moved.moved} == {225.0, 270.0, 315.0}
    assert len(moved.viewpoints) == 8
    assert all(("outside the geofence" in m.reason) or ("margin" in m.reason) for m in moved.moved)
    assert any("outside the geofence" in m.reason for m in moved.moved)
    dropped = sweep_at(site, (1.5, 50.0))  # even half the radius is outside
    assert 270.0 in {d.bearing_deg for d in dropped.dropped}
    assert all(d.reason for d in dropped.dropped)
    for s in (moved, dropped):
        for vp in s.viewpoints:
            assert site.fence.contains(vp.en, vp.alt_m)
            assert yaw_error_deg(vp, s.center_en) < 1.0


def test_a_sweep_with_fewer_than_five_points_is_degraded() -> None:
    s = sweep_at(open_field(), (1.2, 1.2))
    assert len(s.viewpoints) < 5 and s.degraded and s.usable


def test_exclusion_zones_and_tall_obstacles_keep_sweep_points_out() -> None:
    site = walled_yard()  # exclusion box x 40-50, y 10-25
    s = sweep_at(site, (45.0, 29.0))  # the southern points fall in the zone
    assert s.moved or s.dropped
    for vp in s.viewpoints:
        assert site.fence.contains(vp.en)
    tall = Obstacle(obstacle_id="crane", polygon=box(52.5, 44, 58, 56), height_m=30.0)
    low = Obstacle(obstacle_id="shed", polygon=box(40, 45, 47, 55), height_m=3.0)
    site2 = Site(fence=open_field().fence, obstacles=Obstacles(items=(tall, low)))
    s2 = sweep_at(site2, (50.0, 50.0))
    assert {m.bearing_deg for m in s2.moved} | {d.bearing_deg for d in s2.dropped} >= {90.0}
    assert all(not tall.polygon.buffer(1.0).contains(Point(vp.en)) for vp in s2.viewpoints)
    assert any(low.polygon.contains(Point(vp.en)) for vp in s2.viewpoints)  # flies over it


def test_a_sweep_above_the_fence_ceiling_is_refused() -> None:
    with pytest.raises(PlanningError, match="sweep_alt_m 50"):
        sweep_at(open_field(max_alt_m=40.0), (50.0, 50.0), robot=drone(sweep_alt_m=50.0))


def test_the_sweep_starts_nearest_the_previous_stop_and_goes_round() -> None:
    s = sweep_at(open_field(), (50.0, 50.0))
    for prev in [(50.0, 80.0), (90.0, 50.0), (20.0, 20.0)]:
        order = s.ordered_from(prev)
        d = [math.dist(vp.en, prev) for vp in s.viewpoints]
        assert order[0] == s.viewpoints[int(np.argmin(d))]
        idx = [s.viewpoints.index(vp) for vp in order]
        steps = {(b - a) % 8 for a, b in itertools.pairwise(idx)}
        assert steps in ({1}, {7})  # one direction round the circle
        assert sorted(idx) == list(range(8))


def ground_view(site, footprint, start=(5.0, 20.0), robot=None):
    robot = robot or quadruped()
    tm = TravelModel(site)
    c = footprint.centroid
    return ground_viewpoint(
        footprint,
        (c.x, c.y),
        robot,
        ground=tm.planner(robot),
        obstacles=site.obstacles,
        start_en=start,
    )


def test_a_ground_viewpoint_keeps_the_standoff_faces_the_target_and_is_clear() -> None:
    site = walled_yard()
    fp = square(15.0, 20.0)
    gv = ground_view(site, fp)
    vp = gv.viewpoint
    assert vp is not None and gv.reason is None
    assert fp.distance(Point(vp.en)) == pytest.approx(2.0, rel=0.02)
    assert yaw_error_deg(vp, (15.0, 20.0)) < 1.0 and vp.alt_m == 0.0
    assert not site.obstacles.buffered(0.5).blocked_points([vp.en])[0]
    assert site.fence.contains(vp.en) and gv.line_of_sight == 1.0
    # with a clear view everywhere the shortest approach wins: the west side
    assert vp.e_m < 15.0


def test_the_ground_viewpoint_prefers_a_clear_line_of_sight_over_a_short_walk() -> None:
    post = Obstacle(obstacle_id="post", polygon=box(12.2, 17.0, 12.5, 23.0), height_m=2.0)
    site = Site(fence=walled_yard().fence, obstacles=Obstacles(items=(post,)))
    fp = square(14.0, 20.0)  # x 13-15; the post hides it from the west
    gv = ground_view(site, fp, start=(2.0, 20.0))
    assert gv.viewpoint is not None
    assert gv.line_of_sight == 1.0
    assert gv.viewpoint.e_m > 12.5  # not behind the post, although the robot is west


def test_a_second_look_comes_from_another_side_unless_none_is_usable() -> None:
    site = walled_yard()
    fp = Point(15.0, 20.0).buffer(0.5)
    robot = quadruped()
    tm = TravelModel(site)

    def view(looked_from, fp=fp, site=site, tm=tm):
        return ground_viewpoint(
            fp,
            (15.0, 20.0),
            robot,
            ground=tm.planner(robot),
            obstacles=site.obstacles,
            start_en=(5.0, 20.0),
            looked_from=looked_from,
        )

    first = view(())
    assert first.viewpoint is not None and first.fresh
    # the robot stands at its first viewpoint: without the history it would pick it again
    again = ground_viewpoint(
        fp,
        (15.0, 20.0),
        robot,
        ground=tm.planner(robot),
        obstacles=site.obstacles,
        start_en=first.viewpoint.en,
    )
    assert math.dist(again.viewpoint.en, first.viewpoint.en) < 1e-6
    second = view([first.viewpoint.en])
    assert second.viewpoint is not None and second.fresh
    b1 = bearing_deg((15.0, 20.0), first.viewpoint.en)
    b2 = bearing_deg((15.0, 20.0), second.viewpoint.en)
    assert abs((b2 - b1 + 180.0) % 360.0 - 180.0) >= 60.0
    assert fp.distance(Point(second.viewpoint.en)) == pytest.approx(2.0, rel=0.02)
    assert yaw_error_deg(second.viewpoint, (15.0, 20.0)) < 1.0
    # looked at from every side already: it still gets a viewpoint, marked as a repeat
    ring = [
        (15.0 + 3 * math.sin(math.radians(a)), 20.0 + 3 * math.cos(math.radians(a)))
        for a in range(0, 360, 45)
    ]
    third = view(ring)
    assert third.viewpoint is not None and not third.fresh
    assert third.viewpoint.en == first.viewpoint.en


def test_a_second_look_is_not_taken_behind_a_wall_to_be_different() -> None:
    # walls 1.2 m north, south and east of the target: the west side sees it all, the
    # north-west only a sliver past the north wall's end
    walls = tuple(
        Obstacle(obstacle_id=k, polygon=g, height_m=2.0)
        for k, g in (
            ("n", box(14.0, 21.2, 18.0, 21.5)),
            ("s", box(13.0, 18.5, 18.0, 18.8)),
            ("e", box(16.2, 18.5, 16.5, 21.5)),
        )
    )
    site = Site(fence=walled_yard().fence, obstacles=Obstacles(items=walls))
    fp = Point(15.0, 20.0).buffer(0.5)
    robot = quadruped()
    tm = TravelModel(site)
    kw = dict(ground=tm.planner(robot), obstacles=site.obstacles, start_en=(5.0, 20.0))
    first = ground_viewpoint(fp, (15.0, 20.0), robot, **kw)
    assert first.viewpoint is not None and first.viewpoint.e_m < 13.0
    second = ground_viewpoint(fp, (15.0, 20.0), robot, looked_from=[first.viewpoint.en], **kw)
    assert second.viewpoint is not None and not second.fresh
    assert second.viewpoint.en == first.viewpoint.en
    assert second.line_of_sight == first.line_of_sight > 0.5


def test_a_negative_fresh_angle_is_refused() -> None:
    site = walled_yard()
    robot = quadruped()
    with pytest.raises(PlanningError, match="fresh_angle_deg"):
        ground_viewpoint(
            square(15.0, 20.0),
            (15.0, 20.0),
            robot,
            ground=TravelModel(site).planner(robot),
            obstacles=site.obstacles,
            start_en=(5.0, 20.0),
            looked_from=[(10.0, 20.0)],
            fresh_angle_deg=-1.0,
        )


def test_no_ground_viewpoint_when_the_footprint_is_fenced_in() -> None:
    pen = box(10, 10, 30, 30).difference(box(11, 11, 29, 29))
    site = Site(
        fence=Geofence(inclusion_polygons=(box(0, 0, 60, 40),)),
        obstacles=Obstacles(items=(Obstacle(obstacle_id="pen", polygon=pen),)),
    )
    gv = ground_view(site, square(20.0, 20.0), start=(5.0, 5.0))
    assert gv.viewpoint is None and "unreachable" in gv.reason


@pytest.mark.parametrize("seed", [0, 1])
def test_every_planned_viewpoint_is_inside_the_fence_and_clear_of_obstacles(seed) -> None:
    site = walled_yard()
    problem = random_problem(seed, 16, site=site)
    plan = solve(problem, SolveParams(time_limit_s=None, solution_limit=100))
    grown = site.obstacles.buffered(0.5).union()
    for route, robot in zip(plan.routes, problem.robots, strict=True):
        for stop in route.stops:
            for vp in stop.viewpoints:
                assert site.fence.contains(vp.en, vp.alt_m)
                assert yaw_error_deg(vp, stop.target_en) < 1.0
                if robot.kind.value == "ground":
                    assert not shapely.intersects_xy(grown, *vp.en)


def assert_same_choice(gv, ref) -> None:
    if ref is None:
        assert gv.viewpoint is None and gv.reason
        return
    point, standoff, sight, approach = ref
    assert gv.viewpoint is not None, gv.reason
    assert gv.viewpoint.en == pytest.approx(point, abs=1e-9)
    assert gv.standoff_m == pytest.approx(standoff)
    assert gv.line_of_sight == pytest.approx(sight, abs=1e-12)
    assert gv.approach_m == pytest.approx(approach, abs=1e-6)


@pytest.mark.parametrize("seed", range(10))
def test_ground_viewpoints_follow_the_rule_spelt_out(seed) -> None:
    rng = np.random.default_rng(seed)
    fence, scene = random_scene(seed, n_max=12)
    c = rng.uniform(15, 35, 2)
    half = float(rng.uniform(0.5, 2.0))
    fp = square(float(c[0]), float(c[1]), half=half)
    # trunks round the footprint: they block candidate points and hide parts of it, so
    # the choice turns on sight, approach and, now and then, a further ring
    trunks = []
    for k in range(int(rng.integers(10, 60))):
        r, a = half * math.sqrt(2) + rng.uniform(0.3, 4.0), rng.uniform(0, 2 * math.pi)
        p = c + r * np.array([math.cos(a), math.sin(a)])
        trunk = Point(p).buffer(float(rng.uniform(0.15, 0.6)), quad_segs=2)
        trunks.append(Obstacle(obstacle_id=f"t{k}", polygon=trunk, height_m=8.0))
    items = tuple(o for o in scene if not o.polygon.intersects(fp)) + tuple(trunks)
    obstacles = Obstacles(items=items)
    site = Site(fence=fence, obstacles=obstacles)
    robot = quadruped()
    ground = TravelModel(site).planner(robot)
    start = ground.nearest_free(rng.uniform(5, 45, 2), max_move_m=10.0)
    kw = {"ground": ground, "obstacles": obstacles, "start_en": start}
    gv = ground_viewpoint(fp, (c[0], c[1]), robot, sight=SightIndex(obstacles), **kw)
    ref = reference_ground_viewpoint(fp, c, robot, brute=BruteForcePaths(ground), **kw)
    assert_same_choice(gv, ref)
    assert ground_viewpoint(fp, (c[0], c[1]), robot, **kw) == gv  # its own index: same


def test_posts_on_the_standoff_ring_push_the_viewpoint_one_ring_out() -> None:
    fp = square(20.0, 20.0)
    ring = fp.buffer(2.0, quad_segs=8).exterior
    at = np.linspace(0, 1, 24, endpoint=False)
    spots = shapely.line_interpolate_point(ring, at, normalized=True)
    posts = Obstacles(
        items=tuple(
            Obstacle(obstacle_id=f"p{k}", polygon=p.buffer(0.1, quad_segs=2))
            for k, p in enumerate(spots)
        )
    )
    site = Site(fence=walled_yard().fence, obstacles=posts)
    robot = quadruped()
    ground = TravelModel(site).planner(robot)
    kw = {"ground": ground, "obstacles": posts, "start_en": (5.0, 5.0)}
    gv = ground_viewpoint(fp, (20.0, 20.0), robot, **kw)
    assert gv.standoff_m == 3.0 and 0 < gv.line_of_sight <= 1
    assert_same_choice(gv, reference_ground_viewpoint(fp, (20.0, 20.0), robot, **kw))


@pytest.mark.slow
def test_on_the_construction_site_ground_viewpoints_follow_the_rule_spelt_out() -> None:

    spec = load_mission(Path(__file__).resolve().parents[2] / "missions" / "construction-site")
    site = Site(fence=spec.geofence, obstacles=spec.obstacles)
    g = spec.ground[0]
    robot = quadruped(
        position_en=g.start_en, standoff_m=g.standoff_m, body_radius_m=g.body_radius_m
    )
    travel = TravelModel(site)
    ground = travel.planner(robot)
    start = travel.start_point(robot, robot.position_en)
    brute = BruteForcePaths(ground)
    sight = SightIndex(site.obstacles)
    from coglance.sim.layout import seeded_world

    occ = [
        o
        for o in seeded_world(spec).occlusions
        if spec.geofence.contains(o.footprint.centroid.coords[0])
    ]
    for o in occ[::12]:
        c = o.footprint.centroid
        kw = {"ground": ground, "obstacles": site.obstacles, "start_en": start}
        gv = ground_viewpoint(o.footprint, (c.x, c.y), robot, sight=sight, **kw)
        ref = reference_ground_viewpoint(o.footprint, (c.x, c.y), robot, brute=brute, **kw)
        assert_same_choice(gv, ref)
