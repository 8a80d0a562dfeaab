"""Planner ground routes become GPS waypoint lists and GeoJSON map layers."""

from __future__ import annotations

import json

import pytest

from coglance.errors import PlanningError
from coglance.fleet.geo import LocalFrame
from coglance.fleet.ground import (
    MAX_WAYPOINTS,
    GroundRoute,
    GroundWaypoint,
    WaypointKind,
    ground_route,
)
from coglance.fleet.routes import RobotRoute, Stop, Viewpoint

FRAME = LocalFrame(origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_m=488.0)


def two_stop_route(revision: int = 3) -> RobotRoute:
    a = Stop(
        task_id="occ-1",
        reason="occlusion:1",
        target_e_m=12.0,
        target_n_m=4.0,
        viewpoints=(Viewpoint(e_m=10.0, n_m=0.0, alt_m=0.0, yaw_deg=45.0, hold_s=2.0),),
        approach_en=((3.0, -2.0), (6.0, -3.0)),
    )
    b = Stop(
        task_id="req-7",
        reason="request:7",
        target_e_m=-5.0,
        target_n_m=20.0,
        viewpoints=(Viewpoint(e_m=-3.0, n_m=18.0, alt_m=0.0, yaw_deg=-90.0, hold_s=0.0),),
    )
    return RobotRoute(robot_id="spot", kind="ground", revision=revision, stops=(a, b))


def test_stops_become_via_then_viewpoint_waypoints_in_walking_order() -> None:
    r = ground_route(two_stop_route(), FRAME, route_id="mission-1/spot", default_hold_s=1.5)
    assert (r.route_id, r.revision, r.robot_id) == ("mission-1/spot", 3, "spot")
    kinds = [w.kind for w in r.waypoints]
    via, view = WaypointKind.VIA, WaypointKind.VIEWPOINT
    assert kinds == [via, via, view, view]
    vp1, vp2 = r.waypoints[2], r.waypoints[3]
    assert (vp1.heading_deg, vp1.hold_s, vp1.task_id) == (45.0, 2.0, "occ-1")
    # Yaw normalised by the Viewpoint; a zero hold takes the default.
    assert (vp2.heading_deg, vp2.hold_s, vp2.task_id) == (270.0, 1.5, "req-7")
    assert all(w.heading_deg is None and w.task_id is None for w in r.waypoints[:2])
    assert r.task_ids == ("occ-1", "req-7") and r.viewpoint_indices() == (2, 3)
    expected_en = [(3.0, -2.0), (6.0, -3.0), (10.0, 0.0), (-3.0, 18.0)]
    for w, en in zip(r.waypoints, expected_en, strict=True):
        assert FRAME.to_en(w.lat_deg, w.lon_deg) == pytest.approx(en, abs=1e-6)


def test_default_route_id_is_the_robot_and_revision_carries_over() -> None:
    r = ground_route(two_stop_route(revision=9), FRAME)
    assert r.route_id == "spot" and r.revision == 9
    assert r.waypoints[3].hold_s == 0.0


def test_only_non_empty_ground_routes_convert() -> None:
    aerial = RobotRoute(robot_id="uav", kind="aerial", revision=0, stops=two_stop_route().stops)
    with pytest.raises(PlanningError, match="only ground routes"):
        ground_route(aerial, FRAME)
    with pytest.raises(PlanningError, match="no stops"):
        ground_route(RobotRoute(robot_id="spot", kind="ground", revision=0, stops=()), FRAME)


