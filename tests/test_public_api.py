"""The public face: ``import coglance`` and nothing else.

The names below are the documented API; changing them is a decision, so this list is
pinned here. ``import coglance`` must stay light (no MAVSDK, onnxruntime or torch
until a name that needs them is used), and a mission can be scripted through it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

import coglance

PUBLIC = [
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


def test_the_public_names_are_pinned_and_all_resolve() -> None:
    assert sorted(coglance.__all__) == sorted(PUBLIC)
    for name in coglance.__all__:
        assert getattr(coglance, name) is not None, name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = coglance.nope  # type: ignore[attr-defined]


def test_importing_the_package_loads_no_robot_or_model_runtime() -> None:
    code = (
        "import sys, coglance, coglance.errors; "
        "print([m for m in ('mavsdk', 'onnxruntime', 'torch', 'coglance.mission', "
        "'coglance.fleet', 'coglance.sim') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


SCRIPT = textwrap.dedent(
    """
    import json, sys
    import coglance

    spec = coglance.load_mission(sys.argv[1])
    opts = coglance.RunOptions(
        speedup=25.0, run_dir=sys.argv[2], params=coglance.RunParams(max_mission_s=60.0)
    )
    res = coglance.run_mission(spec, opts)
    assert isinstance(res.summary, coglance.RunSummary)
    assert isinstance(res.score, coglance.RunScore)
    events = list(coglance.read_events(res.run_dir / "events.jsonl"))
    print(json.dumps({
        "state": res.final_state.value,
        "is_complete": res.final_state is coglance.State.COMPLETE,
        "mission_s": res.summary.mission_time_s,
        "plans": len(res.summary.plans),
        "occlusions": res.score.total,
        "events": len(events),
    }))
    """
)


@pytest.mark.slow
def test_a_script_using_only_import_coglance_runs_a_mission(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from tests.conftest import MISSIONS

    script = tmp_path / "fly.py"
    script.write_text(SCRIPT)
    proc = subprocess.run(
        [sys.executable, str(script), str(MISSIONS / "construction-site"), str(tmp_path / "run")],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["state"] == "complete" and out["is_complete"]
    assert out["plans"] >= 1 and out["occlusions"] > 0 and out["events"] > 100
    assert out["mission_s"] > 60.0  # the survey, then at most 60 s of execution, then home
