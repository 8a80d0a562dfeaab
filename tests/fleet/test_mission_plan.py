"""QGroundControl .plan export and import of aerial missions."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from coglance.errors import MissionFileError
from coglance.fleet.geofiles import geofence_from_plan
from coglance.fleet.mavlink_mission import MavFrame, build_aerial_mission
from coglance.fleet.mission_plan import (
    load_mission_plan,
    mission_from_plan,
    mission_to_plan,
    save_mission_plan,
)
from tests.fleet.sweep_routes import FRAME, fence, sweep_route


def mission():  # type: ignore[no-untyped-def]
    return build_aerial_mission(sweep_route(), FRAME, takeoff_from_en=(0.0, 0.0))


def test_export_is_a_whole_qgroundcontrol_plan(tmp_path: Path) -> None:
    path = tmp_path / "uav.plan"
    save_mission_plan(path, mission(), FRAME, fence=fence())
    doc = json.loads(path.read_text())  # strict JSON: NaN is written as null
    assert doc["fileType"] == "Plan" and doc["mission"]["version"] == 2
    assert doc["mission"]["firmwareType"] == 12 and doc["mission"]["vehicleType"] == 2
    assert doc["mission"]["plannedHomePosition"] == pytest.approx([47.397742, 8.545594, 488.0])
    assert doc["geoFence"]["version"] == 2 and len(doc["geoFence"]["polygons"]) == 2
    takeoff, _roi, wp = doc["mission"]["items"][:3]
    assert takeoff["type"] == "SimpleItem" and takeoff["command"] == 22
    assert takeoff["params"][3] is None  # NaN yaw
    assert wp["frame"] == MavFrame.GLOBAL_RELATIVE_ALT  # files use the non-INT frame
    assert wp["AltitudeMode"] == 1 and wp["Altitude"] == 10.0
    assert -90 <= wp["params"][4] <= 90 and wp["params"][4] == pytest.approx(47.3977, abs=1e-3)
    assert [i["doJumpId"] for i in doc["mission"]["items"]] == list(range(1, 37))
    # The fence reads back with the project's own .plan reader.
    back = geofence_from_plan(doc, FRAME, path=path)
    assert back.area_m2 == pytest.approx(fence().area_m2, rel=1e-6)


def test_round_trip_preserves_every_item_and_its_provenance(tmp_path: Path) -> None:
    m = mission()
    path = tmp_path / "uav.plan"
    save_mission_plan(path, m, FRAME, fence=fence())
    back, f = load_mission_plan(path, FRAME)
    assert back == m  # items (every field, incl. task/viewpoint/role), robot, revision, home
    assert f is not None and len(f.exclusion_polygons) == 1


def test_a_plan_made_elsewhere_imports_without_provenance() -> None:
    doc = mission_to_plan(mission(), FRAME)
    del doc["coglance"]
    back = mission_from_plan(doc, path=Path("qgc.plan"))
    assert [it.command for it in back.items] == [it.command for it in mission().items]
    assert all(it.task_id is None for it in back.items)
    assert back.items[0].current and math.isclose(back.items[1].z, 0.0)


@pytest.mark.parametrize(
    ("edit", "field", "words"),
    [
        (lambda d: d["mission"]["items"][2].update(type="ComplexItem", complexItemType="survey"),
         "mission.items[2].type", "SimpleItem"),
        (lambda d: d["mission"]["items"][1]["params"].pop(), "mission.items[1].params", "7 params"),
        (lambda d: d["mission"]["items"][3]["params"].__setitem__(4, 123.0),
         "mission.items[3].params", "latitude"),
        (lambda d: d["mission"].update(version=1), "mission.version", "expected 2"),
        (lambda d: d["coglance"]["items"].pop(), "coglance.items", "edited after export"),
    ],
)  # fmt: skip
def test_bad_plans_name_the_field(edit, field: str, words: str) -> None:  # type: ignore[no-untyped-def]
    doc = mission_to_plan(mission(), FRAME)
    edit(doc)
    with pytest.raises(MissionFileError) as err:
        mission_from_plan(doc, path=Path("bad.plan"))
    assert err.value.field == field and words in str(err.value) and "bad.plan" in str(err.value)
