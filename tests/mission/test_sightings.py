"""Finds and active-perception requests from decided detections."""

from __future__ import annotations

import math

from coglance.mission.decisions import Decision, DecisionKind
from coglance.mission.sightings import RequestStatus, SightingLedger, SightingObservation


def decision(label, top="person", pset=("person",), conf=0.9) -> Decision:
    kind = DecisionKind.CERTIFIED if label is not None else DecisionKind.ABSTAINED
    return Decision(
        kind=kind, label=label, top_label=top, prediction_set=pset, confidence=conf, guarantee={}
    )


def sight(p, d, view="aerial", robot="uav") -> SightingObservation:
    return SightingObservation(
        point_en=p,
        decision=d,
        robot_id=robot,
        view=view,
        frame_id="f",
        time_s=0.0,
        camera_en=(0.0, 0.0),
    )


def test_an_abstained_person_raises_one_request_and_a_ground_certification_resolves_it() -> None:
    led = SightingLedger()
    evs = led.observe(sight((10, 5), decision(None, pset=("person", "distractor"), conf=0.5)))
    assert [e.kind for e in evs] == ["request"]
    rid = evs[0].ref
    # the same spot seen again: no second request
    assert led.observe(sight((11, 5.5), decision(None, conf=0.55)))[0].kind == "request_seen"
    assert len(led.requests) == 1
    evs = led.observe(
        sight((10.4, 5.2), decision("person", conf=0.97), view="ground", robot="spot")
    )
    assert [e.kind for e in evs] == ["find", "resolved"]
    req = led.requests[rid]
    assert req.status is RequestStatus.FOUND and req.resolved_by.robot_id == "spot"
    assert not led.open_requests() and len(led.finds) == 1


def test_a_certified_non_person_from_the_ground_clears_a_request() -> None:
    led = SightingLedger()
    rid = led.observe(sight((0, 0), decision(None, conf=0.4)))[0].ref
    led.observe(
        sight(
            (0.5, 0), decision("distractor", top="distractor", pset=("distractor",)), view="aerial"
        )
    )
    assert led.requests[rid].open  # the drone's view does not settle it
    evs = led.observe(
        sight(
            (0.5, 0),
            decision("distractor", top="distractor", pset=("distractor",)),
            view="ground",
            robot="spot",
        )
    )
    assert evs[0].kind == "resolved" and led.requests[rid].status is RequestStatus.CLEAR


def test_visits_without_an_answer_retry_then_close_unresolved() -> None:
    led = SightingLedger(max_attempts=2)
    rid = led.observe(sight((0, 0), decision(None, conf=0.4)))[0].ref
    first = led.requests[rid].task_request_id
    ev = led.visited(rid)
    assert ev.kind == "request" and led.requests[rid].open
    assert led.requests[rid].task_request_id != first  # the re-visit is a new planner node
    ev = led.visited(rid)
    assert ev.kind == "resolved" and led.requests[rid].status is RequestStatus.UNRESOLVED
    assert led.visited(rid) is None


def test_sightings_that_cannot_be_people_are_ignored() -> None:
    led = SightingLedger()
    evs = led.observe(sight((0, 0), decision(None, top="distractor", pset=("distractor",))))
    assert evs[0].kind == "ignored" and not led.requests
    led.observe(sight((0, 0), decision("person")))
    assert led.observe(sight((1, 0), decision(None, conf=0.4)))[0].detail == "near a certified find"


def test_the_ground_robots_own_doubts_raise_no_request_but_are_kept() -> None:
    led = SightingLedger()
    evs = led.observe(sight((30, 0), decision(None, conf=0.5), view="ground", robot="spot"))
    assert [e.kind for e in evs] == ["uncertain"]
    assert not led.requests and len(led.uncertain) == 1
    # a ledger configured to take requests from both views does raise one
    both = SightingLedger(request_views=("aerial", "ground"))
    assert both.observe(sight((30, 0), decision(None), view="ground"))[0].kind == "request"


def test_a_spot_already_looked_at_is_not_requested_again() -> None:
    led = SightingLedger(max_attempts=1)
    rid = led.observe(sight((5, 5), decision(None, conf=0.5)))[0].ref
    ev = led.visited(rid)
    assert ev is not None and led.requests[rid].status is RequestStatus.UNRESOLVED
    again = led.observe(sight((5.5, 5), decision(None, conf=0.5)))
    assert [e.kind for e in again] == ["ignored"] and again[0].ref == rid
    assert len(led.requests) == 1


def test_a_sighting_whose_ground_point_is_unsure_is_recorded_and_changes_nothing() -> None:
    led = SightingLedger()  # max_position_error_m defaults to merge_radius_m (2.5 m)
    rid = led.observe(sight((0, 0), decision(None, conf=0.4)))[0].ref
    far = SightingObservation(
        point_en=(0.5, 0.0),
        decision=decision("person", conf=0.97),
        robot_id="spot",
        view="ground",
        frame_id="g1",
        time_s=1.0,
        camera_en=(0.0, -20.0),
        position_error_m=6.4,
    )
    evs = led.observe(far)
    assert [e.kind for e in evs] == ["imprecise"]
    assert "±6.4 m" in evs[0].detail and "20.0 m away" in evs[0].detail
    assert not led.finds and led.requests[rid].open and led.imprecise == [far]
    # an abstention that unsure raises no request either, and the horizon (inf) is unsure
    horizon = SightingObservation(
        point_en=(30.0, 30.0),
        decision=decision(None, conf=0.5),
        robot_id="uav",
        view="aerial",
        frame_id="a9",
        time_s=2.0,
        camera_en=(0.0, 0.0),
        position_error_m=math.inf,
    )
    assert [e.kind for e in led.observe(horizon)] == ["imprecise"]
    assert len(led.requests) == 1
    # the same person close enough to place is a find and settles the request
    near = SightingObservation(
        **{**far.__dict__, "camera_en": (0.0, -4.0), "position_error_m": 0.4}
    )
    assert [e.kind for e in led.observe(near)] == ["find", "resolved"]
    # a looser gate accepts what the default refused
    loose = SightingLedger(max_position_error_m=10.0)
    assert [e.kind for e in loose.observe(far)] == ["find"]


