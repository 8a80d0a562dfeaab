"""The perception data types validate themselves."""

from __future__ import annotations

import numpy as np
import pytest

from coglance.errors import PerceptionError
from coglance.labels import PlatformLabel
from coglance.perception import (
    CameraIntrinsics,
    CameraPose,
    Detection,
    Frame,
    OcclusionPrediction,
    PixelBox,
    View,
)

BOX = PixelBox(x0_px=1, y0_px=2, x1_px=5, y1_px=8)


def test_occlusion_prediction_label_and_checks() -> None:
    m = np.zeros((10, 10), bool)
    m[2:8, 1:5] = True
    p = OcclusionPrediction(mask=m, box=BOX, probs=np.array([0.1, 0.2, 0.7]), confidence=0.6)
    assert p.label is PlatformLabel.BOTH and p.label_prob == pytest.approx(0.7) and p.area_px == 24
    assert not p.mask.flags.writeable and not p.probs.flags.writeable
    with pytest.raises(PerceptionError, match="probability vector"):
        OcclusionPrediction(mask=m, box=BOX, probs=np.array([0.5, 0.6, 0.1]), confidence=0.5)
    with pytest.raises(PerceptionError, match=r"shape \(3,\)"):
        OcclusionPrediction(mask=m, box=BOX, probs=np.array([0.5, 0.5]), confidence=0.5)
    with pytest.raises(PerceptionError, match="confidence"):
        OcclusionPrediction(mask=m, box=BOX, probs=np.array([0.2, 0.3, 0.5]), confidence=1.5)


def test_detection_classes_by_name() -> None:
    d = Detection(
        box=BOX,
        probs=np.array([0.6, 0.3, 0.1]),
        class_names=("person", "post", "bag"),
        confidence=0.8,
    )
    assert d.label == "person" and d.prob_of("bag") == pytest.approx(0.1)
    with pytest.raises(PerceptionError, match="no class 'crate'"):
        d.prob_of("crate")
    with pytest.raises(PerceptionError, match="distinct"):
        Detection(box=BOX, probs=np.array([0.5, 0.5]), class_names=("a", "a"), confidence=0.5)


def test_frame_and_camera_checks() -> None:
    k = CameraIntrinsics.from_fov(width_px=320, height_px=240, hfov_deg=90.0)
    assert k.fx_px == pytest.approx(160.0) and (k.cx_px, k.cy_px) == (160.0, 120.0)
    assert k.scaled(640, 480).fx_px == pytest.approx(320.0)
    img = np.zeros((240, 320, 3), np.uint8)
    f = Frame(image_bgr=img, intrinsics=k, view=View.AERIAL, time_s=2.0)
    assert (f.width_px, f.height_px) == (320, 240)
    with pytest.raises(PerceptionError, match="scaled"):
        Frame(image_bgr=np.zeros((120, 160, 3), np.uint8), intrinsics=k)
    with pytest.raises(PerceptionError, match="uint8"):
        Frame(image_bgr=img.astype(np.float32))
    with pytest.raises(PerceptionError, match="pitch_deg"):
        CameraPose(east_m=0, north_m=0, up_m=10, yaw_deg=0, pitch_deg=-120)
    with pytest.raises(PerceptionError, match="finite"):
        CameraPose(east_m=float("nan"), north_m=0, up_m=10, yaw_deg=0, pitch_deg=-45)
    with pytest.raises(PerceptionError, match="out of order"):
        PixelBox(x0_px=5, y0_px=0, x1_px=1, y1_px=3)
    assert BOX.bottom_centre_px == (3.0, 8.0)
