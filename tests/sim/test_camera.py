"""Camera model: intrinsics of the real sensors, pose conventions, projection round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coglance.errors import SimulationError
from coglance.sim.camera import (
    AERIAL_SENSOR,
    Camera,
    CameraPose,
    Intrinsics,
    aerial_camera,
    ground_camera,
)


def test_aerial_camera_has_the_imx477_6mm_field_of_view_at_any_size() -> None:
    k = AERIAL_SENSOR.scaled(320, 240)
    # 6.287 mm × 4.712 mm sensor behind a 6 mm lens
    assert k.hfov_deg == pytest.approx(2 * math.degrees(math.atan(6.287 / 12)), abs=0.1)
    assert k.vfov_deg == pytest.approx(2 * math.degrees(math.atan(4.712 / 12)), abs=0.1)
    assert (k.cx_px, k.cy_px) == (160.0, 120.0)
    assert AERIAL_SENSOR.scaled(640, 480).hfov_deg == pytest.approx(k.hfov_deg)


def test_default_aerial_pose_is_10_m_up_looking_45_degrees_down() -> None:
    cam = aerial_camera(0.0, 0.0)
    assert cam.pose.up_m == 10.0
    centre = cam.ground_points(np.array([[160.0, 120.0]]))[0]
    # the optical axis meets the ground 10 m ahead (north) of the drone
    assert centre == pytest.approx([0.0, 10.0, 0.0], abs=1e-9)


@pytest.mark.parametrize(
    ("yaw", "expected"),
    [(0.0, [0, 1, 0]), (90.0, [1, 0, 0]), (180.0, [0, -1, 0]), (270.0, [-1, 0, 0])],
)
def test_yaw_is_a_compass_heading(yaw: float, expected: list[float]) -> None:
    forward = CameraPose(east_m=0, north_m=0, up_m=1, yaw_deg=yaw, pitch_deg=0).rotation()[:, 2]
    assert forward == pytest.approx(expected, abs=1e-12)


def test_image_right_is_the_cameras_right_and_down_is_down() -> None:
    cam = ground_camera(0.0, 0.0, height_m=1.0)  # looking north, level
    (uv_east, uv_up), _ = cam.project(np.array([[1.0, 10.0, 1.0], [0.0, 10.0, 2.0]]))
    assert uv_east[0] > cam.intrinsics.cx_px  # east of the axis → right half
    assert uv_up[1] < cam.intrinsics.cy_px  # above the axis → upper half


def test_positive_roll_is_right_wing_down_so_the_scene_turns_counter_clockwise() -> None:
    pose = CameraPose(east_m=0, north_m=0, up_m=1, yaw_deg=0, pitch_deg=0, roll_deg=30)
    cam = Camera(intrinsics=AERIAL_SENSOR.scaled(320, 240), pose=pose)
    # a point level with the camera, to the right: the dipped right side sees it higher
    (uv,), _ = cam.project(np.array([[3.0, 10.0, 1.0]]))
    assert uv[1] < cam.intrinsics.cy_px


def test_pixel_rays_and_projection_are_inverse() -> None:
    rng = np.random.default_rng(0)
    cam = aerial_camera(3.0, -2.0, yaw_deg=33.0, pitch_deg=-50.0, roll_deg=4.0)
    uv = rng.uniform([0, 0], [320, 240], size=(50, 2))
    pts = cam.ground_points(uv)
    back, depth = cam.project(pts)
    assert np.all(depth > 0)
    assert back == pytest.approx(uv, abs=1e-9)


def test_rays_above_the_horizon_never_meet_the_ground() -> None:
    cam = ground_camera(0.0, 0.0)
    pts = cam.ground_points(np.array([[160.0, 5.0], [160.0, 235.0]]))
    assert np.isinf(pts[0]).all()
    assert np.isfinite(pts[1]).all()


def test_points_behind_the_camera_have_negative_depth() -> None:
    _, depth = aerial_camera(0.0, 0.0).project(np.array([[0.0, -20.0, 0.0]]))
    assert depth[0] < 0


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(fx_px=0.0, fy_px=1.0, cx_px=1.0, cy_px=1.0, width_px=64, height_px=48),
        dict(fx_px=1.0, fy_px=1.0, cx_px=float("nan"), cy_px=1.0, width_px=64, height_px=48),
        dict(fx_px=1.0, fy_px=1.0, cx_px=1.0, cy_px=1.0, width_px=4, height_px=48),
    ],
)
def test_bad_intrinsics_are_refused(kwargs: dict) -> None:
    with pytest.raises(SimulationError):
        Intrinsics(**kwargs)


def test_pitch_out_of_range_is_refused() -> None:
    with pytest.raises(SimulationError, match="pitch"):
        CameraPose(east_m=0, north_m=0, up_m=1, yaw_deg=0, pitch_deg=-95)