def distractor(conf=0.9):
    return decision("distractor", top="distractor", pset=("distractor",), conf=conf)


def test_a_find_another_view_disagrees_with_is_contested_and_the_ground_robot_settles_it() -> None:
    from coglance.mission.sightings import FindStatus

    led = SightingLedger()
    fid = led.observe(sight((10, 5), decision("person", conf=0.55)))[0].ref
    assert [f.find_id for f in led.people()] == [fid]
    # a later aerial frame certifies a distractor 1 m away: one of the two is wrong
    evs = led.observe(sight((10.8, 5.4), distractor()))
    assert [e.kind for e in evs] == ["contested", "request"]
    find, rid = led.finds[fid], evs[1].ref
    assert find.status is FindStatus.CONTESTED and not led.people()
    assert led.requests[rid].find_id == fid and led.requests[rid].open
    # the drone certifying a person there again does not settle what it disagreed on
    assert [e.kind for e in led.observe(sight((10.2, 5), decision("person")))] == ["find_seen"]
    assert led.requests[rid].open and not led.people()
    # the ground robot's certified person does: the find is confirmed and stands
    evs = led.observe(sight((10.1, 5.1), decision("person"), view="ground", robot="spot"))
    assert [e.kind for e in evs] == ["find_seen", "resolved"]
    assert find.status is FindStatus.CONFIRMED and led.people() == [find]
    assert led.requests[rid].status is RequestStatus.FOUND
    # a confirmed find is not contested again
    assert [e.kind for e in led.observe(sight((10, 5.5), distractor()))] == ["ignored"]
    assert find.status is FindStatus.CONFIRMED


def test_a_contest_raised_first_by_dissent_is_retracted_by_a_ground_non_person() -> None:
    from coglance.mission.sightings import FindStatus

    led = SightingLedger()
    # an abstention whose set excludes a person, then a person certified beside it
    assert (
        led.observe(sight((0, 0), decision(None, top="distractor", pset=("distractor",))))[0].kind
        == "ignored"
    )
    evs = led.observe(sight((1.0, 0.5), decision("person", conf=0.5)))
    assert [e.kind for e in evs] == ["find", "contested", "request"]
    fid, rid = evs[0].ref, evs[2].ref
    # the ground robot certifies a distractor there: clear, and the find is retracted
    evs = led.observe(sight((0.8, 0.3), distractor(), view="ground", robot="spot"))
    assert [e.kind for e in evs] == ["resolved"] and "clear" in evs[0].detail
    assert led.finds[fid].status is FindStatus.RETRACTED and not led.people()
    assert led.requests[rid].status is RequestStatus.CLEAR
    # far from any find, a certified distractor changes nothing
    assert [e.kind for e in led.observe(sight((30, 30), distractor()))] == ["ignored"]
    # a contest the ground robot cannot settle leaves the find contested
    led2 = SightingLedger(max_attempts=1)
    fid2 = led2.observe(sight((5, 5), decision("person")))[0].ref
    rid2 = led2.observe(sight((5.5, 5), distractor()))[1].ref
    assert led2.visited(rid2).kind == "resolved"
    assert led2.finds[fid2].status is FindStatus.CONTESTED and not led2.people()


def test_a_request_retried_after_a_look_carries_where_it_was_looked_at_from(tmp_path) -> None:
    """The second attempt's planner task avoids the side of the first look."""
    from coglance.fleet.routing_costs import TravelModel
    from coglance.fleet.viewpoints import ground_viewpoint
    from coglance.mission.events import EventLog
    from coglance.mission.knowledge import Knowledge
    from tests.fleet.routing_scenarios import quadruped, walled_yard

    site = walled_yard()
    know = Knowledge(site.fence, EventLog(tmp_path / "events.jsonl", clock=lambda: 0.0))
    led = know.ledger
    rid = led.observe(sight((15.0, 20.0), decision(None, conf=0.4)))[0].ref
    (task,) = know.tasks_for([], [rid])
    assert task.looked_from_en == ()
    robot = quadruped()
    tm = TravelModel(site)

    def view(t, start):
        return ground_viewpoint(
            t.footprint,
            t.target_en,
            robot,
            ground=tm.planner(robot),
            obstacles=site.obstacles,
            start_en=start,
            looked_from=t.looked_from_en,
        )

    first = view(task, (5.0, 20.0)).viewpoint
    led.looked(rid, first.en)
    led.looked(rid, (first.e_m + 0.1, first.n_m))  # the same stand, a second frame
    assert led.requests[rid].looked_from_en == [first.en]
    assert led.visited(rid).kind == "request"
    (retry,) = know.tasks_for([], [rid])
    assert retry.task_id != task.task_id and retry.looked_from_en == (first.en,)
    second = view(retry, first.en)  # from where the robot stands now
    assert second.fresh and math.dist(second.viewpoint.en, first.en) > 2.0
    # nothing settled it from there either: closed, saying where it was looked from
    led.looked(rid, second.viewpoint.en)
    ev = led.visited(rid)
    assert ev.kind == "resolved" and led.requests[rid].status is RequestStatus.UNRESOLVED
    d1 = math.dist(first.en, (15.0, 20.0))
    assert f"looked from 2 stands, {d1:.1f}, " in ev.detail and "no certified answer" in ev.detail
