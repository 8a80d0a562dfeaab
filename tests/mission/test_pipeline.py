"""Frame → observations: what the pipeline hands the sighting ledger."""

from __future__ import annotations

import numpy as np
import pytest

from coglance.mission.decisions import ArgmaxCertifier
from coglance.mission.pipeline import Pipeline
from coglance.mission.sightings import SightingLedger
from coglance.perception.georef import Camera, georeference_detection
from coglance.perception.types import CameraIntrinsics, CameraPose, Detection, Frame, PixelBox, View

K = CameraIntrinsics.from_fov(width_px=320, height_px=240, hfov_deg=70.0)
NAMES = ("person", "post")


class FeetAt:
    """A detector that sees one person standing at each given ground point."""

    def __init__(self, points_en: list[tuple[float, float]]) -> None:
        self.points_en = points_en

    def predict(self, frame: Frame) -> list[Detection]:
        cam = Camera.of(frame)
        out = []
        for e, n in self.points_en:
            u, v = (float(x) for x in cam.project(np.array([[e, n, 0.0]]))[0][0])
            det = Detection(
                box=PixelBox(x0_px=u - 3, y0_px=v - 25, x1_px=u + 3, y1_px=v),
                probs=np.array([0.95, 0.05]),
                class_names=NAMES,
                confidence=0.9,
            )
            out.append(georeference_detection(det, frame))
        return out


def ground_frame() -> Frame:
    pose = CameraPose(east_m=0.0, north_m=0.0, up_m=0.5, yaw_deg=0.0, pitch_deg=0.0)
    return Frame(
        image_bgr=np.zeros((240, 320, 3), np.uint8),
        view=View.GROUND,
        pose=pose,
        intrinsics=K,
        frame_id="g1",
    )


def test_far_ground_sightings_carry_their_position_error_and_the_ledger_keeps_only_near_ones():
    pipe = Pipeline(
        occlusions=None,
        detections=FeetAt([(0.0, 4.0), (1.0, 20.0)]),
        allocation=ArgmaxCertifier(("ground", "either", "both")),
        detection=ArgmaxCertifier(NAMES),
    )
    res = pipe.process(ground_frame(), robot_id="spot", time_s=3.0)
    near, far = res.sightings
    assert near.point_en == pytest.approx((0.0, 4.0), abs=1e-6)
    # 2 px of box edge: R²/(h·f)·2 ≈ 0.3 m at 4 m, ≈ 7 m at 20 m from a 0.5 m camera
    assert 0.1 < near.position_error_m < 0.6
    assert far.position_error_m > 5.0
    led = SightingLedger()
    kinds = [ev.kind for s in res.sightings for ev in led.observe(s)]
    assert kinds == ["find", "imprecise"]
    assert [f.point_en for f in led.finds.values()] == [near.point_en]
    # the error scales with the pixel budget
    pipe1 = Pipeline(
        occlusions=None,
        detections=FeetAt([(1.0, 20.0)]),
        allocation=ArgmaxCertifier(("ground", "either", "both")),
        detection=ArgmaxCertifier(NAMES),
        box_edge_error_px=1.0,
    )
    (one,) = pipe1.process(ground_frame(), robot_id="spot", time_s=3.0).sightings
    assert one.position_error_m == pytest.approx(far.position_error_m / 2, rel=1e-9)
