"""The route hand-off types validate themselves."""

from __future__ import annotations

import pytest

from coglance.errors import PlanningError
from coglance.fleet.routes import RobotRoute, Stop, Viewpoint


def vp(**kw) -> Viewpoint:
    return Viewpoint(**{"e_m": 1.0, "n_m": 2.0, "alt_m": 10.0, "yaw_deg": 90.0, **kw})


def test_yaw_is_normalised_and_hold_checked() -> None:
    assert vp(yaw_deg=-90.0).yaw_deg == 270.0
    assert vp(yaw_deg=360.0).yaw_deg == 0.0
    with pytest.raises(PlanningError, match="hold_s"):
        vp(hold_s=-1.0)
    with pytest.raises(PlanningError, match="finite"):
        vp(e_m=float("nan"))


def test_route_rejects_a_task_visited_twice_and_unknown_kinds() -> None:
    s = Stop(task_id="t1", reason="occlusion:3", target_e_m=0, target_n_m=0, viewpoints=(vp(),))
    with pytest.raises(PlanningError, match="twice"):
        RobotRoute(robot_id="uav", kind="aerial", revision=1, stops=(s, s))
    with pytest.raises(PlanningError, match="kind"):
        RobotRoute(robot_id="uav", kind="boat", revision=1, stops=(s,))
    r = RobotRoute(robot_id="spot", kind="ground", revision=2, stops=[s])
    assert r.task_ids == ("t1",) and isinstance(r.stops, tuple)


def test_stop_needs_a_viewpoint() -> None:
    with pytest.raises(PlanningError, match="no viewpoints"):
        Stop(task_id="t", reason="request:1", target_e_m=0, target_n_m=0, viewpoints=())
