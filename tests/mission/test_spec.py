"""Mission files: every example loads; every class of bad input names what is wrong."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from coglance.errors import MissionFileError
from coglance.mission.spec import (
    AerialRobotSpec,
    GroundRobotSpec,
    RobotKind,
    Scenario,
    load_mission,
)
from tests.conftest import example_missions


@pytest.mark.parametrize("mission_dir", example_missions(), ids=lambda p: p.name)
def test_every_example_mission_loads(mission_dir: Path) -> None:
    spec = load_mission(mission_dir)
    assert spec.name == mission_dir.name
    assert spec.geofence.area_m2 > 1000
    assert len(spec.aerial) == 1 and len(spec.ground) == 1
    for r in spec.robots:
        assert spec.geofence.contains(r.start_en)
    assert spec.uq.allocation.alpha == 0.15 and spec.uq.detection.alpha == 0.20
    assert spec.uq.allocation.delta == 0.1
    assert len(spec.obstacles) >= 1


def test_there_are_both_paper_scenarios_and_both_fence_formats() -> None:
    specs = [load_mission(d) for d in example_missions()]
    assert {s.world.scenario for s in specs} >= {Scenario.CONSTRUCTION, Scenario.BRUSH}
    assert {s.geofence_path.suffix for s in specs} >= {".plan", ".geojson"}


def test_fields_and_defaults(mission_copy) -> None:
    spec = load_mission(mission_copy("brush-area"))
    uav = spec.robot("uav")
    assert isinstance(uav, AerialRobotSpec) and uav.kind is RobotKind.AERIAL
    assert uav.sweep_points == 8 and uav.camera_pitch_deg == -45.0
    spot = spec.robot("spot")
    assert isinstance(spot, GroundRobotSpec)
    assert spot.camera_height_m == 0.5  # default
    assert spec.uq.allocation.epsilon == spec.uq.allocation.alpha  # epsilon defaults to alpha
    assert spec.geofence.max_alt_m == 30.0
    assert spec.models.occlusion is None  # shipped model


def edit(mission_dir: Path, old: str, new: str) -> None:
    p = mission_dir / "mission.toml"
    text = p.read_text()
    assert old in text, f"fixture text {old!r} not in mission.toml"
    p.write_text(text.replace(old, new, 1))


def error_of(mission_dir: Path) -> str:
    with pytest.raises(MissionFileError) as e:
        load_mission(mission_dir)
    return str(e.value)


def test_toml_syntax_error_has_line_number(mission_copy) -> None:
    d = mission_copy()
    edit(d, 'name = "construction-site"', 'name = "construction-site')
    msg = error_of(d)
    assert "mission.toml" in msg and "TOML syntax error" in msg
    assert re.search(r"line \d+", msg)


def test_unknown_robot_kind(mission_copy) -> None:
    d = mission_copy()
    edit(d, 'kind = "ground"', 'kind = "boat"')
    msg = error_of(d)
    assert "robots[1].kind" in msg and "'boat'" in msg and "'aerial', 'ground'" in msg


def test_robot_start_outside_fence(mission_copy) -> None:
    d = mission_copy()
    edit(d, "lat_deg = 47.3974902", "lat_deg = 47.3960000")
    msg = error_of(d)
    assert "robots[1].start" in msg and "'spot'" in msg
    assert re.search(r"\d+\.\d m outside the geofence", msg)


def test_missing_referenced_file(mission_copy) -> None:
    d = mission_copy()
    (d / "obstacles.geojson").unlink()
    msg = error_of(d)
    assert "site.obstacles" in msg and "'obstacles.geojson' does not exist" in msg


def test_latitude_out_of_range(mission_copy) -> None:
    d = mission_copy()
    edit(d, "origin_lat_deg = 47.397742", "origin_lat_deg = 147.397742")
    msg = error_of(d)
    assert "site.origin_lat_deg" in msg and "[-90, 90]" in msg


def test_unknown_key_is_a_typo_not_a_default(mission_copy) -> None:
    d = mission_copy()
    edit(d, "survey_alt_m = 10.0", "survey_altitude_m = 10.0")
    msg = error_of(d)
    assert "robots[0]" in msg and "'survey_altitude_m'" in msg and "survey_alt_m" in msg


def test_wrong_type(mission_copy) -> None:
    d = mission_copy()
    edit(d, "cruise_speed_m_s = 5.0", 'cruise_speed_m_s = "fast"')
    msg = error_of(d)
    assert "robots[0].cruise_speed_m_s" in msg and "expected a finite number" in msg


def test_uq_level_out_of_range(mission_copy) -> None:
    d = mission_copy()
    edit(d, "alpha = 0.15", "alpha = 1.5")
    assert "uq.allocation.alpha" in error_of(d)


def test_duplicate_robot_id(mission_copy) -> None:
    d = mission_copy()
    edit(d, 'id = "spot"', 'id = "uav"')
    msg = error_of(d)
    assert "robots[1].id" in msg and "duplicate robot id 'uav'" in msg


def test_bad_link_url(mission_copy) -> None:
    d = mission_copy()
    edit(
        d,
        'link = "sim"                  # or "http',
        'link = "udp://:14540"                  # or "http',
    )
    msg = error_of(d)
    assert "robots[1].link" in msg and "http://" in msg


def test_survey_above_fence_ceiling(mission_copy) -> None:
    d = mission_copy()
    edit(d, "survey_alt_m = 10.0", "survey_alt_m = 60.0")
    msg = error_of(d)
    assert "robots[0].survey_alt_m" in msg and "ceiling" in msg


def test_missing_mission_file(tmp_path) -> None:
    msg = error_of(tmp_path)
    assert "no mission.toml" in msg


def test_broken_fence_file_is_reported_with_its_own_path(mission_copy) -> None:
    d = mission_copy()
    (d / "geofence.plan").write_text('{"fileType": "Plan"}')
    msg = error_of(d)
    assert "geofence.plan" in msg and "geoFence" in msg
