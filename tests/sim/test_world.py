"""World generation: seeded, inside the fence, labels by the rules, obstacles that agree."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, box

from coglance.errors import SimulationError
from coglance.fleet.geo import Geofence
from coglance.labels import PlatformLabel
from coglance.mission.cli import main
from coglance.mission.spec import MissionSpec, Scenario
from coglance.sim.dataset import DatasetConfig, plan_scenes, scene_world
from coglance.sim.labels import Rule, classify
from coglance.sim.layout import seeded_world
from coglance.sim.objects import Placement
from coglance.sim.parts import Role
from coglance.sim.world import GENERATED_PREFIX, World

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
FENCE = Geofence(inclusion_polygons=(box(-30, -25, 30, 25),))


def test_the_same_seed_gives_the_same_world_and_another_seed_another() -> None:
    a = seeded_world(fence=FENCE, scenario=Scenario.BRUSH, seed=3)
    b = seeded_world(fence=FENCE, scenario=Scenario.BRUSH, seed=3)
    c = seeded_world(fence=FENCE, scenario=Scenario.BRUSH, seed=4)
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())
    assert json.dumps(a.to_json()) != json.dumps(c.to_json())


def test_a_world_needs_a_fence_scenario_and_seed() -> None:
    with pytest.raises(SimulationError, match="needs a mission"):
        seeded_world(fence=FENCE, seed=1)


@pytest.mark.parametrize("scenario", list(Scenario))
def test_every_generated_object_lies_inside_the_fence(scenario: Scenario) -> None:
    w = seeded_world(fence=FENCE, scenario=scenario, seed=1)
    region = FENCE.region
    for o in w.occluders:
        assert region.contains(o.footprint), o.occluder_id
    for p in (*w.people, *w.distractors):
        assert region.contains(Point(p.east_m, p.north_m))


@pytest.mark.parametrize("world_name", ["construction_world", "brush_world"])
def test_ground_truth_follows_the_rules_and_objects_keep_apart(world_name: str, request) -> None:  # type: ignore[no-untyped-def]
    w: World = request.getfixturevalue(world_name)
    for o in w.occluders:
        v = classify(o.parts)
        assert (o.is_occlusion, o.label, o.rule) == (v.is_occlusion, v.label, v.rule)
        assert (o.label is None) == (not o.is_occlusion)
    # the per-object rules are the whole story: no free-standing crown reaches over
    # another object's wall, vehicle or bush mass
    covers = [(o, p) for o in w.occluders for p in o.parts if p.role is Role.CANOPY]
    standing = [(o, p) for o in w.occluders for p in o.parts if p.role in (Role.SOLID, Role.DENSE)]
    for oc, c in covers:
        for os_, s in standing:
            if oc is not os_ and s.top_up_m >= 1.0:
                assert c.footprint.intersection(s.footprint).area < 1e-6, (
                    oc.occluder_id,
                    os_.occluder_id,
                )


def test_the_label_mix_is_near_the_papers_across_both_scenarios() -> None:
    counts: Counter[str] = Counter()
    for scenario in Scenario:
        for job in plan_scenes(DatasetConfig(scenario=scenario, frames=8 * 16, seed=5)):
            counts.update(scene_world(job).label_counts())
    n = sum(counts.values())
    mix = {k: v / n for k, v in counts.items()}
    # paper (VLM-annotated frames): either 54.7 %, ground 32.2 %, both 13.1 %
    assert mix["either"] == pytest.approx(0.547, abs=0.06)
    assert mix["ground"] == pytest.approx(0.322, abs=0.06)
    assert mix["both"] == pytest.approx(0.131, abs=0.05)


def test_people_are_where_their_placement_says(
    construction_world: World, brush_world: World
) -> None:
    seen = set()
    for w in (
        construction_world,
        brush_world,
        *(scene_world(j) for j in plan_scenes(DatasetConfig(scenario=None, frames=64, seed=2))),
    ):
        for p in w.people:
            seen.add(p.placement)
            here = Point(p.east_m, p.north_m)
            if p.placement is Placement.OPEN:
                assert p.host_id is None
                continue
            host = w.occluder(p.host_id)  # type: ignore[arg-type]
            if p.placement is Placement.UNDER_CANOPY:
                assert host.rule in (Rule.COVER, Rule.COVER_OVER_SCREEN)
                assert any(q.footprint.contains(here) for q in host.parts if q.role is Role.CANOPY)
                assert p.height_m < min(q.base_up_m for q in host.parts if q.role is Role.CANOPY)
            elif p.placement is Placement.INSIDE_THICKET:
                assert host.label is PlatformLabel.BOTH and host.footprint.contains(here)
            else:
                assert host.rule == Rule.SCREEN
                assert 0.3 < host.footprint.distance(here) < 1.0
    assert seen == set(Placement)


@pytest.mark.parametrize("mission_name", ["construction_mission", "brush_mission"])
def test_a_missions_world_builds_its_structures_and_keeps_the_starts_clear(
    mission_name: str, request
) -> None:  # type: ignore[no-untyped-def]
    spec: MissionSpec = request.getfixturevalue(mission_name)
    w = seeded_world(spec)
    drawn = [o for o in spec.obstacles if not o.obstacle_id.startswith(GENERATED_PREFIX)]
    assert drawn, "the example missions have hand-drawn structures"
    for o in drawn:
        occ = w.occluder(o.obstacle_id)
        assert occ.layer_obstacle == o
        assert occ.height_m == pytest.approx(o.height_m)
    blocked = w.obstacles().buffered(max(r.body_radius_m for r in spec.ground) + 0.5)
    starts = np.array([r.start_en for r in spec.robots])
    assert not blocked.blocked_points(starts).any()
    for p in (*w.people, *w.distractors):
        assert min(np.hypot(*(starts - [p.east_m, p.north_m]).T)) > 3.0


def test_obstacles_cover_what_blocks_walking_and_nothing_else(construction_world: World) -> None:
    obstacles = construction_world.obstacles()
    ids = {o.obstacle_id for o in obstacles}
    kinds = Counter(o.kind for o in obstacles)
    assert kinds["tree"] > 0 and kinds["container"] > 0
    assert "marking" not in kinds and "low-plant" not in kinds  # walked over
    people = [p.person_id for p in construction_world.people]
    assert not any(f"{GENERATED_PREFIX}{pid}" in ids for pid in people)
    for o in construction_world.occluders:
        if o.kind.value == "shelter":  # a roof on posts: only the posts block
            posts = [
                x
                for x in obstacles
                if x.obstacle_id.startswith(f"{GENERATED_PREFIX}{o.occluder_id}")
            ]
            assert len(posts) == 4 and all(x.polygon.area < 0.05 for x in posts)


@pytest.mark.parametrize("mission", ["construction-site", "brush-area"])
def test_the_example_missions_obstacle_files_agree_with_their_worlds(mission: str, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["sim", "obstacles", str(MISSIONS / mission), "--check"]) == 0


def test_sim_obstacles_writes_a_layer_the_planner_reads_back_and_is_idempotent(
    mission_copy, capsys
) -> None:  # type: ignore[no-untyped-def]
    from coglance.fleet.geofiles import load_obstacles
    from coglance.mission.spec import load_mission

    d = mission_copy("brush-area")
    (d / "mission.toml").write_text(
        (d / "mission.toml").read_text().replace("seed = 11", "seed = 12")
    )
    assert main(["sim", "obstacles", str(d), "--check"]) == 2
    assert main(["sim", "obstacles", str(d)]) == 0
    first = (d / "obstacles.geojson").read_bytes()
    assert main(["sim", "obstacles", str(d)]) == 0
    assert (d / "obstacles.geojson").read_bytes() == first
    spec = load_mission(d)
    world = seeded_world(spec)
    back = load_obstacles(d / "obstacles.geojson", spec.frame)
    assert [o.obstacle_id for o in back] == [o.obstacle_id for o in world.obstacles()]
    for a, b in zip(back, world.obstacles(), strict=True):
        assert a.polygon.symmetric_difference(b.polygon).area < 1e-3
