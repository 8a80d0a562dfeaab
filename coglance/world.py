"""The simulated world's settings, shared by the mission files and the simulator.

A mission file's ``[world]`` table says which world the embedded simulation builds;
the simulator builds it. Living in the root package lets :mod:`coglance.sim` read them
without importing :mod:`coglance.mission` (the simulator sits below the controller).
:class:`WorldSource` is what a world is laid out from: a mission spec provides it.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["Scenario", "WorldSource", "WorldSpec"]


class Scenario(enum.Enum):
    """The simulated world's scenario type (the paper's two outdoor sites)."""

    CONSTRUCTION = "construction"
    BRUSH = "brush"


@dataclass(frozen=True, kw_only=True)
class WorldSpec:
    """The simulated world used when a robot's link is ``"sim"``.

    ``density`` multiplies the scenario's object counts (1.0 = its defaults);
    ``people_per_ha`` overrides its expected number of people per hectare.
    """

    scenario: Scenario
    seed: int
    density: float = 1.0
    people_per_ha: float | None = None


class _Robot(Protocol):
    @property
    def start_en(self) -> tuple[float, float]: ...


class WorldSource(Protocol):
    """What a world is laid out from (a :class:`coglance.mission.spec.MissionSpec`):
    its fence (``fleet.geo.Geofence``), its world settings, its site obstacles
    (``fleet.geo.Obstacles``) and its robots' starts (kept clear)."""

    @property
    def geofence(self) -> Any: ...
    @property
    def world(self) -> WorldSpec: ...
    @property
    def obstacles(self) -> Any: ...
    @property
    def robots(self) -> Sequence[_Robot]: ...
