"""Co-GLANCE: an onboard mission planner for a PX4 multicopter and a quadruped.

The documented API, for scripts and for the companion computer's own code::

    import coglance

    spec = coglance.load_mission("missions/construction-site")
    result = coglance.run_mission(spec, coglance.RunOptions(speedup=20))
    print(result.final_state, result.summary.mission_time_s, result.score)

Loading a mission, running it (on the embedded simulation or real robots), planning
with the heterogeneous VRP, calibrating the two-stage uncertainty scheme, and the
result, event and error types. Everything else lives in the subpackages
(``coglance.mission``, ``coglance.fleet``, ``coglance.perception``, ``coglance.uq``,
``coglance.sim``), which are the reference for the rest. Names are loaded on first
use, so ``import coglance`` (and its error tree) stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

from coglance.errors import (
    CalibrationError,
    CoGlanceError,
    GeofenceViolation,
    LinkError,
    LinkTimeout,
    MissionFileError,
    PerceptionError,
    PlanningError,
    SimulationError,
    UploadRejected,
)

__version__ = "0.1.0"

#: public name -> (module, attribute), imported on first use
_LAZY: dict[str, tuple[str, str]] = {
    # missions
    "MissionSpec": ("coglance.mission.spec", "MissionSpec"),
    "load_mission": ("coglance.mission.spec", "load_mission"),
    # running one
    "RunOptions": ("coglance.mission.session", "RunOptions"),
    "RunResult": ("coglance.mission.session", "RunResult"),
    "System": ("coglance.mission.session", "System"),
    "run_mission": ("coglance.mission.session", "run_mission"),
    "RunParams": ("coglance.mission.runner", "RunParams"),
    "RunSummary": ("coglance.mission.runner", "RunSummary"),
    "RunScore": ("coglance.mission.scoring", "RunScore"),
    "State": ("coglance.mission.controller", "State"),
    "read_events": ("coglance.mission.events", "read_events"),
    # planning
    "Plan": ("coglance.fleet.routing", "Plan"),
    "Problem": ("coglance.fleet.routing", "Problem"),
    "RobotProgress": ("coglance.fleet.routing", "RobotProgress"),
    "SolveParams": ("coglance.fleet.routing", "SolveParams"),
    "solve": ("coglance.fleet.routing", "solve"),
    "replan": ("coglance.fleet.routing", "replan"),
    "Robot": ("coglance.fleet.tasks", "Robot"),
    "RobotKind": ("coglance.fleet.tasks", "RobotKind"),
    "Task": ("coglance.fleet.tasks", "Task"),
    "build_tasks": ("coglance.fleet.tasks", "build_tasks"),
    # uncertainty
    "calibrate": ("coglance.uq", "calibrate"),
    "load_calibration": ("coglance.uq", "load"),
    "Certified": ("coglance.uq", "Certified"),
    "Abstained": ("coglance.uq", "Abstained"),
}

__all__ = [
    "Abstained",
    "CalibrationError",
    "Certified",
    "CoGlanceError",
    "GeofenceViolation",
    "LinkError",
    "LinkTimeout",
    "MissionFileError",
    "MissionSpec",
    "PerceptionError",
    "Plan",
    "PlanningError",
    "Problem",
    "Robot",
    "RobotKind",
    "RobotProgress",
    "RunOptions",
    "RunParams",
    "RunResult",
    "RunScore",
    "RunSummary",
    "SimulationError",
    "SolveParams",
    "State",
    "System",
    "Task",
    "UploadRejected",
    "__version__",
    "build_tasks",
    "calibrate",
    "load_calibration",
    "load_mission",
    "read_events",
    "replan",
    "run_mission",
    "solve",
]


def __getattr__(name: str) -> Any:
    target = _LAZY.get(name)
    if target is None:
        raise AttributeError(f"module 'coglance' has no attribute {name!r}")
    value = getattr(importlib.import_module(target[0]), target[1])
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
