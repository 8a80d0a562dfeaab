"""The settings of a run and what it returns (:class:`RunParams`, :class:`RunSummary`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from coglance.fleet.ground import GroundRoute
from coglance.fleet.mavlink_mission import AerialMission
from coglance.fleet.routing import Plan
from coglance.mission.controller import State
from coglance.mission.knowledge import Knowledge
from coglance.mission.spec import MissionSpec
from coglance.mission.survey import SurveyParams
from coglance.mission.taskbook import Visit

__all__ = ["RunParams", "RunRecord", "RunSummary"]


@dataclass(frozen=True, kw_only=True)
class RunParams:
    """Timeouts and policies of a run (wall seconds unless ``_mission_s``).

    ``drone_timeout_s``: no drone telemetry this long is a lost link (abort);
    ``ground_retry_s``: the ground agent unreachable this long (after the link's own
    retries) gives its ``either`` tasks to the drone and the rest up; ``max_mission_s``:
    mission time after which the run returns with what is left; ``replan_interval_mission_s``:
    least mission time between two re-plans (changes are batched); ``poll_s``: between
    two looks at the robots; ``makespan_weight_per_s``, ``solve_time_limit_s``: the
    planner's; ``fence_margin_m``: a drone this far outside the fence is a breach;
    ``drone_waypoint_margin_m``: the drone's waypoints and paths stay this far inside
    (a multicopter cuts and overshoots corners); ``request_looks``,
    ``request_look_interval_mission_s``: frames at a request's viewpoint;
    ``battery_reserve``: share of the drone's endurance kept for the return;
    ``offload_planning``: solve in a worker thread (``False`` on virtual time).
    """

    survey: SurveyParams = field(default_factory=SurveyParams)
    drone_timeout_s: float = 4.0
    ground_retry_s: float = 6.0
    max_mission_s: float = 3600.0
    replan_interval_mission_s: float = 5.0
    poll_s: float = 0.02
    makespan_weight_per_s: float = 2.0
    solve_time_limit_s: float = 1.0
    fence_margin_m: float = 0.5
    drone_waypoint_margin_m: float = 3.0
    request_looks: int = 3
    request_look_interval_mission_s: float = 1.0
    battery_reserve: float = 0.25
    seed: int = 0
    offload_planning: bool = True


@dataclass(kw_only=True)
class RunSummary:
    """What happened, for the report and the tests (the event log has it all too)."""

    final_state: State
    reason: str
    plans: list[Plan] = field(default_factory=list)
    visits: list[Visit] = field(default_factory=list)
    replans: list[dict[str, Any]] = field(default_factory=list)
    perception_ms: list[float] = field(default_factory=list)
    plan_latency_ms: list[float] = field(default_factory=list)
    drone_track: list[tuple[float, float, float]] = field(default_factory=list)
    ground_track: list[tuple[float, float, float]] = field(default_factory=list)
    aerial_missions: list[AerialMission] = field(default_factory=list)
    ground_routes: list[GroundRoute] = field(default_factory=list)
    unresolved_tasks: list[str] = field(default_factory=list)
    ground_degraded: bool = False
    mission_time_s: float = 0.0
    #: Sweep viewpoints the drone flew more than once, and viewpoints of tasks it
    #: served that it never flew (both 0 when every replacement continued as intended).
    reflown_viewpoints: int = 0
    skipped_viewpoints: int = 0


@dataclass(frozen=True, kw_only=True)
class RunRecord:
    """A finished run, as the report and the scoring read it: the mission, what the
    runner did (:class:`RunSummary`), what the team came to know, the clock's speed-up."""

    spec: MissionSpec
    summary: RunSummary
    knowledge: Knowledge
    speedup: float
