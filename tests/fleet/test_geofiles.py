"""Reading and writing fences (.plan, GeoJSON) and obstacle layers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from shapely.geometry import box

from coglance.errors import MissionFileError
from coglance.fleet.geo import Circle, Geofence, LocalFrame, Obstacle, Obstacles
from coglance.fleet.geofiles import (
    geofence_to_geojson,
    load_geofence,
    load_obstacles,
    plan_document,
    save_geofence_plan,
    save_obstacles,
)

FRAME = LocalFrame(origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_m=488.0)

SQUARE = [[47.3973, 8.5450], [47.3973, 8.5462], [47.3982, 8.5462], [47.3982, 8.5450]]


def write(tmp_path: Path, name: str, doc) -> Path:
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


def plan(polygons=None, circles=None, version=2) -> dict:
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {"version": 2, "items": [], "plannedHomePosition": [47.3977, 8.5456, 488]},
        "geoFence": {
            "version": version,
            "polygons": polygons
            if polygons is not None
            else [{"version": 1, "inclusion": True, "polygon": SQUARE}],
            "circles": circles or [],
        },
        "rallyPoints": {"version": 2, "points": []},
    }


def fence_fixture() -> Geofence:
    return Geofence(
        inclusion_polygons=(box(-40, -30, 50, 40),),
        exclusion_polygons=(box(0, 0, 10, 10),),
        inclusion_circles=(Circle(center_e_m=5, center_n_m=5, radius_m=200),),
        exclusion_circles=(Circle(center_e_m=-20, center_n_m=20, radius_m=4),),
    )


def test_plan_fence_loads_in_enu(tmp_path) -> None:
    fence = load_geofence(write(tmp_path, "f.plan", plan()), FRAME)
    assert len(fence.inclusion_polygons) == 1
    # 0.0009° lat x 0.0012° lon at 47.4° N is about 100 m x 90 m
    assert 8_500 < fence.area_m2 < 9_500
    assert fence.contains(FRAME.to_en(47.3977, 8.5456))


def test_plan_round_trip_preserves_every_shape(tmp_path) -> None:
    fence = fence_fixture()
    p = tmp_path / "fence.plan"
    save_geofence_plan(fence, FRAME, p)
    doc = json.loads(p.read_text())
    # what QGroundControl needs to open it
    assert doc["fileType"] == "Plan" and doc["geoFence"]["version"] == 2
    assert (
        doc["mission"]["firmwareType"] == 12
        and doc["mission"]["plannedHomePosition"][0] == 47.397742
    )
    back = load_geofence(p, FRAME)
    assert len(back.inclusion_polygons) == 1 and len(back.exclusion_polygons) == 1
    assert len(back.inclusion_circles) == 1 and len(back.exclusion_circles) == 1
    assert back.area_m2 == pytest.approx(fence.area_m2, rel=1e-6)
    assert back.inclusion_polygons[0].hausdorff_distance(fence.inclusion_polygons[0]) < 1e-3
    assert back.exclusion_circles[0].radius_m == 4


def test_geojson_round_trip(tmp_path) -> None:
    fence = fence_fixture()
    p = write(tmp_path, "fence.geojson", geofence_to_geojson(fence, FRAME))
    back = load_geofence(p, FRAME)
    assert back.area_m2 == pytest.approx(fence.area_m2, rel=1e-6)
    doc = json.loads(p.read_text())
    ring = doc["features"][0]["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1]  # GeoJSON rings are closed
    assert 8 < ring[0][0] < 9 and 47 < ring[0][1] < 48  # [lon, lat]


def test_plan_and_geojson_agree(tmp_path) -> None:
    gj = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [[[lon, lat] for lat, lon in [*SQUARE, SQUARE[0]]]],
                },
            }
        ],
    }
    a = load_geofence(write(tmp_path, "a.plan", plan()), FRAME)
    b = load_geofence(write(tmp_path, "b.geojson", gj), FRAME)
    assert a.region.symmetric_difference(b.region).area < 1e-6


def test_obstacles_round_trip(tmp_path) -> None:
    obs = Obstacles(
        items=(
            Obstacle(obstacle_id="office", polygon=box(0, 0, 12, 8), height_m=3.0, kind="building"),
            Obstacle(obstacle_id="hedge", polygon=box(20, 0, 21, 30)),
        )
    )
    p = tmp_path / "obstacles.geojson"
    save_obstacles(obs, FRAME, p)
    back = load_obstacles(p, FRAME)
    assert [o.obstacle_id for o in back] == ["office", "hedge"]
    assert back.items[0].height_m == 3.0 and back.items[0].kind == "building"
    assert back.items[1].height_m is None
    assert back.items[0].polygon.hausdorff_distance(obs.items[0].polygon) < 1e-3


# -- one test per class of bad input, asserting what the message tells the user ---------


def test_self_intersecting_polygon(tmp_path) -> None:
    bowtie = [[47.3973, 8.5450], [47.3982, 8.5462], [47.3973, 8.5462], [47.3982, 8.5450]]
    p = write(tmp_path, "f.plan", plan([{"version": 1, "inclusion": True, "polygon": bowtie}]))
    with pytest.raises(MissionFileError) as e:
        load_geofence(p, FRAME)
    msg = str(e.value)
    assert "f.plan" in msg and "geoFence.polygons[0].polygon" in msg
    assert "not simple" in msg and "near lat 47.39" in msg and "may not cross" in msg


def test_latitude_out_of_range(tmp_path) -> None:
    bad = [[47.3973, 8.5450], [147.3973, 8.5462], [47.3982, 8.5462]]
    p = write(tmp_path, "f.plan", plan([{"version": 1, "inclusion": True, "polygon": bad}]))
    with pytest.raises(MissionFileError, match=r"polygon\[1\]: latitude 147.3973 is out of range"):
        load_geofence(p, FRAME)


def test_swapped_geojson_order_is_caught(tmp_path) -> None:
    # [lat, lon] written where GeoJSON wants [lon, lat] — in the southern hemisphere the
    # longitude would land out of the latitude range.
    gj = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [
                        [[-33.9, 151.2], [-33.9, 151.3], [-33.8, 151.3], [-33.9, 151.2]]
                    ],
                },
            }
        ],
    }
    with pytest.raises(MissionFileError, match=r"latitude 151.2 is out of range.*swapped"):
        load_geofence(write(tmp_path, "f.geojson", gj), FRAME)


def test_old_plan_fence_version(tmp_path) -> None:
    with pytest.raises(
        MissionFileError, match=r"geoFence.version: geoFence version 1 is not supported"
    ):
        load_geofence(write(tmp_path, "f.plan", plan(version=1)), FRAME)


def test_not_a_plan(tmp_path) -> None:
    doc = plan()
    doc["fileType"] = "Mission"
    with pytest.raises(MissionFileError, match=r'fileType.*"fileType": "Plan"'):
        load_geofence(write(tmp_path, "f.plan", doc), FRAME)


def test_too_few_vertices(tmp_path) -> None:
    p = write(tmp_path, "f.plan", plan([{"version": 1, "inclusion": True, "polygon": SQUARE[:2]}]))
    with pytest.raises(MissionFileError, match=r"at least 3 distinct vertices, found 2"):
        load_geofence(p, FRAME)


def test_only_exclusions(tmp_path) -> None:
    p = write(tmp_path, "f.plan", plan([{"version": 1, "inclusion": False, "polygon": SQUARE}]))
    with pytest.raises(MissionFileError, match=r"no inclusion polygon or circle"):
        load_geofence(p, FRAME)


def test_non_numeric_coordinate(tmp_path) -> None:
    bad = [[47.3973, "8.5450"], *SQUARE[1:]]
    p = write(tmp_path, "f.plan", plan([{"version": 1, "inclusion": True, "polygon": bad}]))
    with pytest.raises(
        MissionFileError, match=r"polygon\[0\]: expected a finite number, found '8.5450'"
    ):
        load_geofence(p, FRAME)


def test_bad_circle_radius(tmp_path) -> None:
    circles = [
        {"version": 1, "inclusion": False, "circle": {"center": [47.3977, 8.5456], "radius": -3}}
    ]
    with pytest.raises(MissionFileError, match=r"circles\[0\].circle.radius: radius must be > 0"):
        load_geofence(write(tmp_path, "f.plan", plan(circles=circles)), FRAME)


def test_geojson_hole_is_refused_with_advice(tmp_path) -> None:
    outer = [
        [8.5450, 47.3973],
        [8.5462, 47.3973],
        [8.5462, 47.3982],
        [8.5450, 47.3982],
        [8.5450, 47.3973],
    ]
    inner = [[8.5454, 47.3975], [8.5456, 47.3975], [8.5456, 47.3977], [8.5454, 47.3975]]
    gj = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "Polygon", "coordinates": [outer, inner]},
            }
        ],
    }
    with pytest.raises(MissionFileError, match=r"features\[0\].*hole.*inclusion=false"):
        load_geofence(write(tmp_path, "f.geojson", gj), FRAME)


def test_geojson_wrong_geometry_type(tmp_path) -> None:
    gj = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "LineString", "coordinates": []},
            }
        ],
    }
    with pytest.raises(
        MissionFileError, match=r"'LineString' is not allowed here; use Polygon or MultiPolygon"
    ):
        load_obstacles(write(tmp_path, "o.geojson", gj), FRAME)


def test_invalid_json_reports_line(tmp_path) -> None:
    p = write(tmp_path, "f.plan", '{\n  "fileType": "Plan",\n  "geoFence": {,\n}')
    with pytest.raises(MissionFileError, match=r"f.plan: invalid JSON at line 3"):
        load_geofence(p, FRAME)


def test_unknown_fence_format(tmp_path) -> None:
    with pytest.raises(MissionFileError, match=r"unknown geofence format '\.kml'"):
        load_geofence(write(tmp_path, "f.kml", "<kml/>"), FRAME)


def test_plan_document_shape() -> None:
    doc = plan_document(FRAME)
    assert set(doc) == {
        "fileType",
        "version",
        "groundStation",
        "mission",
        "geoFence",
        "rallyPoints",
    }
    assert doc["mission"]["plannedHomePosition"] == [47.397742, 8.545594, 488.0]
