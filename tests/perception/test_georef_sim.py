"""Georeferencing against the simulator's ground truth, with the exact camera pose.

The simulator renders with its own camera model (:mod:`sim.camera`); perception casts
pixels back with :mod:`perception.georef`. Both must agree exactly on the geometry,
and a person's box must land within 0.5 m of where the person stands 20 m away.
"""

from __future__ import annotations

import numpy as np
import pytest

from coglance.perception.georef import mask_to_footprint
from coglance.sim.camera import aerial_camera, ground_camera
from coglance.sim.frames import (
    held_out_frames,
    perception_camera,
    true_box_ground_error_m,
)


@pytest.fixture(scope="module")
def frames():
    return list(held_out_frames(3, 6, seed=91_000))


@pytest.mark.parametrize("yaw", [0.0, 37.0, 145.0, 260.0])
def test_sim_and_perception_cameras_are_the_same_geometry(yaw: float) -> None:
    rng = np.random.default_rng(int(yaw))
    for sim_cam in (
        aerial_camera(3.0, -4.0, alt_m=10.0, yaw_deg=yaw, pitch_deg=-45.0, roll_deg=2.0),
        ground_camera(1.0, 2.0, yaw_deg=yaw, pitch_deg=-5.0, roll_deg=-1.0),
    ):
        cam = perception_camera(sim_cam)
        uv = np.column_stack([rng.uniform(0, 320, 200), rng.uniform(0, 240, 200)])
        down = sim_cam.pixel_rays(uv)[:, 2] < -0.02  # rays that reach the ground
        truth = sim_cam.ground_points(uv[down])
        near = np.linalg.norm(truth - sim_cam.pose.position, axis=1) < 60
        back = cam.pixels_to_ground(uv[down][near])
        assert near.sum() > 20
        assert np.abs(back - truth[near, :2]).max() < 1e-6
        uv_p, _ = cam.project(truth[near])
        assert np.abs(uv_p - uv[down][near]).max() < 1e-6


def test_people_about_20_m_away_are_placed_within_half_a_metre(frames) -> None:
    errors = []
    for sf in frames:
        cam = perception_camera(sf.truth.camera)
        for t in sf.truth.people:
            if not 15.0 <= t.distance_m <= 25.0 or t.visible_fraction < 0.9:
                continue
            errors.append(true_box_ground_error_m(t, cam))
    # The box's bottom is the person's nearest foot edge, a pixel spans ~0.1 m there.
    assert len(errors) >= 5
    assert max(errors) <= 0.5


def test_true_masks_cast_onto_their_occluders(frames) -> None:
    cover = []
    for sf in frames:
        cam = perception_camera(sf.truth.camera)
        for o in sf.truth.occlusions:
            x0, y0, x1, y1 = o.box_px
            if min(x0, y0) <= 0 or x1 >= 320 or y1 >= 240 or o.pixels < 200:
                continue  # cut by the image border: only part of it is in view
            fp = mask_to_footprint(o.mask, cam)
            true = sf.world.occluder(o.occluder_id).footprint
            cover.append(fp.intersection(true).area / true.area)
    # An object's silhouette, cast onto the ground, covers its base (from its front edge
    # to where the rays over its top land) unless something in front hides part of it.
    assert len(cover) >= 10
    assert np.median(cover) >= 0.5 and np.mean(np.array(cover) > 0) >= 0.9


def test_overhead_covers_are_cast_under_the_canopy_and_screens_onto_the_ground(frames) -> None:
    from coglance.labels import PlatformLabel
    from coglance.mission.scoring import footprint_overlap as _overlap
    from coglance.mission.sim_wiring import truth_prediction
    from coglance.perception.georef import occlusion_footprint

    covers, screens = [], []
    for sf in frames:
        if sf.frame.view.value != "aerial":
            continue
        cam = perception_camera(sf.truth.camera)
        for o in sf.truth.occlusions:
            if o.label is None or o.pixels < 40:
                continue
            true = sf.world.occluder(o.occluder_id).footprint
            flat = _overlap(mask_to_footprint(o.mask, cam), true)
            cast = _overlap(occlusion_footprint(truth_prediction(o), cam), true)
            (covers if o.label is PlatformLabel.GROUND else screens).append((flat, cast))
    assert len(covers) >= 8 and len(screens) >= 8
    c = np.array(covers)
    # a canopy cast onto the ground lands behind the ground it hides; cast at the cover
    # height it lands on it
    assert np.mean(c[:, 1] >= 0.2) >= 0.7
    assert np.mean(c[:, 1] >= 0.2) > np.mean(c[:, 0] >= 0.2) + 0.2
    s = np.array(screens)
    assert np.array_equal(s[:, 0], s[:, 1])  # screens stand on the ground: cast there
