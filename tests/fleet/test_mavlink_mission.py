"""Aerial routes become MAVLink sweep missions; validation and comparison rules."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coglance.errors import GeofenceViolation, PlanningError
from coglance.fleet.geo import bearing_deg
from coglance.fleet.mavlink_mission import (
    AerialMission,
    EndAction,
    ItemRole,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionItemError,
    MissionItemOutsideFence,
    MissionLimits,
    MissionRule,
    MissionType,
    SweepOptions,
    build_aerial_mission,
    compare_items,
    fence_items,
    renumbered,
    validate_mission,
    viewpoint_key,
)
from tests.fleet.sweep_routes import FRAME, fence, sweep_route, sweep_stop


def test_a_two_occlusion_route_becomes_takeoff_roi_sweeps_roi_none_rtl() -> None:
    m = build_aerial_mission(sweep_route(), FRAME, takeoff_from_en=(0.0, 0.0))
    cmds = [it.command for it in m.items]
    # the ROI before every viewpoint: each is a place to resume at with the camera on target
    sweep = [*[MavCmd.DO_SET_ROI_LOCATION, MavCmd.NAV_WAYPOINT] * 8, MavCmd.DO_SET_ROI_NONE]
    assert cmds == [MavCmd.NAV_TAKEOFF, *sweep, *sweep, MavCmd.NAV_RETURN_TO_LAUNCH]
    assert MavCmd.CONDITION_YAW not in cmds
    assert [it.seq for it in m.items] == list(range(len(m)))
    assert [it.current for it in m.items] == [True] + [False] * (len(m) - 1)
    # Positions are MISSION_ITEM_INT: relative-altitude INT frame, integer lat/lon × 1e7.
    for it in m.items:
        if it.command in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_TAKEOFF, MavCmd.DO_SET_ROI_LOCATION):
            assert it.frame == MavFrame.GLOBAL_RELATIVE_ALT_INT and isinstance(it.x, int)
    assert m.items[17].frame == MavFrame.MISSION  # ROI_NONE and RTL carry no position


def test_sweep_waypoints_face_the_occlusion_and_remember_their_viewpoint() -> None:
    route = sweep_route()
    m = build_aerial_mission(route, FRAME, options=SweepOptions(acceptance_radius_m=1.5))
    stop = route.stops[1]
    roi = m.items[m.index_of("occ-2")]
    assert roi.command == MavCmd.DO_SET_ROI_LOCATION and roi.role is ItemRole.ROI
    te, tn = FRAME.to_en(roi.lat_deg, roi.lon_deg)
    assert math.hypot(te - stop.target_e_m, tn - stop.target_n_m) < 0.02
    for k, vp in enumerate(stop.viewpoints):
        it = m.items[m.index_of("occ-2", k)]
        assert (it.task_id, it.viewpoint_index, it.role) == ("occ-2", k, ItemRole.SWEEP)
        e, n = FRAME.to_en(it.lat_deg, it.lon_deg)
        assert math.hypot(e - vp.e_m, n - vp.n_m) < 0.02
        assert it.param4 == pytest.approx(bearing_deg(vp.en, stop.target_en))
        assert (it.param1, it.param2, it.z) == (vp.hold_s, 1.5, vp.alt_m)
    assert m.served_by(m.index_of("occ-2", 3)) == ("occ-2", 3)


@pytest.mark.parametrize(
    ("end", "last"),
    [
        (EndAction.RETURN_TO_LAUNCH, MavCmd.NAV_RETURN_TO_LAUNCH),
        (EndAction.LOITER, MavCmd.NAV_LOITER_UNLIM),
        (EndAction.LAND, MavCmd.NAV_LAND),
        (EndAction.NONE, MavCmd.DO_SET_ROI_NONE),
    ],
)
def test_the_mission_ends_as_the_mission_file_says(end: EndAction, last: int) -> None:
    m = build_aerial_mission(sweep_route(), FRAME, options=SweepOptions(end_action=end))
    assert m.items[-1].command == last
    assert m.items[0].command == MavCmd.DO_SET_ROI_LOCATION  # already flying: no takeoff


def test_ground_routes_and_empty_routes_are_refused() -> None:
    ground = replace(sweep_route(), kind="ground")
    with pytest.raises(PlanningError, match="not aerial"):
        build_aerial_mission(ground, FRAME)
    empty = replace(sweep_route(), stops=())
    with pytest.raises(PlanningError, match="nothing to fly"):
        build_aerial_mission(empty, FRAME, options=SweepOptions(end_action=EndAction.NONE))


def test_the_mission_validates_inside_the_construction_site_fence() -> None:
    m = build_aerial_mission(sweep_route(), FRAME, takeoff_from_en=(0.0, 0.0))
    validate_mission(m, fence=fence(), frame=FRAME)


def test_a_viewpoint_outside_the_fence_is_named_with_its_task_and_rule() -> None:
    route = sweep_route(sweep_stop("near-edge", 55.0, 0.0))  # the fence ends at E ≈ 60
    m = build_aerial_mission(route, FRAME)
    with pytest.raises(MissionItemOutsideFence) as err:
        validate_mission(m, fence=fence(), frame=FRAME)
    e = err.value
    assert isinstance(e, GeofenceViolation) and isinstance(e, MissionItemError)
    assert e.rule is MissionRule.INSIDE_FENCE and e.task_id == "near-edge"
    assert m.items[e.item_index].viewpoint_index is not None
    assert f"item {e.item_index}" in str(e) and "near-edge" in str(e) and "outside" in str(e)


def test_a_leg_through_the_crane_exclusion_is_refused() -> None:
    f = fence()
    crane = f.exclusion_polygons[0].centroid
    a = sweep_stop("west", crane.x - 16.0, crane.y, radius_m=2.0)
    b = sweep_stop("east", crane.x + 14.0, crane.y - 1.0, radius_m=2.0)
    m = build_aerial_mission(sweep_route(a, b), FRAME)
    with pytest.raises(MissionItemOutsideFence) as err:
        validate_mission(m, fence=f, frame=FRAME)
    assert err.value.rule in (MissionRule.LEG_INSIDE_FENCE, MissionRule.INSIDE_FENCE)
    assert err.value.task_id == "east"


def test_a_planned_detour_is_flown_as_waypoints_and_clears_the_exclusion() -> None:
    f = fence()
    crane = f.exclusion_polygons[0]
    c = crane.centroid
    a = sweep_stop("west", c.x - 16.0, c.y, radius_m=2.0)
    b = sweep_stop("east", c.x + 14.0, c.y - 1.0, radius_m=2.0)
    # The planner's way round the crane: two corners south of it.
    south = crane.bounds[1] - 3.0
    detour = ((c.x - 12.0, south), (c.x + 10.0, south))
    m = build_aerial_mission(sweep_route(a, replace(b, approach_en=detour)), FRAME)
    corners = [it for it in m.items if it.role is ItemRole.WAYPOINT]
    assert [it.task_id for it in corners] == ["east", "east"]
    assert all(it.command == MavCmd.NAV_WAYPOINT and it.z == 10.0 for it in corners)
    # the detour starts the stop: a re-plan continuing with "east" flies it first
    assert m.index_of("east") == corners[0].seq
    assert m.items[corners[-1].seq + 1].command == MavCmd.DO_SET_ROI_LOCATION
    validate_mission(m, fence=f, frame=FRAME)  # every leg now stays outside the crane


def test_altitude_item_count_takeoff_and_command_rules() -> None:
    f = fence()
    high = build_aerial_mission(sweep_route(sweep_stop("hi", 0.0, 0.0, alt_m=50.0)), FRAME)
    with pytest.raises(MissionItemError) as err:
        validate_mission(high, fence=replace_ceiling(f, 40.0), frame=FRAME)
    assert err.value.rule is MissionRule.ALTITUDE and "40" in str(err.value)

    m = build_aerial_mission(sweep_route(), FRAME)
    with pytest.raises(MissionItemError) as err:
        validate_mission(m, fence=f, frame=FRAME, limits=MissionLimits(max_items=10))
    assert err.value.rule is MissionRule.ITEM_COUNT and err.value.item_index is None

    low = build_aerial_mission(
        sweep_route(), FRAME, options=SweepOptions(takeoff_alt_m=2.0), takeoff_from_en=(0, 0)
    )
    with pytest.raises(MissionItemError) as err:
        validate_mission(low, fence=f, frame=FRAME)
    assert err.value.rule is MissionRule.TAKEOFF_ALTITUDE and err.value.item_index == 0

    yaw = replace(m.items[3], command=int(MavCmd.CONDITION_YAW), frame=int(MavFrame.MISSION))
    bad = AerialMission(items=renumbered([*m.items[:3], yaw, *m.items[4:]]))
    with pytest.raises(MissionItemError, match="CONDITION_YAW") as err:
        validate_mission(bad, fence=f, frame=FRAME)
    assert err.value.rule is MissionRule.COMMAND and err.value.item_index == 3

    terrain = replace(m.items[2], frame=int(MavFrame.GLOBAL_TERRAIN_ALT_INT))
    bad = AerialMission(items=renumbered([*m.items[:2], terrain, *m.items[3:]]))
    with pytest.raises(MissionItemError) as err:
        validate_mission(bad, fence=f, frame=FRAME)
    assert err.value.rule is MissionRule.FRAME and err.value.item_index == 2


def replace_ceiling(f, max_alt_m: float):  # type: ignore[no-untyped-def]
    return replace(f, max_alt_m=max_alt_m)


def test_items_validate_their_fields_and_missions_their_numbering() -> None:
    ok = MissionItem(seq=0, frame=6, command=16, param4=math.nan)
    assert ok.param4 is None and math.isnan(ok.wire_params[3])  # NaN on the wire = None here
    with pytest.raises(PlanningError, match="int32"):
        MissionItem(seq=0, frame=6, command=16, x=2**31)
    with pytest.raises(PlanningError, match="finite"):
        MissionItem(seq=0, frame=6, command=16, param1=math.inf)
    with pytest.raises(PlanningError, match="seq"):
        AerialMission(items=(MissionItem(seq=1, frame=6, command=16, current=True),))
    with pytest.raises(PlanningError, match="current"):
        AerialMission(items=(MissionItem(seq=0, frame=6, command=16),))
    fence_item = MissionItem(seq=0, frame=5, command=5001, current=True, mission_type=1)
    with pytest.raises(PlanningError, match="mission_type"):
        AerialMission(items=(fence_item,))


def test_fence_items_follow_px4s_encoding() -> None:
    items = fence_items(fence(), FRAME)
    assert {it.mission_type for it in items} == {MissionType.FENCE}
    inc = [it for it in items if it.command == MavCmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION]
    exc = [it for it in items if it.command == MavCmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION]
    assert len(inc) == 5 and {it.param1 for it in inc} == {5.0}
    assert len(exc) == 4 and {it.param1 for it in exc} == {4.0}
    assert {it.frame for it in items} == {MavFrame.GLOBAL_INT}
    assert sum(it.current for it in items) == 1


def _downloaded_like_px4(it: MissionItem) -> MissionItem:
    """What PX4 sends back (see PX4_STORED_PARAMS): unstored params 0, yaw wrapped."""
    if it.command == MavCmd.NAV_WAYPOINT:
        yaw = None if it.param4 is None else it.param4 % 360.0
        return replace(it, param3=0.0, param4=yaw, current=False)
    if it.command == MavCmd.NAV_TAKEOFF:
        return replace(it, param1=0.0, param2=0.0, param3=0.0)
    if it.command == MavCmd.DO_SET_ROI_LOCATION:
        return replace(it, param1=0.0, param2=0.0, param3=0.0, param4=0.0)
    return it


def test_compare_accepts_what_px4_returns_and_names_real_differences() -> None:
    m = build_aerial_mission(sweep_route(), FRAME, takeoff_from_en=(0, 0))
    sent = [replace(m.items[2], param4=-90.0, param3=2.5), *m.items[3:]]
    sent = list(renumbered([*m.items[:2], *sent]))
    back = [_downloaded_like_px4(it) for it in sent]
    assert compare_items(sent, back) == []
    moved = list(back)
    moved[5] = replace(moved[5], x=moved[5].x + 10)
    diffs = compare_items(sent, moved)
    assert len(diffs) == 1 and diffs[0].startswith("item 5") and "x " in diffs[0]
    hold = list(back)
    hold[4] = replace(hold[4], param1=0.0)  # PX4 stores the hold time: 0 is a difference
    assert "param1" in compare_items(sent, hold)[0]
    assert "items sent" in compare_items(sent, back[:-1])[0]


@settings(max_examples=60, deadline=None)
@given(
    lat=st.floats(-60, 60),
    lon=st.floats(-179, 179),
    yaw=st.one_of(st.none(), st.floats(-720, 720)),
    hold=st.floats(0, 30),
    alt=st.floats(2, 120),
)
def test_compare_is_exact_on_positions_and_tolerant_only_where_px4_is(
    lat: float, lon: float, yaw: float | None, hold: float, alt: float
) -> None:
    it = MissionItem(
        seq=0, frame=6, command=16, current=True, param1=hold, param2=1.0, param4=yaw,
        x=round(lat * 1e7), y=round(lon * 1e7), z=alt,
    )  # fmt: skip
    assert compare_items([it], [_downloaded_like_px4(it)]) == []
    assert compare_items([it], [replace(it, y=it.y + 1)]) != []
    assert compare_items([it], [replace(it, z=alt + 0.5)]) != []


def test_a_vehicle_sent_to_a_do_item_reports_the_position_item_after_it() -> None:
    m = build_aerial_mission(sweep_route(), FRAME, options=SweepOptions(end_action=EndAction.NONE))
    roi = m.index_of("occ-2")  # occ-2's first ROI
    assert m[roi].command == MavCmd.DO_SET_ROI_LOCATION
    assert m.first_flown(roi) == roi + 1 == m.index_of("occ-2", 0)
    assert m.first_flown(m.index_of("occ-2", 3)) == m.index_of("occ-2", 3)
    # the mission's last item, a DO item with nothing after it, is reported itself
    assert m[len(m) - 1].command == MavCmd.DO_SET_ROI_NONE
    assert m.first_flown(len(m) - 1) == len(m) - 1


def test_a_viewpoint_has_the_same_key_in_every_revision_whatever_its_order() -> None:
    route = sweep_route()
    m = build_aerial_mission(route, FRAME)
    stop = route.stops[0]
    turned = replace(stop, viewpoints=stop.viewpoints[3:] + stop.viewpoints[:3])
    m2 = build_aerial_mission(replace(route, stops=(turned, route.stops[1])), FRAME)
    k = viewpoint_key(m[m.index_of("occ-1", 3)])
    assert k is not None and k[0] == "occ-1"
    assert m2.sweep_index(k) == m2.index_of("occ-1", 0)  # first in the turned sweep
    assert viewpoint_key(m[m.index_of("occ-1")]) is None  # the ROI is no viewpoint
    assert m2.sweep_index(("occ-9", 0, 0)) is None
