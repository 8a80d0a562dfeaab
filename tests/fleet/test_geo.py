"""LocalFrame, Geofence and Obstacles: the geometry every planner relies on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod
from shapely.geometry import Polygon, box

from coglance.errors import GeofenceViolation
from coglance.fleet.geo import Circle, Geofence, LocalFrame, Obstacle, Obstacles, bearing_deg

GEOD = Geod(ellps="WGS84")
ZURICH = LocalFrame(origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_m=488.0)


# -- LocalFrame ------------------------------------------------------------------------


def test_origin_maps_to_zero() -> None:
    e, n, u = ZURICH.to_enu(47.397742, 8.545594, 488.0)
    assert abs(e) < 1e-6 and abs(n) < 1e-6 and abs(u) < 1e-6


def test_axes_point_east_and_north() -> None:
    e, n, _ = ZURICH.to_enu(47.397742 + 0.001, 8.545594)
    assert abs(e) < 0.01 and 110.0 < n < 112.0  # ~111 m per millidegree of latitude
    e, n, _ = ZURICH.to_enu(47.397742, 8.545594 + 0.001)
    assert 74.0 < e < 76.0 and abs(n) < 0.01  # scaled by cos(47.4°)


@settings(max_examples=200, deadline=None)
@given(
    lat0=st.floats(-80, 80),
    lon0=st.floats(-179, 179),
    e=st.floats(-10_000, 10_000),
    n=st.floats(-10_000, 10_000),
    u=st.floats(-100, 500),
)
def test_round_trip_under_a_millimetre_within_10_km(lat0, lon0, e, n, u) -> None:
    frame = LocalFrame(origin_lat_deg=lat0, origin_lon_deg=lon0, origin_alt_m=100.0)
    lat, lon, alt = frame.to_wgs84(e, n, u)
    e2, n2, u2 = frame.to_enu(lat, lon, alt)
    assert math.dist((e, n, u), (e2, n2, u2)) < 1e-3


@settings(max_examples=200, deadline=None)
@given(
    lat0=st.floats(-75, 75),
    lon0=st.floats(-179, 179),
    dist=st.floats(10, 5_000),
    az=st.floats(0, 360),
)
def test_ground_distances_agree_with_the_geodesic_within_0_1_percent(lat0, lon0, dist, az) -> None:
    frame = LocalFrame(origin_lat_deg=lat0, origin_lon_deg=lon0)
    lon1, lat1, _ = GEOD.fwd(lon0, lat0, az, dist)
    e, n, _ = frame.to_enu(lat1, lon1)
    assert abs(math.hypot(e, n) - dist) / dist < 1e-3
    # and the direction is the geodesic azimuth
    assert abs(((bearing_deg((0, 0), (e, n)) - az + 180) % 360) - 180) < 0.1


def test_vectorised_conversion_matches_scalar() -> None:
    lats = np.array([47.3977, 47.3990, 47.3960])
    lons = np.array([8.5450, 8.5470, 8.5440])
    e, n, u = ZURICH.to_enu(lats, lons)
    assert e.shape == (3,)
    for i in range(3):
        es, ns, us = ZURICH.to_enu(float(lats[i]), float(lons[i]))
        assert (es, ns, us) == pytest.approx((e[i], n[i], u[i]), abs=1e-9)
    lat2, lon2, _ = ZURICH.to_wgs84(e, n, 0.0)
    assert np.allclose(lat2, lats, atol=1e-10) and np.allclose(lon2, lons, atol=1e-10)


def test_frame_survives_pickling() -> None:
    import pickle

    clone = pickle.loads(pickle.dumps(ZURICH))
    assert clone == ZURICH
    assert clone.to_en(47.3980, 8.5460) == pytest.approx(ZURICH.to_en(47.3980, 8.5460))


def test_frame_rejects_impossible_origin() -> None:
    with pytest.raises(ValueError, match="origin_lat_deg"):
        LocalFrame(origin_lat_deg=91.0, origin_lon_deg=0.0)


def test_bearing_convention() -> None:
    assert bearing_deg((0, 0), (0, 10)) == pytest.approx(0.0)
    assert bearing_deg((0, 0), (10, 0)) == pytest.approx(90.0)
    assert bearing_deg((0, 0), (0, -10)) == pytest.approx(180.0)
    assert bearing_deg((0, 0), (-10, 0)) == pytest.approx(270.0)


# -- Geofence --------------------------------------------------------------------------


def site_fence(**kw) -> Geofence:
    return Geofence(
        inclusion_polygons=(box(0, 0, 100, 60),),
        exclusion_polygons=(box(40, 20, 60, 40),),
        exclusion_circles=(Circle(center_e_m=85, center_n_m=45, radius_m=5),),
        **kw,
    )


def test_contains_respects_inclusion_exclusion_and_altitude() -> None:
    fence = site_fence(max_alt_m=30.0)
    assert fence.contains((10, 10))
    assert not fence.contains((-1, 10))  # outside inclusion
    assert not fence.contains((50, 30))  # inside exclusion polygon
    assert not fence.contains((85, 46))  # inside exclusion circle
    assert fence.contains((85, 51))  # just outside the circle
    assert fence.contains((10, 10), alt_m=29.0)
    assert not fence.contains((10, 10), alt_m=31.0)
    assert fence.contains((0, 30))  # on the boundary counts as inside


def test_every_inclusion_shape_must_hold_as_px4_does() -> None:
    # Two overlapping inclusion shapes: only their intersection is allowed.
    fence = Geofence(
        inclusion_polygons=(box(0, 0, 50, 50),),
        inclusion_circles=(Circle(center_e_m=50, center_n_m=25, radius_m=20),),
    )
    assert fence.contains((40, 25))
    assert not fence.contains((5, 5))  # in the box only
    assert not fence.contains((65, 25))  # in the circle only


def test_segments() -> None:
    fence = site_fence()
    assert fence.contains_segment((5, 5), (95, 5))
    assert not fence.contains_segment((30, 30), (70, 30))  # crosses the exclusion box
    assert not fence.contains_segment((10, 10), (110, 10))  # leaves the fence
    assert fence.contains_segment((5, 5, 10.0), (20, 5, 12.0))
    assert not site_fence(max_alt_m=10).contains_segment((5, 5, 5.0), (20, 5, 12.0))


def test_signed_distance_to_boundary() -> None:
    fence = site_fence()
    assert fence.distance_to_boundary((10, 30)) == pytest.approx(10.0)
    assert fence.distance_to_boundary((-5, 30)) == pytest.approx(-5.0)
    assert fence.distance_to_boundary((50, 30)) == pytest.approx(-10.0)  # centre of exclusion


def test_shrunk_moves_every_boundary_inward() -> None:
    fence = site_fence(max_alt_m=30)
    tight = fence.shrunk(3.0, alt_margin_m=2.0)
    assert fence.contains((2, 30)) and not tight.contains((2, 30))
    assert fence.contains((38, 30)) and not tight.contains((38, 30))  # exclusion grew
    assert tight.contains((10, 10))
    assert tight.max_alt_m == 28
    assert tight.area_m2 < fence.area_m2


def test_shrinking_away_the_fence_is_an_error() -> None:
    with pytest.raises(GeofenceViolation, match="vanishes"):
        Geofence(inclusion_polygons=(box(0, 0, 4, 4),)).shrunk(3.0)


def test_require_names_what_is_outside() -> None:
    with pytest.raises(GeofenceViolation, match=r"waypoint 3 .* 5\.0 m outside"):
        site_fence().require((-5, 30), what="waypoint 3")
    with pytest.raises(GeofenceViolation, match="altitude"):
        site_fence(max_alt_m=20).require((10, 10), 25.0, what="sweep point")


coords = st.floats(-20, 120, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(pts=st.lists(st.tuples(coords, coords), min_size=1, max_size=30))
def test_vectorised_checks_agree_with_single_point_checks(pts) -> None:
    fence = site_fence()
    arr = np.array(pts)
    mask = fence.contains_points(arr)
    dist = fence.distances_to_boundary(arr)
    for (e, n), inside, d in zip(pts, mask, dist, strict=True):
        assert inside == fence.contains((e, n))
        assert d == pytest.approx(fence.distance_to_boundary((e, n)), abs=1e-6)
        # sign of the distance agrees with containment (away from the boundary)
        if abs(d) > 0.01:
            assert (d > 0) == inside


@settings(max_examples=100, deadline=None)
@given(a=st.tuples(coords, coords), b=st.tuples(coords, coords))
def test_a_contained_segment_has_contained_points(a, b) -> None:
    fence = site_fence()
    if fence.contains_segment(a, b):
        ts = np.linspace(0, 1, 25)
        pts = np.outer(1 - ts, a) + np.outer(ts, b)
        # interpolation may land 1e-14 m past a boundary the segment runs along
        assert (fence.distances_to_boundary(pts) >= -1e-9).all()


@settings(max_examples=60, deadline=None)
@given(m=st.floats(0.1, 10), p=st.tuples(coords, coords))
def test_shrunk_fence_is_inside_the_original(m, p) -> None:
    fence = site_fence()
    tight = fence.shrunk(m)
    if tight.contains(p):
        assert fence.contains(p)
        assert fence.distance_to_boundary(p) >= m - 1e-6


def test_fence_needs_an_inclusion_shape() -> None:
    with pytest.raises(ValueError, match="inclusion"):
        Geofence(exclusion_polygons=(box(0, 0, 1, 1),))


# -- Obstacles -------------------------------------------------------------------------


def test_obstacles_buffering_and_blocking() -> None:
    obs = Obstacles(
        items=(
            Obstacle(obstacle_id="container", polygon=box(10, 10, 16, 12.5), height_m=2.6),
            Obstacle(obstacle_id="wall", polygon=box(30, 0, 30.3, 20), kind="wall"),
        )
    )
    assert len(obs) == 2
    assert obs.blocked_points([[12, 11], [20, 20]]).tolist() == [True, False]
    grown = obs.buffered(0.5)
    assert grown.blocked_points([[9.6, 11]]).tolist() == [True]
    assert obs.blocked_points([[9.6, 11]]).tolist() == [False]
    assert obs.segment_blocked((0, 11), (20, 11))
    assert not obs.segment_blocked((0, 5), (20, 5))
    assert grown.items[0].height_m == 2.6


def test_obstacle_ids_are_unique() -> None:
    p = Polygon([(0, 0), (1, 0), (1, 1)])
    with pytest.raises(ValueError, match="duplicate"):
        Obstacles(
            items=(Obstacle(obstacle_id="a", polygon=p), Obstacle(obstacle_id="a", polygon=p))
        )
