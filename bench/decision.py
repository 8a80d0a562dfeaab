"""Frame-to-dispatch latency: perception + certification + plan + upload started.

A scene of about 20 occlusions from the simulated world (``--density 0.25``: 21). For
each of N rendered aerial frames the onboard models run (onnxruntime, the shipped
weights), every output is certified with the shipped calibrations and fused; then the
planner turns the tracks into a plan and the aerial route into a validated MAVLink
mission (what is handed to the link). Two decisions are timed:

* **first dispatch** — the survey's other frames already fused (not timed); then the
  frame → perception → certification → fusion → first plan of every track (first-solution
  mode, since a re-plan follows anyway) → mission items built and validated;
* **re-plan dispatch** — frame (with a new sighting) → perception → certification →
  ``fleet.routing.replan`` of the scene's plan in progress (ground truth tracks) with
  one request added → mission items built and validated.

Rendering the frame is not counted (a real camera delivers it). Prints a table with
median and p95 in milliseconds. Target: under 250 ms on this CPU.

    python bench/decision.py [--frames 30] [--threads 2]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

# bench/ holds uq.py and perception.py, named like the packages: take bench/ off the
# import path (Python puts the script's directory first) and put the repository on it.
import numpy as np

from coglance.fleet.mavlink_mission import (
    EndAction,
    SweepOptions,
    build_aerial_mission,
    validate_mission,
)
from coglance.fleet.routing import Objective, Problem, RobotProgress, replan, solve
from coglance.fleet.routing_costs import Site
from coglance.fleet.routing_params import SolveParams
from coglance.fleet.tasks import OcclusionTarget, Request, Robot, RobotKind, build_tasks
from coglance.labels import PLATFORM_LABELS
from coglance.mission.decisions import TwoStageCertifier
from coglance.mission.events import EventLog
from coglance.mission.knowledge import Knowledge
from coglance.mission.pipeline import Pipeline
from coglance.mission.sim_wiring import SimCameras
from coglance.mission.spec import load_mission
from coglance.perception.types import CameraPose, Frame, View
from coglance.sim.layout import seeded_world


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--mission", default="missions/construction-site")
    ap.add_argument(
        "--density", type=float, default=0.25, help="world density (0.25: 21 occlusions)"
    )
    args = ap.parse_args()

    from coglance import uq
    from coglance.perception.runtime import OcclusionSegmenter, PersonDetector
    from coglance.perception.weights import default_paths

    spec = load_mission(args.mission)
    world = seeded_world(spec, density=args.density)
    n_occ = sum(
        spec.geofence.contains(tuple(o.footprint.centroid.coords[0])) for o in world.occlusions
    )
    paths = default_paths()
    seg = OcclusionSegmenter(paths.occlusion_onnx, threads=args.threads)
    det = PersonDetector(paths.detector_onnx, threads=args.threads)
    alloc = TwoStageCertifier(
        uq.load(paths.allocation_calibration, class_names=[x.value for x in PLATFORM_LABELS])
    )
    detc = TwoStageCertifier(
        uq.load(paths.detection_calibration, class_names=list(det.class_names))
    )
    pipeline = Pipeline(occlusions=seg, detections=det, allocation=alloc, detection=detc)
    cams = SimCameras(world, seed=1)
    uav = spec.aerial[0]
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(args.frames):
        e, n = rng.uniform(-25, 35), rng.uniform(-20, 30)
        yaw = float(rng.uniform(0, 360))
        fid, rgb, cam = cams.render_aerial(e_m=e, n_m=n, alt_m=10.0, yaw_deg=yaw, pitch_deg=-45.0)
        k = cam.intrinsics
        from coglance.perception.types import CameraIntrinsics

        frames.append(
            Frame(
                image_bgr=np.ascontiguousarray(rgb[:, :, ::-1]), view=View.AERIAL,
                pose=CameraPose(east_m=e, north_m=n, up_m=10.0, yaw_deg=yaw, pitch_deg=-45.0),
                intrinsics=CameraIntrinsics(
                    fx_px=k.fx_px, fy_px=k.fy_px, cx_px=k.cx_px, cy_px=k.cy_px,
                    width_px=k.width_px, height_px=k.height_px,
                ),
                frame_id=fid,
            )
        )  # fmt: skip
    site = Site(fence=spec.geofence, obstacles=spec.obstacles)
    robots = (
        Robot(
            robot_id=uav.robot_id, kind=RobotKind.AERIAL, position_en=uav.start_en, speed_m_s=5.0
        ),
        Robot(
            robot_id="spot",
            kind=RobotKind.GROUND,
            position_en=spec.ground[0].start_en,
            speed_m_s=1.2,
        ),
    )
    # the plan in progress that re-plans start from: the world's occlusions
    targets = [
        OcclusionTarget(occlusion_id=o.occluder_id, footprint=o.footprint, label=o.label)
        for o in world.occlusions
        if spec.geofence.contains(tuple(o.footprint.centroid.coords[0]))
    ]
    base = solve(
        Problem(tasks=build_tasks(targets, []), robots=robots, site=site,
                objective=Objective(makespan_weight_per_s=2.0)),
        SolveParams(time_limit_s=2.0),
    )  # fmt: skip
    opts = SweepOptions(end_action=EndAction.LOITER)
    first_ms, re_ms, n_tasks = [], [], []
    events = EventLog(__import__("pathlib").Path("/dev/null"), clock=lambda: 0.0)
    survey = [pipeline.process(f, robot_id="uav", time_s=0.0) for f in frames]
    for k, frame in enumerate(frames):
        # first dispatch: the survey's other frames are already fused (not timed); this
        # frame is perceived, certified and fused, and every track is planned
        know = Knowledge(spec.geofence, events)
        for j, r in enumerate(survey):
            if j != k:
                know.absorb(r, executing=False)
        t0 = time.perf_counter()
        know.absorb(pipeline.process(frame, robot_id="uav", time_s=0.0), executing=False)
        tracks = know.occlusions.ready(require_confirmation=False)
        tasks = know.tasks_for([t.occlusion_id for t in tracks], [])
        n_tasks.append(len(tasks))
        if tasks:
            plan = solve(
                Problem(tasks=tuple(tasks), robots=robots, site=site),
                SolveParams(first_solution_only=True),
            )
            route = plan.route(uav.robot_id)
            if route.stops:
                m = build_aerial_mission(route, spec.frame, options=opts)
                validate_mission(m, fence=spec.geofence, frame=spec.frame)
        first_ms.append((time.perf_counter() - t0) * 1e3)
        # re-plan dispatch: the frame's result + one new request into the plan in progress
        t0 = time.perf_counter()
        res = pipeline.process(frame, robot_id="uav", time_s=0.0)
        know2 = Knowledge(spec.geofence, events)
        know2.absorb(res, executing=True)
        point = (float(frame.pose.east_m), float(frame.pose.north_m) + 8.0)
        req = build_tasks([], [Request(request_id=f"bench{k}", point_en=point)])
        progress = [RobotProgress(robot_id=r.robot_id, position_en=r.position_en) for r in robots]
        plan2 = replan(base, progress, new_tasks=req)
        route = plan2.route(uav.robot_id)
        if route.stops:
            m = build_aerial_mission(replace(route), spec.frame, options=opts)
            validate_mission(m, fence=spec.geofence, frame=spec.frame)
        re_ms.append((time.perf_counter() - t0) * 1e3)
    print(f"scene: {n_occ} true occlusions in {args.mission} (plan in progress: "
          f"{len(base.problem.tasks)} tasks); {args.frames} frames, "
          f"{args.threads} onnxruntime threads; "
          f"first dispatch plans every fused track (median "
          f"{statistics.median(n_tasks):.0f} tasks)")  # fmt: skip
    print(f"{'decision':<34} {'median ms':>10} {'p95 ms':>10}")
    for name, xs in (("frame -> first dispatch", first_ms), ("frame -> re-plan dispatch", re_ms)):
        print(f"{name:<34} {statistics.median(xs):>10.1f} {_pct(xs, 0.95):>10.1f}")
    print("target: < 250 ms")


if __name__ == "__main__":
    main()
