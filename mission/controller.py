"""The mission controller's states, triggers and guards, as one table.

::

    PREFLIGHT ─preflight_passed─► SURVEY ─survey_done─► PERCEIVE ─perceived─► PLAN
    PLAN ─planned[has_tasks]─► DISPATCH ─dispatched─► EXECUTE
    PLAN ─planned[no_tasks]──► RETURN
    EXECUTE ─replan_needed─► REPLAN ─replanned─► EXECUTE     (requests, new occlusions,
    EXECUTE ─ground_lost───► REPLAN                            a lost ground robot)
    EXECUTE ─work_done[no_open_work]─► RETURN ─landed─► COMPLETE
    any ─drone_lost | fence_breach | operator_stop | fatal─► ABORT

Guards are named predicates over a :class:`Situation` snapshot that the runner builds
from what it knows (links, plan, progress); nothing here touches a socket or a clock.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from coglance.mission.machine import Machine, Transition

__all__ = [
    "FINAL_STATES",
    "GUARDS",
    "TRANSITIONS",
    "Abort",
    "Situation",
    "State",
    "Trigger",
    "new_machine",
]


class State(enum.Enum):
    PREFLIGHT = "preflight"
    SURVEY = "survey"
    PERCEIVE = "perceive"
    PLAN = "plan"
    DISPATCH = "dispatch"
    EXECUTE = "execute"
    REPLAN = "replan"
    RETURN = "return"
    COMPLETE = "complete"
    ABORT = "abort"


class Trigger(enum.Enum):
    PREFLIGHT_PASSED = "preflight_passed"
    SURVEY_DONE = "survey_done"
    PERCEIVED = "perceived"
    PLANNED = "planned"
    DISPATCHED = "dispatched"
    REPLAN_NEEDED = "replan_needed"
    GROUND_LOST = "ground_lost"
    REPLANNED = "replanned"
    WORK_DONE = "work_done"
    LANDED = "landed"
    DRONE_LOST = "drone_lost"
    FENCE_BREACH = "fence_breach"
    OPERATOR_STOP = "operator_stop"
    FATAL = "fatal"


class Abort(Exception):
    """Leave the state flow for ABORT through ``trigger`` (raised by the runner's checks)."""

    def __init__(self, trigger: Trigger, reason: str) -> None:
        self.trigger = trigger
        self.reason = reason
        super().__init__(reason)


@dataclass(frozen=True, kw_only=True)
class Situation:
    """What the runner knows when it fires a trigger (all plain values)."""

    drone_healthy: bool = False
    ground_reachable: bool = False
    robots_inside_fence: bool = False
    fence_verified: bool = False
    frames_taken: int = 0
    tasks_planned: int = 0
    aerial_mission_verified: bool = False
    ground_route_accepted: bool = False
    ground_degraded: bool = False
    open_tasks: int = 0
    open_requests: int = 0
    drone_landed: bool = False


def preflight_ok(s: Situation) -> bool:
    """Links healthy (the ground one may be degraded), robots in the fence, fence read back."""
    return (
        s.drone_healthy
        and (s.ground_reachable or s.ground_degraded)
        and s.robots_inside_fence
        and s.fence_verified
    )


def has_frames(s: Situation) -> bool:
    return s.frames_taken > 0


def has_tasks(s: Situation) -> bool:
    return s.tasks_planned > 0


def no_tasks(s: Situation) -> bool:
    return s.tasks_planned == 0


def dispatch_ok(s: Situation) -> bool:
    """The drone's mission verified on the vehicle, and the ground route accepted
    (or the ground robot given up on, its tasks re-planned)."""
    return s.aerial_mission_verified and (s.ground_route_accepted or s.ground_degraded)


def no_open_work(s: Situation) -> bool:
    return s.open_tasks == 0 and s.open_requests == 0


def drone_landed(s: Situation) -> bool:
    return s.drone_landed


GUARDS = {
    "preflight_ok": preflight_ok,
    "has_frames": has_frames,
    "has_tasks": has_tasks,
    "no_tasks": no_tasks,
    "dispatch_ok": dispatch_ok,
    "no_open_work": no_open_work,
    "drone_landed": drone_landed,
}

_T = Transition
TRANSITIONS: tuple[Transition[State, Trigger], ...] = (
    _T(
        source=State.PREFLIGHT,
        trigger=Trigger.PREFLIGHT_PASSED,
        target=State.SURVEY,
        guard="preflight_ok",
    ),
    _T(source=State.SURVEY, trigger=Trigger.SURVEY_DONE, target=State.PERCEIVE, guard="has_frames"),
    _T(source=State.PERCEIVE, trigger=Trigger.PERCEIVED, target=State.PLAN),
    _T(source=State.PLAN, trigger=Trigger.PLANNED, target=State.DISPATCH, guard="has_tasks"),
    _T(source=State.PLAN, trigger=Trigger.PLANNED, target=State.RETURN, guard="no_tasks"),
    _T(
        source=State.DISPATCH, trigger=Trigger.DISPATCHED, target=State.EXECUTE, guard="dispatch_ok"
    ),
    _T(source=State.DISPATCH, trigger=Trigger.GROUND_LOST, target=State.PLAN),
    _T(source=State.EXECUTE, trigger=Trigger.REPLAN_NEEDED, target=State.REPLAN),
    _T(source=State.EXECUTE, trigger=Trigger.GROUND_LOST, target=State.REPLAN),
    _T(source=State.REPLAN, trigger=Trigger.REPLANNED, target=State.EXECUTE),
    _T(source=State.REPLAN, trigger=Trigger.GROUND_LOST, target=State.REPLAN),
    _T(source=State.EXECUTE, trigger=Trigger.WORK_DONE, target=State.RETURN, guard="no_open_work"),
    _T(source=State.RETURN, trigger=Trigger.LANDED, target=State.COMPLETE, guard="drone_landed"),
    _T(source=None, trigger=Trigger.DRONE_LOST, target=State.ABORT),
    _T(source=None, trigger=Trigger.FENCE_BREACH, target=State.ABORT),
    _T(source=None, trigger=Trigger.OPERATOR_STOP, target=State.ABORT),
    _T(source=None, trigger=Trigger.FATAL, target=State.ABORT),
)

FINAL_STATES = (State.COMPLETE, State.ABORT)


def new_machine() -> Machine[State, Trigger]:
    """A fresh controller machine in PREFLIGHT."""
    return Machine(TRANSITIONS, initial=State.PREFLIGHT, final=FINAL_STATES, guards=GUARDS)
