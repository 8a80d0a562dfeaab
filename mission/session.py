"""Assemble one run: links, cameras, models, certifiers; run it; write its directory.

Used by ``coglance run`` and ``coglance compare``. A robot whose link is ``"sim"`` (and
no ``--drone``/``--ground`` URL given) is the embedded simulator
(:mod:`mission.sim_wiring`); any other URL is a real endpoint (PX4 over MAVSDK, the
ground agent over HTTP), with frames from a configured camera source.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import enum
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coglance.errors import CalibrationError, MissionFileError, PerceptionError
from coglance.fleet.drone import MavsdkDroneLink
from coglance.fleet.ground_link import GroundLink
from coglance.labels import PLATFORM_LABELS
from coglance.mission.cameras import open_camera
from coglance.mission.controller import State
from coglance.mission.decisions import ArgmaxCertifier, Certifier, ExactCertifier, TwoStageCertifier
from coglance.mission.events import EventLog
from coglance.mission.pipeline import Pipeline
from coglance.mission.report import write_report
from coglance.mission.runner import (
    MissionClock,
    MissionRunner,
    RunParams,
    RunSummary,
    planned_occlusions,
)
from coglance.mission.scoring import RunScore, score_run
from coglance.mission.spec import MissionSpec, UqLevels

__all__ = ["RunOptions", "RunResult", "System", "run_mission"]

log = logging.getLogger(__name__)


class System(enum.Enum):
    """Which perception/decision system flies (the paper's system comparison)."""

    COGLANCE = "coglance"  # onboard models + two-stage UQ (this system)
    NO_UQ = "no-uq"  # the same models, argmax labels, no abstention
    EXPERT = "expert"  # ground-truth masks and labels (simulation only)


@dataclass(frozen=True, kw_only=True)
class RunOptions:
    """What ``coglance run`` was asked for."""

    system: System = System.COGLANCE
    #: Mission clock and embedded robots × real time; ``None``: 20 on the embedded
    #: simulated drone, 1 with a real one (whose own clock the run checks against it).
    speedup: float | None = None
    drone_url: str | None = None
    ground_url: str | None = None
    ground_token: str | None = None
    camera: str | None = None
    camera_hfov_deg: float | None = None
    camera_intrinsics: Path | None = None
    run_dir: Path | None = None
    runs_root: Path = Path("runs")
    params: RunParams = field(default_factory=RunParams)
    live: bool = True
    threads: int = 2

    def __post_init__(self) -> None:
        for name in ("run_dir", "runs_root", "camera_intrinsics"):  # a str is a path too
            value = getattr(self, name)
            if value is not None and not isinstance(value, Path):
                object.__setattr__(self, name, Path(value))


@dataclass(frozen=True, kw_only=True)
class RunResult:
    """What a run gave: its directory, the runner's typed summary, the score against the
    simulated world's truth (``None`` on real robots) and ``summary.json``'s data."""

    run_dir: Path
    summary: RunSummary
    data: dict[str, Any]
    score: RunScore | None

    @property
    def final_state(self) -> State:
        """``State.COMPLETE`` or ``State.ABORT``."""
        return self.summary.final_state

    @property
    def reason(self) -> str:
        return self.summary.reason


def _check_levels(levels: UqLevels, model: Any, task: str, path: Path) -> None:
    for name in ("alpha", "delta", "epsilon"):
        want = getattr(levels, name)
        have = getattr(model, name)
        if have is None or not math.isclose(want, have, rel_tol=0, abs_tol=1e-9):
            raise CalibrationError(
                f"{path}: the {task} calibration was made with {name} = {have}, the mission "
                f"asks for {want}; recalibrate with 'coglance calibrate … --{name} {want}' and "
                f"set [uq.{task}] artifact, or change the mission's levels"
            )


def _models(spec: MissionSpec) -> tuple[Path, Path, Path, Path]:
    """(occlusion.onnx, detector.onnx, allocation.json, detection.json)."""
    try:
        from coglance.perception.weights import default_paths
    except ImportError as exc:  # pragma: no cover - shipped with the package
        raise PerceptionError("perception.weights is missing from this installation") from exc
    need_default = None in (
        spec.models.occlusion,
        spec.models.detector,
        spec.uq.allocation.artifact,
        spec.uq.detection.artifact,
    )
    d = default_paths() if need_default else None
    return (
        spec.models.occlusion or d.occlusion_onnx,  # type: ignore[union-attr]
        spec.models.detector or d.detector_onnx,  # type: ignore[union-attr]
        spec.uq.allocation.artifact or d.allocation_calibration,  # type: ignore[union-attr]
        spec.uq.detection.artifact or d.detection_calibration,  # type: ignore[union-attr]
    )


def build_pipeline(
    spec: MissionSpec, system: System, *, sim: Any = None, threads: int = 2
) -> Pipeline:
    """The models and certifiers of one system."""
    from coglance import uq
    from coglance.perception.runtime import OcclusionSegmenter, PersonDetector

    occ_path, det_path, alloc_path, det_cal_path = _models(spec)
    detector = PersonDetector(det_path, threads=threads)
    det_names = tuple(detector.class_names)
    alloc_names = tuple(lab.value for lab in PLATFORM_LABELS)
    det_model = uq.load(det_cal_path, class_names=list(det_names))
    _check_levels(spec.uq.detection, det_model, "detection", det_cal_path)
    det_cert: Certifier = TwoStageCertifier(det_model)
    if system is System.EXPERT:
        if sim is None:
            raise MissionFileError(
                "the Expert system uses the simulated world's ground truth; it runs only on "
                "the embedded simulation (no --drone/--ground URL)"
            )
        from coglance.mission.sim_wiring import TruthOcclusions

        return Pipeline(
            occlusions=TruthOcclusions(sim.cameras),
            detections=detector,
            allocation=ExactCertifier(alloc_names),
            detection=det_cert,
        )
    segmenter = OcclusionSegmenter(occ_path, threads=threads)
    if system is System.NO_UQ:
        return Pipeline(
            occlusions=segmenter,
            detections=detector,
            allocation=ArgmaxCertifier(alloc_names),
            detection=ArgmaxCertifier(det_names),
        )
    alloc_model = uq.load(alloc_path, class_names=list(alloc_names))
    _check_levels(spec.uq.allocation, alloc_model, "allocation", alloc_path)
    return Pipeline(
        occlusions=segmenter,
        detections=detector,
        allocation=TwoStageCertifier(alloc_model),
        detection=det_cert,
    )


def new_run_dir(root: Path, spec: MissionSpec, system: System) -> Path:
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%d-%H%M%S")
    base = root / f"{stamp}-{spec.name}-{system.value}"
    d, k = base, 1
    while d.exists():
        k += 1
        d = Path(f"{base}-{k}")
    d.mkdir(parents=True)
    return d


async def _run(
    spec: MissionSpec, opts: RunOptions, run_dir: Path, on_status: Any, hook: Any
) -> RunResult:
    sim = None
    use_sim_drone = opts.drone_url is None and spec.aerial and spec.aerial[0].is_simulated
    use_sim_ground = opts.ground_url is None and spec.ground and spec.ground[0].is_simulated
    sim_camera = not use_sim_drone and opts.camera == "sim"
    speedup = opts.speedup if opts.speedup is not None else (20.0 if use_sim_drone else 1.0)
    mission_clock: list[MissionClock] = []  # the simulated quadruped walks on mission time

    def clock_for_sim() -> float:  # mission time, from the moment the mission clock starts
        return mission_clock[0]() if mission_clock else 0.0

    if use_sim_drone or use_sim_ground or sim_camera:
        from coglance.mission.sim_wiring import start_embedded

        sim = start_embedded(
            spec, speedup=speedup, drone=bool(use_sim_drone), ground=bool(use_sim_ground),
            clock=clock_for_sim,
        )  # fmt: skip
    try:
        pipeline = build_pipeline(spec, opts.system, sim=sim, threads=opts.threads)
        drone_url = sim.drone_url if use_sim_drone else (opts.drone_url or spec.aerial[0].link)
        if use_sim_drone:
            camera = sim.aerial_camera
        elif sim_camera:
            from coglance.mission.sim_wiring import TelemetryAerialCamera

            camera = TelemetryAerialCamera(sim.cameras)
        else:
            camera = open_camera(
                opts.camera,
                spec,
                hfov_deg=opts.camera_hfov_deg,
                intrinsics_json=opts.camera_intrinsics,
            )
        clock = MissionClock(speedup)
        mission_clock.append(clock)
        events = EventLog(run_dir / "events.jsonl", clock=clock)
        uav = spec.aerial[0]
        drone = MavsdkDroneLink(uav.robot_id, frame=spec.frame)
        ground = None
        if spec.ground:
            url = sim.ground_url if use_sim_ground else (opts.ground_url or spec.ground[0].link)
            token = sim.ground_token if use_sim_ground else opts.ground_token
            ground = GroundLink(url, token=token or "", frame=spec.frame)
        status = on_status
        if hook is not None:

            def status(s: dict[str, Any]) -> None:
                hook(s, sim)
                if on_status is not None:
                    on_status(s)

        runner = MissionRunner(
            spec,
            drone=drone,
            drone_url=drone_url,
            ground=ground,
            aerial_camera=camera,
            pipeline=pipeline,
            events=events,
            clock=clock,
            params=opts.params,
            on_status=status,
        )
        try:
            summary = await runner.run()
        finally:
            await drone.close()
            if ground is not None:
                await ground.aclose()
            events.close()
        score = None
        people: list[Any] = []
        if sim is not None:
            from coglance.mission.sim_wiring import world_truth

            occ, people, others = world_truth(sim.world)
            score = score_run(
                occ,
                planned_occlusions(runner.record()),
                people,
                [f.point_en for f in runner.know.ledger.people()],
                others=others,
            )
        data = write_report(runner.record(), run_dir, score=score, people=people)
        return RunResult(run_dir=run_dir, summary=summary, data=data, score=score)
    finally:
        if sim is not None:
            sim.stop()


def run_mission(
    spec: MissionSpec, opts: RunOptions, *, on_status: Any = None, hook: Any = None
) -> RunResult:
    """Run one mission to its end and write ``runs/<id>/`` (see :mod:`mission.report`).

    ``on_status`` gets the runner's status dicts (the live view); ``hook(status, sim)``
    too, with the embedded simulation (``None`` on real robots) — fault-injection tests
    use it to kill the ground agent, cut the drone's link or push it across the fence.
    """
    run_dir = opts.run_dir or new_run_dir(opts.runs_root, spec, opts.system)
    run_dir.mkdir(parents=True, exist_ok=True)
    return asyncio.run(_run(spec, opts, run_dir, on_status, hook))
