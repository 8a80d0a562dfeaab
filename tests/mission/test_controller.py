"""The controller's table: every transition, guard and fault path, without sockets."""

from __future__ import annotations

import pytest

from coglance.mission.controller import (
    FINAL_STATES,
    GUARDS,
    TRANSITIONS,
    Situation,
    State,
    Trigger,
    new_machine,
)
from coglance.mission.machine import InvalidTransition, Machine, Transition

READY = Situation(
    drone_healthy=True, ground_reachable=True, robots_inside_fence=True, fence_verified=True
)


def walk(*steps: tuple[Trigger, Situation]) -> Machine:
    m = new_machine()
    for trig, sit in steps:
        m.fire(trig, sit)
    return m


def test_the_nominal_mission_reads_as_the_table() -> None:
    m = walk(
        (Trigger.PREFLIGHT_PASSED, READY),
        (Trigger.SURVEY_DONE, Situation(frames_taken=36)),
        (Trigger.PERCEIVED, Situation()),
        (Trigger.PLANNED, Situation(tasks_planned=12)),
        (Trigger.DISPATCHED, Situation(aerial_mission_verified=True, ground_route_accepted=True)),
        (Trigger.REPLAN_NEEDED, Situation()),
        (Trigger.REPLANNED, Situation()),
        (Trigger.WORK_DONE, Situation(open_tasks=0, open_requests=0)),
        (Trigger.LANDED, Situation(drone_landed=True)),
    )
    assert m.state is State.COMPLETE and m.done
    assert [h[2] for h in m.history] == [
        State.SURVEY,
        State.PERCEIVE,
        State.PLAN,
        State.DISPATCH,
        State.EXECUTE,
        State.REPLAN,
        State.EXECUTE,
        State.RETURN,
        State.COMPLETE,
    ]


@pytest.mark.parametrize(
    "missing",
    ["drone_healthy", "robots_inside_fence", "fence_verified"],
)
def test_preflight_needs_every_check(missing: str) -> None:
    sit = Situation(**{**READY.__dict__, missing: False})
    m = new_machine()
    with pytest.raises(InvalidTransition, match="guard preflight_ok not met"):
        m.fire(Trigger.PREFLIGHT_PASSED, sit)
    assert m.state is State.PREFLIGHT  # a refused trigger changes nothing


def test_a_degraded_ground_link_still_lets_the_drone_fly() -> None:
    sit = Situation(
        drone_healthy=True,
        ground_reachable=False,
        ground_degraded=True,
        robots_inside_fence=True,
        fence_verified=True,
    )
    m = new_machine()
    m.fire(Trigger.PREFLIGHT_PASSED, sit)
    assert m.state is State.SURVEY


def test_nothing_found_goes_straight_home() -> None:
    m = walk(
        (Trigger.PREFLIGHT_PASSED, READY),
        (Trigger.SURVEY_DONE, Situation(frames_taken=4)),
        (Trigger.PERCEIVED, Situation()),
        (Trigger.PLANNED, Situation(tasks_planned=0)),
    )
    assert m.state is State.RETURN


def test_work_is_not_done_while_requests_are_open() -> None:
    m = walk(
        (Trigger.PREFLIGHT_PASSED, READY),
        (Trigger.SURVEY_DONE, Situation(frames_taken=1)),
        (Trigger.PERCEIVED, Situation()),
        (Trigger.PLANNED, Situation(tasks_planned=1)),
        (Trigger.DISPATCHED, Situation(aerial_mission_verified=True, ground_route_accepted=True)),
    )
    with pytest.raises(InvalidTransition, match="no_open_work"):
        m.fire(Trigger.WORK_DONE, Situation(open_tasks=0, open_requests=1))
    assert m.state is State.EXECUTE


@pytest.mark.parametrize(
    "fault", [Trigger.DRONE_LOST, Trigger.FENCE_BREACH, Trigger.OPERATOR_STOP, Trigger.FATAL]
)
@pytest.mark.parametrize(
    "at", [State.PREFLIGHT, State.SURVEY, State.EXECUTE, State.REPLAN, State.RETURN]
)
def test_every_fault_from_every_live_state_aborts(fault: Trigger, at: State) -> None:
    m = new_machine()
    m.state = at
    m.fire(fault, Situation())
    assert m.state is State.ABORT and m.done
    with pytest.raises(InvalidTransition):
        m.fire(Trigger.OPERATOR_STOP, Situation())  # nothing leaves a final state


def test_a_lost_ground_robot_is_a_replan_not_a_crash() -> None:
    m = new_machine()
    m.state = State.EXECUTE
    m.fire(Trigger.GROUND_LOST, Situation())
    assert m.state is State.REPLAN


def test_the_table_names_only_known_guards_and_states() -> None:
    assert {t.guard for t in TRANSITIONS if t.guard} <= set(GUARDS)
    reachable = {t.target for t in TRANSITIONS}
    assert set(FINAL_STATES) <= reachable
    with pytest.raises(ValueError, match="unknown guards"):
        Machine(
            [
                Transition(
                    source=State.PLAN, trigger=Trigger.PLANNED, target=State.RETURN, guard="nope"
                )
            ],
            initial=State.PLAN,
            final=(),
            guards={},
        )
