"""Fixtures for the simulated world: the example missions' worlds, small scenes."""

from __future__ import annotations

from pathlib import Path

import pytest

from coglance.mission.spec import MissionSpec, load_mission
from coglance.sim.layout import seeded_world
from coglance.sim.world import World

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.fixture(scope="session")
def construction_mission() -> MissionSpec:
    return load_mission(MISSIONS / "construction-site")


@pytest.fixture(scope="session")
def brush_mission() -> MissionSpec:
    return load_mission(MISSIONS / "brush-area")


@pytest.fixture(scope="session")
def construction_world(construction_mission: MissionSpec) -> World:
    return seeded_world(construction_mission)


@pytest.fixture(scope="session")
def brush_world(brush_mission: MissionSpec) -> World:
    return seeded_world(brush_mission)
