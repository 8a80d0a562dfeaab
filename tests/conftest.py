"""Shared fixtures: the example missions and small file-writing helpers."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"


def example_missions() -> list[Path]:
    return sorted(p for p in MISSIONS.iterdir() if (p / "mission.toml").is_file())


@pytest.fixture
def mission_copy(tmp_path: Path):
    """Copy an example mission into tmp_path so a test can break it."""

    def make(name: str = "construction-site") -> Path:
        dst = tmp_path / name
        shutil.copytree(MISSIONS / name, dst)
        return dst

    return make
