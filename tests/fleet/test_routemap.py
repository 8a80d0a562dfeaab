"""The route map figure: a PNG with every route, sweep circle and unserved mark."""

from __future__ import annotations

import pytest
from matplotlib.patches import Circle

from coglance.errors import PlanningError
from coglance.fleet.routemap import route_map_figure, save_route_map
from coglance.fleet.routing import Problem, SolveParams, solve
from coglance.fleet.tasks import OcclusionTarget, build_tasks
from coglance.labels import PlatformLabel
from tests.fleet.routing_scenarios import drone, quadruped, square, walled_yard


def a_plan():
    occs = [
        OcclusionTarget(occlusion_id="g", footprint=square(10, 30), label=PlatformLabel.GROUND),
        OcclusionTarget(occlusion_id="e", footprint=square(20, 10), label=PlatformLabel.EITHER),
        OcclusionTarget(occlusion_id="b", footprint=square(38, 32), label=PlatformLabel.BOTH),
        OcclusionTarget(occlusion_id="a", footprint=square(15, 20), label=None),
        # Deep in the exclusion zone: no sweep point (the ground robot looks from outside).
        OcclusionTarget(occlusion_id="x", footprint=square(45, 17), label=PlatformLabel.BOTH),
    ]
    problem = Problem(tasks=build_tasks(occs), robots=(drone(), quadruped()), site=walled_yard())
    return solve(problem, SolveParams(time_limit_s=None, solution_limit=100))


def test_the_route_map_is_written_as_a_png(tmp_path) -> None:
    plan = a_plan()
    out = save_route_map(plan, tmp_path / "map.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_the_route_map_draws_routes_sweeps_and_unserved_tasks() -> None:
    plan = a_plan()
    assert [u.task_id for u in plan.unserved] == ["occ-x/aerial"]
    ax = route_map_figure(plan).axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    assert any(lab.startswith("uav (") for lab in labels)
    assert any(lab.startswith("spot (") for lab in labels)
    sweeps = [p for p in ax.patches if isinstance(p, Circle) and p.get_linestyle() == ":"]
    assert len(sweeps) == len(plan.route("uav").stops)
    notes = [t.get_text() for t in ax.texts]
    assert "occ-x/aerial: no_viewpoint" in notes


def test_an_unwritable_path_is_a_planning_error(tmp_path) -> None:
    with pytest.raises(PlanningError, match="cannot write the route map"):
        save_route_map(a_plan(), tmp_path / "missing" / "map.png")
