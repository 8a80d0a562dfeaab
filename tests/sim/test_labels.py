"""The label rules on hand-built objects of every kind (docs/world.md)."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from coglance.labels import PlatformLabel
from coglance.sim.labels import Rule, classify
from coglance.sim.objects import (
    OccluderKind,
    barrier,
    build_occluder,
    container,
    hedge,
    marking,
    pole,
    shelter,
    small_bush,
    structure,
    thicket,
    tree,
    tree_over,
    wall,
)
from coglance.sim.parts import Part, Role, Shape, Surface

G, E, B = PlatformLabel.GROUND, PlatformLabel.EITHER, PlatformLabel.BOTH


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def solid(height: float, length: float, width: float = 0.25, base: float = 0.0) -> Part:
    return Part(
        shape=Shape.BOX,
        role=Role.SOLID,
        surface=Surface.CONCRETE,
        color_rgb=(1, 1, 1),
        height_m=height,
        length_m=length,
        width_m=width,
        base_up_m=base,
    )


@pytest.mark.parametrize("seed", range(5))
def test_a_tree_with_clearance_is_ground(seed: int) -> None:
    v = classify(tree(rng(seed), 0, 0))
    assert (v.is_occlusion, v.label, v.rule) == (True, G, Rule.COVER)


def test_a_crown_too_low_to_crouch_under_counts_as_a_dense_mass() -> None:
    v = classify(tree(rng(), 0, 0, crown_m=4.0, clearance_m=0.6))
    assert (v.label, v.rule) == (B, Rule.INTERIOR)


def test_a_crown_too_small_to_hide_a_person_from_above_is_no_occlusion() -> None:
    assert not classify(tree(rng(), 0, 0, crown_m=1.2, clearance_m=2.0)).is_occlusion


@pytest.mark.parametrize("seed", range(5))
def test_a_thicket_hides_its_interior_from_both_views(seed: int) -> None:
    assert classify(thicket(rng(seed), 0, 0)).label is B


@pytest.mark.parametrize(
    "parts",
    [
        pytest.param(lambda r: wall(r, 0, 0, 30.0), id="wall"),
        pytest.param(lambda r: wall(r, 0, 0, 30.0, stone=True), id="stone wall"),
        pytest.param(lambda r: hedge(r, 0, 0, 10.0), id="hedge"),
        pytest.param(lambda r: container(r, 0, 0, 10.0), id="container"),
        pytest.param(lambda r: build_occluder(OccluderKind.VEHICLE, r, 0, 0, 0), id="vehicle"),
        pytest.param(lambda r: build_occluder(OccluderKind.TRAILER, r, 0, 0, 0), id="trailer"),
        pytest.param(lambda r: build_occluder(OccluderKind.BUILDING, r, 0, 0, 0), id="building"),
        pytest.param(lambda r: build_occluder(OccluderKind.BOULDER, r, 0, 0, 0), id="boulder"),
        pytest.param(lambda r: build_occluder(OccluderKind.EXCAVATOR, r, 0, 0, 0), id="excavator"),
    ],
)
def test_walls_vehicles_and_containers_are_either(parts) -> None:  # type: ignore[no-untyped-def]
    for seed in range(3):
        v = classify(parts(rng(seed)))
        assert (v.is_occlusion, v.label, v.rule) == (True, E, Rule.SCREEN)


def test_a_roof_on_posts_is_ground() -> None:
    assert classify(shelter(rng(), 0, 0, 0)).label is G


@pytest.mark.parametrize(
    "kind",
    [
        OccluderKind.TREE_OVER_WALL,
        OccluderKind.TREE_OVER_STRUCTURE,
        OccluderKind.SHELTER_OVER_VEHICLE,
    ],
)
def test_compound_occluders_are_both(kind: OccluderKind) -> None:
    for seed in range(6):
        v = classify(tree_over(rng(seed), 0, 0, 20.0, kind))
        assert (v.label, v.rule) == (B, Rule.COVER_OVER_SCREEN), seed


def test_a_crown_beside_a_wall_but_not_over_it_stays_ground() -> None:
    crown = tree(rng(), 10.0, 0.0, crown_m=3.0, clearance_m=2.5)
    v = classify((*crown, solid(2.0, 4.0)))
    assert v.label is G


@pytest.mark.parametrize(
    "parts",
    [
        pytest.param(lambda r: small_bush(r, 0, 0, 0), id="small bush"),
        pytest.param(lambda r: pole(r, 0, 0, 0), id="pole"),
        pytest.param(lambda r: marking(r, 0, 0, 0), id="marking"),
        pytest.param(lambda r: barrier(r, 0, 0, 0), id="barrier 0.8 m"),
        pytest.param(lambda r: build_occluder(OccluderKind.ROCK, r, 0, 0, 0), id="rock"),
        pytest.param(lambda r: build_occluder(OccluderKind.LOW_PLANT, r, 0, 0, 0), id="low plant"),
        pytest.param(lambda r: build_occluder(OccluderKind.STUMP, r, 0, 0, 0), id="stump"),
        pytest.param(lambda r: build_occluder(OccluderKind.LOW_STACK, r, 0, 0, 0), id="low stack"),
        pytest.param(lambda r: build_occluder(OccluderKind.SIGN, r, 0, 0, 0), id="sign"),
        pytest.param(lambda r: build_occluder(OccluderKind.CONE, r, 0, 0, 0), id="cone"),
    ],
)
def test_negatives_are_not_occlusions(parts) -> None:  # type: ignore[no-untyped-def]
    for seed in range(5):
        v = classify(parts(rng(seed)))
        assert (v.is_occlusion, v.label, v.rule) == (False, None, Rule.NONE)


@pytest.mark.parametrize(("height", "hides"), [(0.95, False), (1.05, True)])
def test_a_screen_must_be_as_tall_as_a_crouching_person(height: float, hides: bool) -> None:
    assert classify((solid(height, 3.0),)).is_occlusion is hides


@pytest.mark.parametrize(("length", "hides"), [(0.8, False), (1.2, True)])
def test_a_screen_must_be_long_enough_to_hide_a_person(length: float, hides: bool) -> None:
    assert classify((solid(2.0, length, width=0.3),)).is_occlusion is hides


def test_a_slab_high_in_the_air_hides_nothing_behind_it() -> None:
    # the space beneath is open to the side; narrow, so no cover from above either
    assert not classify((solid(0.4, 5.0, width=0.5, base=2.0),)).is_occlusion


@pytest.mark.parametrize(
    ("kind", "height", "expected_kind", "label"),
    [
        ("building", 3.0, OccluderKind.BUILDING, E),
        ("tank", 6.0, OccluderKind.TANK, E),
        ("crane", 40.0, OccluderKind.CRANE, E),
        ("material", 1.2, OccluderKind.STACK, E),
        ("material", 0.6, OccluderKind.STACK, None),
        (None, None, OccluderKind.STRUCTURE, E),
    ],
)
def test_mission_structures_are_labelled_by_the_same_rules(
    kind, height, expected_kind, label
) -> None:  # type: ignore[no-untyped-def]
    okind, parts = structure(box(0, 0, 9, 6), kind=kind, height_m=height, rng=rng())
    assert okind is expected_kind
    assert classify(parts).label is label
