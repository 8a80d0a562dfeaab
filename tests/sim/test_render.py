"""The renderer: pixels where the camera model says, masks of the right objects, people
hidden by a canopy from above but seen from under it, identical output for a seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coglance.sim.appearance import FrameLook, SceneLook
from coglance.sim.camera import (
    AERIAL_SENSOR,
    Camera,
    CameraPose,
    Intrinsics,
    aerial_camera,
    ground_camera,
)
from coglance.sim.objects import Clothing, OccluderKind, Placement, Posture, container, person, tree
from coglance.sim.parts import Part, Role, Shape, Surface
from coglance.sim.scene_render import SceneRenderer
from coglance.sim.truth import frame_truth
from coglance.sim.world import World


@pytest.fixture(scope="module")
def renderer():  # type: ignore[no-untyped-def]
    r = SceneRenderer()
    yield r
    r.close()


def ball(e: float, n: float, up: float, d: float = 0.3) -> Part:
    return Part(
        shape=Shape.ELLIPSOID,
        east_m=e,
        north_m=n,
        base_up_m=up - d / 2,
        length_m=d,
        width_m=d,
        height_m=d,
        role=Role.SOLID,
        surface=Surface.PAINT,
        color_rgb=(1, 0, 0),
    )


def centre_of(part: Part) -> np.ndarray:
    return np.array([part.east_m, part.north_m, part.base_up_m + part.height_m / 2])


ODD = Intrinsics(fx_px=290.0, fy_px=310.0, cx_px=151.3, cy_px=129.6, width_px=320, height_px=240)


@pytest.mark.parametrize(
    "camera",
    [
        pytest.param(aerial_camera(0.0, -10.0), id="aerial default"),
        pytest.param(
            aerial_camera(
                2.0, -8.0, yaw_deg=20.0, pitch_deg=-60.0, roll_deg=5.0, width_px=640, height_px=480
            ),
            id="aerial 640x480 rolled",
        ),
        pytest.param(ground_camera(0.0, -9.0, yaw_deg=-5.0, pitch_deg=3.0), id="ground"),
        pytest.param(
            Camera(
                intrinsics=ODD,
                pose=CameraPose(east_m=1, north_m=-9, up_m=6, yaw_deg=10, pitch_deg=-30),
            ),
            id="off-centre principal point",
        ),
    ],
)
def test_a_known_enu_point_is_drawn_where_the_camera_model_projects_it(
    renderer, camera: Camera
) -> None:  # type: ignore[no-untyped-def]
    # markers spread over the image: rays through a grid of pixels, 6–14 m out
    w, h = camera.width_px, camera.height_px
    grid = np.array(
        [(u, v) for u in (0.15 * w, 0.5 * w, 0.85 * w) for v in (0.15 * h, 0.5 * h, 0.85 * h)]
    )
    rays = camera.pixel_rays(grid)
    dist = np.linspace(6.0, 14.0, len(grid))
    down = rays[:, 2] < 0  # stay above the ground: at most 80 % of the way to it
    dist[down] = np.minimum(dist[down], 0.8 * camera.pose.up_m / -rays[down, 2])
    points = camera.pose.position + rays * dist[:, None]
    balls = [ball(*p, d=0.02 * dd) for p, dd in zip(points, dist, strict=True)]
    world = World.from_objects(occluders=[(OccluderKind.MARKING, (b,)) for b in balls])
    renderer.load(world, SceneLook.sample(0, None))
    frame = renderer.render(camera)
    uv, _ = camera.project(np.array([centre_of(b) for b in balls]))
    for o, p in zip(world.occluders, uv, strict=True):
        rows, cols = np.nonzero(frame.instance == o.instance_id)
        assert len(rows) > 0, "marker not drawn"
        centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5])
        assert np.linalg.norm(centroid - p) < 1.0, (centroid, p)
        assert frame.instance[int(p[1]), int(p[0])] == o.instance_id


PE, PN = 0.5, 0.3  # the person, half a metre from the trunk


def under_tree_world(posture: Posture) -> World:
    rng = np.random.default_rng(0)
    crown = tree(rng, 0.0, 0.0, crown_m=6.0, clearance_m=2.0)
    body = person(rng, PE, PN, 30.0, posture=posture, clothing=Clothing.PLAIN)
    return World.from_objects(
        occluders=[(OccluderKind.TREE, crown)],
        people=[
            dict(
                east_m=PE,
                north_m=PN,
                yaw_deg=30.0,
                posture=posture,
                clothing=Clothing.PLAIN,
                placement=Placement.UNDER_CANOPY,
                host_id="tree-01",
                parts=body,
            )
        ],
    )


@pytest.mark.parametrize("posture", list(Posture))
def test_a_person_under_a_canopy_is_hidden_from_the_drone_and_seen_from_the_ground(
    renderer, posture: Posture
) -> None:  # type: ignore[no-untyped-def]
    world = under_tree_world(posture)
    renderer.load(world, SceneLook.sample(1, None))
    seen = []
    for yaw in (0.0, 90.0, 180.0, 270.0):  # the drone 10 m up, looking at them from four sides
        y = math.radians(yaw)
        cam = aerial_camera(PE - 10 * math.sin(y), PN - 10 * math.cos(y), yaw_deg=yaw)
        (t,) = frame_truth(world, renderer.render(cam)).people
        assert t.full_px > 50  # in the picture, but behind the crown
        seen.append(t.visible_fraction)
    # looking in under the crown's edge at 45° shows a little from some sides
    assert max(seen) < 0.5 and np.mean(seen) < 0.2, seen
    # the quadruped's camera, 0.5 m up, 4 m away, under the crown's edge
    cam = ground_camera(PE, PN - 4.0, yaw_deg=0.0)
    (t,) = frame_truth(world, renderer.render(cam)).people
    assert t.visible_fraction > 0.9
    assert t.box_px is not None


def test_every_mask_is_non_empty_and_belongs_to_its_object(
    renderer, construction_world: World
) -> None:  # type: ignore[no-untyped-def]
    renderer.load(construction_world)
    occlusions = construction_world.occlusions
    checked = 0
    for k, o in enumerate(occlusions[:: max(1, len(occlusions) // 8)]):
        c = o.footprint.centroid
        yaw = 45.0 * k
        y = math.radians(yaw)
        cam = aerial_camera(c.x - 10 * math.sin(y), c.y - 10 * math.cos(y), yaw_deg=yaw)
        frame = renderer.render(cam, FrameLook.sample(k))
        truth = frame_truth(construction_world, frame)
        assert any(v.occluder_id == o.occluder_id for v in truth.occluders)
        for v in truth.occluders:
            assert v.pixels == int(v.mask.sum()) > 0
            assert np.all(frame.instance[v.mask] == v.instance_id)
            assert construction_world.by_instance(v.instance_id).occluder_id == v.occluder_id  # type: ignore[union-attr]
            x0, y0, x1, y1 = v.box_px
            rows, cols = np.nonzero(v.mask)
            assert (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1) == (x0, y0, x1, y1)
            checked += 1
        for t in truth.targets:
            assert 0 <= t.visible_px <= t.full_px
    assert checked > 20


def test_touching_containers_are_separate_instances(renderer) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    row = [container(rng, e, 0.0, 0.0, long=False) for e in (-2.5, 0.0, 2.5)]  # 5 cm gaps
    world = World.from_objects(occluders=[(OccluderKind.CONTAINER, parts) for parts in row])
    renderer.load(world, SceneLook.sample(2, None))
    truth = frame_truth(world, renderer.render(aerial_camera(0.0, -10.0)))
    assert sorted(v.occluder_id for v in truth.occlusions) == sorted(
        o.occluder_id for o in world.occluders
    )


def test_the_same_seeds_give_byte_identical_frames(construction_world: World) -> None:
    cam = aerial_camera(-20.0, 5.0, yaw_deg=70.0)
    out = []
    for _ in range(2):
        r = SceneRenderer()
        try:
            r.load(construction_world, SceneLook.sample(9, construction_world.scenario))
            f = r.render(cam, FrameLook.sample(3))
            out.append((f.rgb.tobytes(), f.instance.tobytes(), f.amodal.tobytes()))  # type: ignore[union-attr]
        finally:
            r.close()
    assert out[0] == out[1]
    other = SceneRenderer()
    try:
        other.load(construction_world, SceneLook.sample(10, construction_world.scenario))
        assert other.render(cam, FrameLook.sample(3)).rgb.tobytes() != out[0][0]
    finally:
        other.close()


def test_appearance_changes_pixels_but_not_ground_truth(renderer, brush_world: World) -> None:  # type: ignore[no-untyped-def]
    cam = aerial_camera(0.0, -15.0, yaw_deg=10.0)
    frames = []
    for seed in (1, 2):
        renderer.load(brush_world, SceneLook.sample(seed, brush_world.scenario))
        frames.append(renderer.render(cam, FrameLook.sample(seed)))
    assert np.abs(frames[0].rgb.astype(int) - frames[1].rgb.astype(int)).mean() > 5
    # shadows and ground patches lie within millimetres of the ground: they may hide
    # an odd pixel of something sunk into it, nothing more
    assert (frames[0].instance == frames[1].instance).mean() > 0.999


def test_the_sky_is_drawn_above_the_horizon_of_a_ground_view(renderer, brush_world: World) -> None:  # type: ignore[no-untyped-def]
    renderer.load(brush_world)
    frame = renderer.render(ground_camera(0.0, 0.0, pitch_deg=10.0))
    top = frame.rgb[:5].reshape(-1, 3).astype(int)
    assert (top[:, 2] > top[:, 0]).mean() > 0.5  # bluish
    assert frame.instance[:5].max() >= 0


def test_the_sensor_intrinsics_scale_with_the_image(renderer, brush_world: World) -> None:  # type: ignore[no-untyped-def]
    renderer.load(brush_world)
    small = renderer.render(aerial_camera(0, -10, width_px=160, height_px=120))
    big = renderer.render(aerial_camera(0, -10, width_px=640, height_px=480))
    assert small.rgb.shape == (120, 160, 3) and big.rgb.shape == (480, 640, 3)
    assert AERIAL_SENSOR.scaled(160, 120).hfov_deg == pytest.approx(
        AERIAL_SENSOR.scaled(640, 480).hfov_deg
    )


def test_observe_renders_a_world_at_a_pose_with_its_ground_truth(brush_world: World) -> None:
    from coglance.sim.truth import observe

    target = brush_world.occlusions[0].footprint.centroid
    frame, truth = observe(brush_world, aerial_camera(target.x, target.y - 10.0))
    assert frame.rgb.shape == (240, 320, 3) and frame.rgb.dtype == np.uint8
    assert brush_world.occlusions[0].occluder_id in {v.occluder_id for v in truth.occlusions}
    assert truth.camera.pose.up_m == 10.0


def test_hiding_bodies_out_of_view_changes_no_pixel(
    renderer, construction_world: World, monkeypatch
) -> None:  # type: ignore[no-untyped-def]
    import coglance.sim.scene_render as sr

    renderer.load(construction_world)
    c = construction_world.occlusions[0].footprint.centroid
    cams = [
        aerial_camera(c.x, c.y - 10.0, yaw_deg=0.0),
        ground_camera(c.x - 4.0, c.y, yaw_deg=90.0, pitch_deg=5.0),
        aerial_camera(
            c.x + 3.0, c.y + 9.0, yaw_deg=200.0, roll_deg=8.0, width_px=640, height_px=480
        ),
    ]
    culled = [renderer.render(cam).instance for cam in cams]
    again = renderer.render(cams[0]).instance  # after other views: same picture
    assert np.array_equal(again, culled[0])
    monkeypatch.setattr(sr._Client, "cull", lambda self, camera, origin: None)
    renderer.load(construction_world)  # every body shown
    for cam, seen in zip(cams, culled, strict=True):
        assert np.array_equal(renderer.render(cam).instance, seen)