def test_too_many_waypoints_are_refused_with_the_count() -> None:
    stop = Stop(
        task_id="t",
        reason="occlusion:1",
        target_e_m=0,
        target_n_m=0,
        viewpoints=(Viewpoint(e_m=0, n_m=0, alt_m=0, yaw_deg=0),),
        approach_en=tuple((float(i % 50), float(i // 50)) for i in range(MAX_WAYPOINTS)),
    )
    route = RobotRoute(robot_id="spot", kind="ground", revision=0, stops=(stop,))
    with pytest.raises(PlanningError, match=f"{MAX_WAYPOINTS + 1} waypoints"):
        ground_route(route, FRAME)


def test_geojson_has_the_path_and_one_point_per_waypoint() -> None:
    r = ground_route(two_stop_route(), FRAME)
    gj = json.loads(json.dumps(r.to_geojson()))  # plain JSON all the way down
    assert gj["type"] == "FeatureCollection"
    path, *points = gj["features"]
    assert path["geometry"]["type"] == "LineString"
    assert path["properties"] == {
        "route_id": "spot",
        "revision": 3,
        "robot_id": "spot",
        "waypoint_count": 4,
    }
    assert len(points) == 4
    for i, (f, w) in enumerate(zip(points, r.waypoints, strict=True)):
        assert f["geometry"] == {"type": "Point", "coordinates": [w.lon_deg, w.lat_deg]}
        assert f["properties"]["index"] == i
        assert f["properties"]["kind"] == w.kind.value
        assert f["properties"]["heading_deg"] == w.heading_deg
        assert f["properties"]["task_id"] == w.task_id
    assert path["geometry"]["coordinates"] == [p["geometry"]["coordinates"] for p in points]


def test_single_waypoint_geojson_is_still_a_valid_linestring() -> None:
    w = GroundWaypoint(lat_deg=1.0, lon_deg=2.0, kind=WaypointKind.VIA)
    gj = GroundRoute(route_id="r", revision=0, robot_id="spot", waypoints=(w,)).to_geojson()
    assert len(gj["features"][0]["geometry"]["coordinates"]) == 2  # GeoJSON needs >= 2


def test_wire_round_trip_and_digest_track_the_waypoints() -> None:
    r = ground_route(two_stop_route(), FRAME)
    wire = r.to_wire(start_index=2)
    assert wire["start_index"] == 2 and len(wire["waypoints"]) == 4
    back = GroundRoute.from_wire(json.loads(json.dumps(wire)))
    assert back == r and back.digest() == r.digest()
    moved = GroundRoute.from_wire(
        {**wire, "waypoints": [{**wire["waypoints"][0], "lat_deg": 47.0}, *wire["waypoints"][1:]]}
    )
    assert moved.digest() != r.digest()
    with pytest.raises(PlanningError, match="not a ground route"):
        GroundRoute.from_wire({"route_id": "r"})


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"lat_deg": 91.0}, "lat_deg"),
        ({"lon_deg": -180.5}, "lon_deg"),
        ({"lat_deg": float("nan")}, "finite"),
        ({"hold_s": -1.0}, "hold_s"),
        ({"heading_deg": None}, "heading_deg"),
        ({"task_id": None}, "task_id"),
        ({"task_id": "has space"}, "task_id"),
        ({"kind": WaypointKind.VIA}, "via waypoint"),
    ],
)
def test_waypoints_validate_themselves(kw: dict, match: str) -> None:
    base = {
        "lat_deg": 47.0,
        "lon_deg": 8.0,
        "kind": WaypointKind.VIEWPOINT,
        "heading_deg": 10.0,
        "hold_s": 1.0,
        "task_id": "t1",
    }
    with pytest.raises(PlanningError, match=match):
        GroundWaypoint(**{**base, **kw})


def test_routes_validate_themselves() -> None:
    w = GroundWaypoint(lat_deg=1.0, lon_deg=2.0, kind=WaypointKind.VIA)
    with pytest.raises(PlanningError, match="1 to"):
        GroundRoute(route_id="r", revision=0, robot_id="spot", waypoints=())
    with pytest.raises(PlanningError, match="revision"):
        GroundRoute(route_id="r", revision=-1, robot_id="spot", waypoints=(w,))
    with pytest.raises(PlanningError, match="revision"):
        GroundRoute(route_id="r", revision=True, robot_id="spot", waypoints=(w,))
    with pytest.raises(PlanningError, match="route_id"):
        GroundRoute(route_id="", revision=0, robot_id="spot", waypoints=(w,))
