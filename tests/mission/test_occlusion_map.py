"""Fusing occlusion observations across frames."""

from __future__ import annotations

from shapely.geometry import box

from coglance.fleet.geo import Geofence
from coglance.labels import PlatformLabel
from coglance.mission.decisions import ArgmaxCertifier
from coglance.mission.occlusion_map import OcclusionMap, OcclusionObservation

FENCE = Geofence(inclusion_polygons=(box(-50, -50, 50, 50),))
CERT = ArgmaxCertifier(("ground", "either", "both"))


def obs(fp, cam=(0.0, -20.0), probs=(0.1, 0.8, 0.1), frame="f1") -> OcclusionObservation:
    return OcclusionObservation(
        footprint=fp,
        probs=probs,
        decision=CERT.decide(probs),
        camera_en=cam,
        frame_id=frame,
        robot_id="uav",
        time_s=0.0,
    )


def test_views_of_one_occlusion_fuse_and_the_nearest_view_decides() -> None:
    m = OcclusionMap(FENCE)
    new, _ = m.add([obs(box(0, 0, 4, 3), cam=(0, -30), probs=(0.1, 0.8, 0.1), frame="f1")])
    assert new == ["o1"]
    # a closer view, shifted and stretched as oblique views are, with another label
    new, upd = m.add([obs(box(0.5, 0.4, 4.8, 4.5), cam=(2, -8), probs=(0.7, 0.2, 0.1), frame="f2")])
    assert new == [] and upd == ["o1"]
    t = m.tracks["o1"]
    assert t.frames == 2 and t.label is PlatformLabel.GROUND  # the nearer view decides
    assert t.decisive.frame_id == "f2"


def test_distinct_occlusions_stay_apart() -> None:
    m = OcclusionMap(FENCE)
    new, _ = m.add([obs(box(0, 0, 3, 3)), obs(box(12, 0, 15, 3))])
    assert new == ["o1", "o2"]


def test_locked_tracks_keep_what_the_robots_act_on() -> None:
    m = OcclusionMap(FENCE)
    m.add([obs(box(0, 0, 4, 3), cam=(0, -30), probs=(0.1, 0.8, 0.1))])
    m.lock(["o1"])
    m.add([obs(box(0, 0, 4, 3), cam=(0, -5), probs=(0.9, 0.05, 0.05), frame="f2")])
    assert m.tracks["o1"].label is PlatformLabel.EITHER
    assert len(m.tracks["o1"].observations) == 2


def test_new_tracks_while_executing_need_confirmation_and_clearance() -> None:
    m = OcclusionMap(FENCE)
    m.add([obs(box(0, 0, 4, 3))])
    m.lock(["o1"])
    # right next to a locked track: another view of it, not a new occlusion
    new, _ = m.add([obs(box(4.5, 0, 8, 3), frame="f2")], executing=True)
    assert new == [] and len(m.tracks) == 1
    new, _ = m.add([obs(box(20, 20, 24, 23), cam=(20, 5), frame="f3")], executing=True)
    assert new == ["o2"]
    assert m.ready(require_confirmation=True) == []  # one frame is not enough
    m.add([obs(box(20.3, 20.2, 24.5, 23.1), cam=(20, 5), frame="f4")], executing=True)
    assert [t.occlusion_id for t in m.ready(require_confirmation=True)] == ["o2"]


def test_unusable_footprints_are_recorded_not_tracked() -> None:
    m = OcclusionMap(FENCE)
    new, _ = m.add(
        [
            obs(box(0, 0, 0.5, 0.5)),  # a speck
            obs(box(60, 0, 64, 3), cam=(55, -10)),  # outside the fence
            obs(box(0, 0, 4, 3), cam=(0, -200)),  # seen from too far
        ]
    )
    assert new == [] and len(m.rejected) == 3
    assert any("outside the geofence" in why for _, why in m.rejected)
