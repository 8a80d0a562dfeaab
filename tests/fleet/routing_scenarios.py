"""Tiny named planning scenarios shared by the planning tests (ENU metres)."""

from __future__ import annotations

import numpy as np
from shapely.geometry import Polygon, box

from coglance.fleet.geo import Geofence, Obstacle, Obstacles
from coglance.fleet.routing import Problem, Site
from coglance.fleet.tasks import OcclusionTarget, Robot, RobotKind, build_tasks
from coglance.labels import PlatformLabel

__all__ = [
    "drone",
    "open_field",
    "quadruped",
    "random_problem",
    "square",
    "walled_yard",
]


def square(cx: float, cy: float, half: float = 1.0) -> Polygon:
    return box(cx - half, cy - half, cx + half, cy + half)


def drone(**kw) -> Robot:
    base = {
        "robot_id": "uav",
        "kind": RobotKind.AERIAL,
        "position_en": (5.0, 5.0),
        "speed_m_s": 5.0,
        "sweep_radius_m": 4.0,
        "sweep_alt_m": 10.0,
        "hold_s": 1.0,
    }
    return Robot(**{**base, **kw})


def quadruped(**kw) -> Robot:
    base = {
        "robot_id": "spot",
        "kind": RobotKind.GROUND,
        "position_en": (5.0, 6.0),
        "speed_m_s": 1.2,
        "standoff_m": 2.0,
        "body_radius_m": 0.5,
        "hold_s": 2.0,
    }
    return Robot(**{**base, **kw})


def open_field(size: float = 100.0, *, max_alt_m: float | None = 40.0) -> Site:
    """A square fence, nothing in it."""
    return Site(fence=Geofence(inclusion_polygons=(box(0, 0, size, size),), max_alt_m=max_alt_m))


def walled_yard() -> Site:
    """60 x 40 m yard; a wall from the south fence to y = 30 at x = 30 (walk around its
    north end); an exclusion zone (x 40-50, y 10-25) the drone must fly around."""
    fence = Geofence(
        inclusion_polygons=(box(0, 0, 60, 40),),
        exclusion_polygons=(box(40, 10, 50, 25),),
        max_alt_m=40.0,
    )
    wall = Obstacle(obstacle_id="wall", polygon=box(29.5, 0, 30.5, 30), height_m=3.0, kind="wall")
    return Site(fence=fence, obstacles=Obstacles(items=(wall,)))


def random_problem(
    seed: int,
    n_nodes: int,
    *,
    site: Site | None = None,
    robots: tuple[Robot, ...] | None = None,
    abstain_p: float = 0.1,
) -> Problem:
    """Random occlusions (2 m squares) in the open field with the paper's label mix;
    ``n_nodes`` routing nodes (a ``both`` or abstained occlusion makes two)."""
    rng = np.random.default_rng(seed)
    site = site or open_field(60.0)
    lo_e, lo_n, hi_e, hi_n = site.fence.bounds
    occ: list[OcclusionTarget] = []
    nodes = 0
    labels = [PlatformLabel.EITHER, PlatformLabel.GROUND, PlatformLabel.BOTH]
    while nodes < n_nodes:
        c = rng.uniform((lo_e + 6, lo_n + 6), (hi_e - 6, hi_n - 6))
        label: PlatformLabel | None = labels[int(rng.choice(3, p=[0.547, 0.322, 0.131]))]
        if rng.random() < abstain_p:
            label = None
        if label in (PlatformLabel.BOTH, None) and nodes + 2 > n_nodes:
            label = PlatformLabel.EITHER
        occ.append(
            OcclusionTarget(
                occlusion_id=str(len(occ)),
                footprint=square(float(c[0]), float(c[1])),
                label=label,
                prediction_set=frozenset(labels) if label is None else frozenset(),
            )
        )
        nodes += 2 if label in (PlatformLabel.BOTH, None) else 1
    return Problem(tasks=build_tasks(occ), robots=robots or (drone(), quadruped()), site=site)
