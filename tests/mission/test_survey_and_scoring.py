"""The survey pattern, the decision certifiers, the scoring and the event log."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shapely.geometry import box

from coglance import uq
from coglance.errors import CoGlanceError
from coglance.fleet.mavlink_mission import ItemRole, MavCmd, validate_mission
from coglance.labels import PlatformLabel
from coglance.mission.decisions import (
    ArgmaxCertifier,
    DecisionKind,
    ExactCertifier,
    TwoStageCertifier,
)
from coglance.mission.events import EventLog, read_events
from coglance.mission.scoring import (
    PlannedOcclusion,
    TruthObject,
    TruthOcclusion,
    TruthPerson,
    score_run,
)
from coglance.mission.spec import load_mission
from coglance.mission.survey import SURVEY_TASK, SurveyParams, survey_mission, survey_points
from tests.conftest import MISSIONS


def test_the_survey_covers_the_site_inside_the_fence_and_validates() -> None:
    spec = load_mission(MISSIONS / "construction-site")
    uav = spec.aerial[0]
    params = SurveyParams()
    pts = survey_points(spec.geofence, uav.start_en, params)
    assert 4 <= len(pts) <= params.max_points
    assert all(spec.geofence.distance_to_boundary(p) >= params.margin_m - 1e-6 for p in pts)
    m = survey_mission(spec.geofence, spec.frame, start_en=uav.start_en, alt_m=10.0, params=params)
    validate_mission(m, fence=spec.geofence, frame=spec.frame)
    assert m[0].command == MavCmd.NAV_TAKEOFF and m.items[-1].role is ItemRole.LOITER
    views = [it for it in m.items if it.task_id == SURVEY_TASK]
    assert len(views) == len(pts) * len(params.yaws_deg)
    assert [it.viewpoint_index for it in views] == list(range(len(views)))
    assert {it.param4 for it in views} == set(params.yaws_deg)
    assert all(it.command != MavCmd.CONDITION_YAW for it in m.items)


def test_the_survey_starts_from_the_end_nearest_the_drone() -> None:
    spec = load_mission(MISSIONS / "construction-site")
    for start in [(-30.0, -25.0), (40.0, 30.0)]:
        pts = survey_points(spec.geofence, start, SurveyParams())
        assert np.hypot(*np.subtract(pts[0], start)) <= np.hypot(*np.subtract(pts[-1], start))


def test_certifiers() -> None:
    rng = np.random.default_rng(0)
    n = 3000
    labels = rng.integers(0, 3, n)
    logits = rng.normal(0, 1, (n, 3))
    logits[np.arange(n), labels] += 1.2
    probs = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    model = uq.calibrate(
        probs, labels, alpha=0.15, delta=0.1, class_names=["ground", "either", "both"]
    )
    cert = TwoStageCertifier(model)
    confident = cert.decide([0.98, 0.01, 0.01])
    assert confident.kind is DecisionKind.CERTIFIED and confident.label == "ground"
    assert confident.guarantee["alpha"] == 0.15
    unsure = cert.decide([0.4, 0.35, 0.25])
    assert unsure.kind is DecisionKind.ABSTAINED and unsure.label is None
    assert unsure.top_label == "ground" and len(unsure.prediction_set) >= 2
    raw = ArgmaxCertifier(("ground", "either", "both")).decide([0.4, 0.35, 0.25])
    assert raw.kind is DecisionKind.RAW and raw.label == "ground"
    assert ExactCertifier(("a", "b")).decide([0, 1]).confidence == 1.0


def test_a_certifier_calibrated_on_objectness_uses_the_models_objectness() -> None:
    rng = np.random.default_rng(1)
    n = 3000
    labels = rng.integers(0, 3, n)
    logits = rng.normal(0, 1, (n, 3))
    logits[np.arange(n), labels] += 3.0
    probs = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    real = rng.random(n) < 0.7  # the rest are false positives with low objectness
    obj = np.where(real, rng.uniform(0.7, 1.0, n), rng.uniform(0.2, 0.6, n))
    y = np.where(real, labels, -1)
    ok = real & (probs.argmax(1) == labels)
    model = uq.calibrate(
        probs,
        y,
        ok,
        alpha=0.15,
        delta=0.1,
        class_names=["ground", "either", "both"],
        objectness=obj,
    )
    cert = TwoStageCertifier(model)
    peaked = [0.98, 0.01, 0.01]
    assert cert.decide(peaked, 0.95).kind is DecisionKind.CERTIFIED
    assert cert.decide(peaked, 0.3).kind is DecisionKind.ABSTAINED
    with pytest.raises(CoGlanceError, match="objectness"):
        cert.decide(peaked)


def test_scoring_counts_detected_allocated_resolved_and_people() -> None:
    truth = [
        TruthOcclusion(occlusion_id="t1", footprint=box(0, 0, 4, 4), label=PlatformLabel.GROUND),
        TruthOcclusion(occlusion_id="t2", footprint=box(10, 0, 14, 4), label=PlatformLabel.BOTH),
        TruthOcclusion(occlusion_id="t3", footprint=box(20, 0, 24, 4), label=PlatformLabel.EITHER),
        TruthOcclusion(occlusion_id="t4", footprint=box(30, 0, 34, 4), label=PlatformLabel.EITHER),
    ]
    planned = [
        # right label, but only the drone went: a ground occlusion stays unresolved
        PlannedOcclusion(
            occlusion_id="o1",
            footprint=box(0.5, 0, 4.5, 4),
            label=PlatformLabel.GROUND,
            visited_by=frozenset({"aerial"}),
        ),
        # abstained → both dispatched: agrees with "both", and both visited
        PlannedOcclusion(
            occlusion_id="o2",
            footprint=box(10, 1, 14, 5),
            label=None,
            visited_by=frozenset({"aerial", "ground"}),
        ),
        # wrong label (ground for an either), visited by the ground robot: resolved anyway
        PlannedOcclusion(
            occlusion_id="o3",
            footprint=box(20, 0, 24, 4),
            label=PlatformLabel.GROUND,
            visited_by=frozenset({"ground"}),
        ),
        PlannedOcclusion(
            occlusion_id="o9",
            footprint=box(50, 50, 52, 52),
            label=PlatformLabel.EITHER,
            visited_by=frozenset({"aerial"}),
        ),
    ]
    people = [
        TruthPerson(person_id="p1", point_en=(1, 1)),
        TruthPerson(person_id="p2", point_en=(30, 30)),
    ]
    s = score_run(truth, planned, people, [(1.5, 1.2), (40, 40)])
    assert (s.detected, s.allocated, s.resolved) == (3, 2, 2)
    assert s.people_found == 1 and s.false_finds == 1 and s.tracks_unmatched == 1
    assert s.per_label["either"] == {"total": 2, "detected": 1, "allocated": 0, "resolved": 1}


def test_a_find_is_put_on_the_nearest_person_or_object_not_just_near_a_person() -> None:
    people = [
        TruthPerson(person_id="hidden", point_en=(0.0, 0.0)),  # inside a thicket
        TruthPerson(person_id="open", point_en=(20.0, 0.0)),
    ]
    others = [
        TruthObject(object_id="rock", point_en=(2.0, 0.5), kind="rock"),
        TruthObject(object_id="sign", point_en=(21.5, 0.0), kind="sign"),
        # a long barrier: its outline, not its centre, is where a detector fires
        TruthObject(
            object_id="barrier",
            point_en=(40.0, 5.0),
            kind="barrier",
            footprint=box(30.0, 4.8, 50.0, 5.2),
        ),
    ]
    finds = [
        (2.1, 0.4),  # on the rock, 2.2 m from the hidden person
        (20.3, 0.0),  # on the open person, the sign 1.2 m away
        (31.0, 5.5),  # beside the barrier's end, 9 m from its centre
        (60.0, 60.0),  # on nothing
    ]
    s = score_run([], [], people, finds, others=others)
    assert s.find_objects == ("rock", "open", "barrier", None)
    assert s.people_found == 1 and s.false_finds == 3
    assert s.false_finds_near_people == 1  # the rock find: a radius rule called it found
    # without the objects, the old rule: anything within the radius of a person finds them
    old = score_run([], [], people, finds)
    assert old.people_found == 2 and old.false_finds == 2 and old.false_finds_near_people == 0
    d = s.as_dict()
    assert d["find_objects"] == ["rock", "open", "barrier", None]
    assert d["false_finds_near_people"] == 1


def test_event_log_lines_are_json_flushed_in_order(tmp_path) -> None:
    t = iter([0.0, 1.5, 2.25])
    log = EventLog(tmp_path / "events.jsonl", clock=lambda: next(t))
    log.emit("transition", source="plan", target="dispatch")
    log.emit("plan", routes={"uav": ("a", "b")}, cost=float("nan"), label=PlatformLabel.BOTH)
    # readable before close: every line is flushed as it is written
    lines = (tmp_path / "events.jsonl").read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[1])["cost"] is None
    log.emit("run_end")
    log.close()
    ev = list(read_events(tmp_path / "events.jsonl"))
    assert [e["seq"] for e in ev] == [0, 1, 2] and [e["t_s"] for e in ev] == [0.0, 1.5, 2.25]
    assert ev[1]["routes"] == {"uav": ["a", "b"]} and ev[1]["label"] == "both"
    with pytest.raises(RuntimeError, match="closed"):
        log.emit("late")
