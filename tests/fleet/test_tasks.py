"""Task building: the paper's allocation rules turn occlusions and requests into nodes."""

from __future__ import annotations

import pytest
from shapely.geometry import Polygon, box

from coglance.errors import PlanningError
from coglance.fleet.tasks import (
    ALL_KINDS,
    OcclusionTarget,
    Request,
    RequestKind,
    Robot,
    RobotKind,
    TaskOptions,
    TaskSource,
    build_tasks,
)
from coglance.labels import PlatformLabel

GROUND_ONLY = frozenset({RobotKind.GROUND})
AERIAL_ONLY = frozenset({RobotKind.AERIAL})


def occ(oid: str, label: PlatformLabel | None, **kw) -> OcclusionTarget:
    return OcclusionTarget(occlusion_id=oid, footprint=box(0, 0, 4, 2), label=label, **kw)


def test_ground_occlusion_is_one_ground_only_node() -> None:
    (t,) = build_tasks([occ("7", PlatformLabel.GROUND)])
    assert t.task_id == "occ-7" and t.reason == "occlusion:7"
    assert t.allowed_kinds == GROUND_ONLY and t.source is TaskSource.OCCLUSION
    assert t.label is PlatformLabel.GROUND and not t.abstained


def test_either_occlusion_is_one_node_any_robot() -> None:
    (t,) = build_tasks([occ("a", PlatformLabel.EITHER)])
    assert t.allowed_kinds == ALL_KINDS


@pytest.mark.parametrize("label", [PlatformLabel.BOTH, None], ids=["both", "abstained"])
def test_both_and_abstained_make_one_independent_node_per_robot_kind(label) -> None:
    tasks = build_tasks([occ("3", label)])
    assert [t.task_id for t in tasks] == ["occ-3/aerial", "occ-3/ground"]
    assert [t.allowed_kinds for t in tasks] == [AERIAL_ONLY, GROUND_ONLY]
    assert {t.reason for t in tasks} == {"occlusion:3"}
    assert all(t.abstained is (label is None) for t in tasks)


def test_centroid_defaults_to_the_footprint_centroid_and_can_be_given() -> None:
    (t,) = build_tasks([occ("c", PlatformLabel.EITHER)])
    assert t.target_en == pytest.approx((2.0, 1.0))
    (t,) = build_tasks([occ("c", PlatformLabel.EITHER, centroid_en=(1.0, 1.5))])
    assert t.target_en == (1.0, 1.5)


def test_person_detection_request_goes_to_the_ground_robot_by_default() -> None:
    (t,) = build_tasks(requests=[Request(request_id="p1", point_en=(3.0, 4.0), priority=2.0)])
    assert t.task_id == "req-p1" and t.reason == "request:p1"
    assert t.allowed_kinds == GROUND_ONLY and t.source is TaskSource.REQUEST
    assert t.priority == 2.0
    assert t.footprint.contains(t.footprint.centroid) and t.target_en == (3.0, 4.0)


def test_request_kinds_are_configurable() -> None:
    both = TaskOptions(person_request_kinds=ALL_KINDS, other_request_kinds=AERIAL_ONLY)
    reqs = [
        Request(request_id="p", point_en=(0, 0)),
        Request(request_id="o", point_en=(0, 0), kind=RequestKind.OTHER),
        Request(request_id="x", point_en=(0, 0), allowed_kinds=GROUND_ONLY),
    ]
    p, o, x = build_tasks(requests=reqs, options=both)
    assert p.allowed_kinds == ALL_KINDS
    assert o.allowed_kinds == AERIAL_ONLY
    assert x.allowed_kinds == GROUND_ONLY  # the request's own choice wins


def test_duplicate_ids_are_refused() -> None:
    with pytest.raises(PlanningError, match="occlusion id '1' appears twice"):
        build_tasks([occ("1", PlatformLabel.GROUND), occ("1", PlatformLabel.EITHER)])
    with pytest.raises(PlanningError, match="request id 'r' appears twice"):
        build_tasks(requests=[Request(request_id="r", point_en=(0, 0))] * 2)


def test_inputs_validate_themselves() -> None:
    bowtie = Polygon([(0, 0), (2, 2), (2, 0), (0, 2)])
    with pytest.raises(PlanningError, match="not a valid polygon"):
        OcclusionTarget(occlusion_id="b", footprint=bowtie, label=None)
    with pytest.raises(PlanningError, match="priority"):
        occ("p", PlatformLabel.GROUND, priority=0)
    with pytest.raises(PlanningError, match="point_en"):
        Request(request_id="r", point_en=(float("nan"), 0.0))
    with pytest.raises(PlanningError, match="allowed_kinds"):
        Request(request_id="r", point_en=(0, 0), allowed_kinds=frozenset())
    with pytest.raises(PlanningError, match="robot 'uav': speed_m_s must be > 0"):
        Robot(robot_id="uav", kind=RobotKind.AERIAL, position_en=(0, 0), speed_m_s=0)
    with pytest.raises(PlanningError, match="budget_s"):
        Robot(robot_id="g", kind=RobotKind.GROUND, position_en=(0, 0), speed_m_s=1, budget_s=-5)


def test_robot_weight_defaults_to_the_papers_ten_to_one() -> None:
    a = Robot(robot_id="a", kind=RobotKind.AERIAL, position_en=(0, 0), speed_m_s=5)
    g = Robot(robot_id="g", kind=RobotKind.GROUND, position_en=(0, 0), speed_m_s=1)
    assert (a.weight_per_m, g.weight_per_m) == (1.0, 10.0)
    g2 = Robot(robot_id="g", kind=RobotKind.GROUND, position_en=(0, 0), speed_m_s=1, cost_per_m=4)
    assert g2.weight_per_m == 4.0
