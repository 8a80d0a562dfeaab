"""Georeferencing: synthetic cameras project known ground points, and back."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from coglance.errors import PerceptionError
from coglance.perception.data.samples import rasterise_polygons
from coglance.perception.georef import (
    Camera,
    box_to_ground_point,
    georeference_detection,
    ground_metres_per_pixel,
    mask_to_footprint,
)
from coglance.perception.types import CameraIntrinsics, CameraPose, Detection, Frame, PixelBox

K = CameraIntrinsics.from_fov(width_px=320, height_px=240, hfov_deg=70.0)


def cam(**pose) -> Camera:
    base = {"east_m": 0.0, "north_m": 0.0, "up_m": 10.0, "yaw_deg": 0.0, "pitch_deg": -45.0}
    return Camera(intrinsics=K, pose=CameraPose(**{**base, **pose}))


@settings(max_examples=60, deadline=None)
@given(
    e=st.floats(-50, 50),
    n=st.floats(-50, 50),
    up=st.floats(0.3, 40),
    yaw=st.floats(0, 360),
    pitch=st.floats(-90, -5),
    roll=st.floats(-20, 20),
    u=st.floats(0, 320),
    v=st.floats(0, 240),
)
def test_pixel_to_ground_and_back_round_trips(e, n, up, yaw, pitch, roll, u, v) -> None:
    c = cam(east_m=e, north_m=n, up_m=up, yaw_deg=yaw, pitch_deg=pitch, roll_deg=roll)
    try:
        g = c.pixel_to_ground(u, v, max_range_m=None)
    except PerceptionError:
        # Only allowed when that pixel's ray really does not descend.
        assert c.rays_enu(np.array([[u, v]]))[0, 2] >= -1e-12
        return
    uv, front = c.project(np.array([[g[0], g[1], 0.0]]))
    assert front[0]
    assert uv[0] == pytest.approx([u, v], abs=1e-6)


def test_known_ground_points_project_and_cast_back() -> None:
    c = cam(east_m=5.0, north_m=-3.0, yaw_deg=30.0, pitch_deg=-40.0, roll_deg=3.0)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-5, 20, 50), rng.uniform(0, 25, 50), np.zeros(50)])
    uv, front = c.project(pts)
    inside = front & (uv[:, 0] >= 0) & (uv[:, 0] <= 320) & (uv[:, 1] >= 0) & (uv[:, 1] <= 240)
    assert inside.sum() > 10
    back = c.pixels_to_ground(uv[inside])
    assert np.abs(back - pts[inside, :2]).max() < 1e-6


def test_conventions_yaw_compass_pitch_down_principal_point() -> None:
    # Looking 45° down from 10 m: the principal point sees the ground 10 m ahead.
    north = cam(yaw_deg=0.0).pixel_to_ground(K.cx_px, K.cy_px)
    east = cam(yaw_deg=90.0).pixel_to_ground(K.cx_px, K.cy_px)
    assert north == pytest.approx((0.0, 10.0), abs=1e-9)
    assert east == pytest.approx((10.0, 0.0), abs=1e-9)
    # Straight down: the principal point is the nadir; image "up" (v smaller) is ahead.
    down = cam(yaw_deg=0.0, pitch_deg=-90.0)
    assert down.pixel_to_ground(K.cx_px, K.cy_px) == pytest.approx((0.0, 0.0), abs=1e-9)
    ahead = down.pixel_to_ground(K.cx_px, K.cy_px - 50)
    right = down.pixel_to_ground(K.cx_px + 50, K.cy_px)
    assert ahead[1] > 0 and abs(ahead[0]) < 1e-9
    assert right[0] > 0 and abs(right[1]) < 1e-9


def test_roll_positive_turns_the_right_side_down() -> None:
    # Level camera rolled right-side-down: the horizon rises on the image's right.
    c = cam(up_m=2.0, pitch_deg=0.0, roll_deg=10.0)
    ray = lambda u, v: c.rays_enu(np.array([[u, v]]))[0, 2]  # noqa: E731
    # A pixel on the right at the principal row now looks down; on the left, up.
    assert ray(300, K.cy_px) < 0 < ray(20, K.cy_px)


def test_pixel_above_the_horizon_is_a_clear_error() -> None:
    c = cam(up_m=0.5, pitch_deg=0.0)
    with pytest.raises(PerceptionError, match="horizon"):
        c.pixel_to_ground(160.0, 60.0)
    with pytest.raises(PerceptionError, match="max_range_m"):
        cam(up_m=0.5, pitch_deg=-1.0).pixel_to_ground(160.0, 121.0, max_range_m=20.0)
    with pytest.raises(PerceptionError, match="above the ground plane"):
        cam(up_m=0.5).pixel_to_ground(160.0, 200.0, ground_up_m=1.0)


def test_point_twenty_metres_away_round_trips_within_a_millimetre() -> None:
    c = cam(up_m=10.0, pitch_deg=-30.0, yaw_deg=200.0)
    ahead = math.sqrt(20.0**2 - 10.0**2)  # slant range 20 m
    psi = math.radians(200.0)
    p = np.array([[ahead * math.sin(psi), ahead * math.cos(psi), 0.0]])
    uv, _ = c.project(p)
    g = c.pixel_to_ground(*uv[0])
    assert math.dist(g, p[0, :2]) < 1e-3


def test_mask_of_a_ground_square_becomes_that_square() -> None:
    c = cam(yaw_deg=15.0, pitch_deg=-50.0)
    square = np.array([[-2.0, 6.0, 0], [2.0, 6.0, 0], [2.0, 10.0, 0], [-2.0, 10.0, 0]])
    uv, _ = c.project(square)
    mask = rasterise_polygons([uv], 240, 320)
    fp = mask_to_footprint(mask, c)
    truth = Polygon(square[:, :2])
    iou = fp.intersection(truth).area / fp.union(truth).area
    assert iou > 0.95


def test_footprint_outline_follows_pixel_edges() -> None:
    c = cam(pitch_deg=-90.0, up_m=10.0)
    m = np.zeros((240, 320), bool)
    m[100:110, 150:170] = True
    m[120, 200] = True  # a lone pixel is speckle, not footprint
    fp = mask_to_footprint(m, c, simplify_px=0.0)
    # Straight down, one pixel spans up_m / fx metres on the ground.
    px_m = 10.0 / K.fx_px
    assert fp.area == pytest.approx(200 * px_m**2, rel=1e-6)


def test_mask_crossing_the_horizon_is_clipped_not_refused() -> None:
    c = cam(up_m=0.5, pitch_deg=0.0)  # horizon at the principal row
    m = np.zeros((240, 320), bool)
    m[60:200, 100:200] = True
    fp = mask_to_footprint(m, c)
    assert fp.area > 0 and fp.is_valid
    sky = np.zeros((240, 320), bool)
    sky[10:100, 100:200] = True
    with pytest.raises(PerceptionError, match="horizon"):
        mask_to_footprint(sky, c)
    with pytest.raises(PerceptionError, match="empty"):
        mask_to_footprint(np.zeros((240, 320), bool), c)
    with pytest.raises(PerceptionError, match="320x240"):
        mask_to_footprint(np.zeros((10, 10), bool), c)


def test_box_bottom_centre_is_where_the_feet_are() -> None:
    c = cam(yaw_deg=70.0, pitch_deg=-35.0)
    feet = np.array([[8.0, 3.0, 0.0]])
    head = np.array([[8.0, 3.0, 1.7]])
    (fu, fv), (_, hv) = c.project(feet)[0][0], c.project(head)[0][0]
    box = PixelBox(x0_px=fu - 5, y0_px=hv, x1_px=fu + 5, y1_px=fv)
    assert box_to_ground_point(box, c) == pytest.approx((8.0, 3.0), abs=1e-6)
    frame = Frame(image_bgr=np.zeros((240, 320, 3), np.uint8), pose=c.pose, intrinsics=K)
    det = Detection(
        box=box, probs=np.array([0.7, 0.3]), class_names=("person", "post"), confidence=0.9
    )
    assert georeference_detection(det, frame).ground_point_enu == pytest.approx(
        (8.0, 3.0), abs=1e-6
    )
    with pytest.raises(PerceptionError, match="no camera pose"):
        georeference_detection(det, Frame(image_bgr=frame.image_bgr))


def _box_at(c: Camera, east_m: float, north_m: float) -> PixelBox:
    u, v = (float(x) for x in c.project(np.array([[east_m, north_m, 0.0]]))[0][0])
    return PixelBox(x0_px=u - 3, y0_px=v - 20, x1_px=u + 3, y1_px=v)


def test_metres_per_pixel_from_a_low_camera_grow_with_the_square_of_the_range() -> None:
    # A level camera h above flat ground sees range R at d = v - cy = f·h/R pixels below
    # the centre; the rows d ± 1 meet the ground at f·h/(d ∓ 1), half apart f·h/(d² - 1)
    # ≈ R²/(h·f).
    h = 0.5
    c = cam(up_m=h, pitch_deg=0.0)
    f = K.fy_px
    for r in (5.0, 10.0, 20.0):
        mpp = ground_metres_per_pixel(_box_at(c, 0.0, r), c)
        d = f * h / r
        assert mpp == pytest.approx(f * h / (d * d - 1.0), rel=1e-6)
        assert mpp == pytest.approx(r * r / (h * f), rel=0.05)
    # from a drone 10 m up at 12 m it is centimetres
    assert ground_metres_per_pixel(_box_at(cam(), 0.0, 12.0), cam()) < 0.2


def test_metres_per_pixel_at_the_horizon_is_infinite_and_georeferencing_fills_it() -> None:
    c = cam(up_m=0.5, pitch_deg=0.0)
    box = PixelBox(x0_px=150, y0_px=100, x1_px=170, y1_px=K.cy_px + 0.5)  # one row above: sky
    assert ground_metres_per_pixel(box, c) == math.inf
    frame = Frame(image_bgr=np.zeros((240, 320, 3), np.uint8), pose=c.pose, intrinsics=K)
    det = Detection(
        box=_box_at(c, 1.0, 10.0),
        probs=np.array([0.7, 0.3]),
        class_names=("person", "post"),
        confidence=0.9,
    )
    located = georeference_detection(det, frame)
    assert located.ground_m_per_px == pytest.approx(ground_metres_per_pixel(det.box, c), rel=1e-12)
    assert located.ground_m_per_px > 0.5
    with pytest.raises(PerceptionError, match="ground_m_per_px"):
        Detection(
            box=det.box,
            probs=det.probs,
            class_names=det.class_names,
            confidence=0.9,
            ground_m_per_px=-1.0,
        )
