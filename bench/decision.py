"""Frame-to-dispatch latency: perception + certification + plan + upload started.

A 20-occlusion scene from the simulated world. For each of N rendered aerial frames the
onboard models run (onnxruntime, the shipped weights), every output is certified with
the shipped calibrations and fused; then the planner turns the tracks into a plan and
the aerial route into a validated MAVLink mission (what is handed to the link). Two
decisions are timed:

* **first dispatch** — frame → perception → certification → first plan (first-solution
  mode, since a re-plan follows anyway) → mission items built and validated;
* **re-plan dispatch** — frame (with a new sighting) → perception → certification →
  ``fleet.routing.replan`` of the 20-occlusion plan in progress with one request added
  → mission items built and validated.

Rendering the frame is not counted (a real camera delivers it). Prints a table with
median and p95 in milliseconds. Target: under 250 ms on this CPU.

    PYTHONPATH=. python bench/decision.py [--frames 30] [--threads 2]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

import numpy as np

from coglance.labels import PLATFORM_LABELS
from fleet.mavlink_mission import EndAction, SweepOptions, build_aerial_mission, validate_mission
from fleet.routing import Objective, Problem, RobotProgress, replan, solve
from fleet.routing_costs import Site
from fleet.routing_params import SolveParams
from fleet.tasks import OcclusionTarget, Request, Robot, RobotKind, build_tasks
from mission.decisions import TwoStageCertifier
from mission.events import EventLog
from mission.knowledge import Knowledge
from mission.pipeline import Pipeline
from mission.sim_wiring import SimCameras
from mission.spec import load_mission
from perception.types import CameraPose, Frame, View
from sim.world import World


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--mission", default="missions/construction-site")
    args = ap.parse_args()

    import uq
    from perception.runtime import OcclusionSegmenter, PersonDetector
    from perception.weights import default_paths

    spec = load_mission(args.mission)
    world = World.generate(spec, density=0.16)  # about 20 occlusions on this site
    n_occ = sum(spec.geofence.contains(tuple(o.footprint.centroid.coords[0])) for o in world.occlusions)
    paths = default_paths()
    seg = OcclusionSegmenter(paths.occlusion_onnx, threads=args.threads)
    det = PersonDetector(paths.detector_onnx, threads=args.threads)
    alloc = TwoStageCertifier(
        uq.load(paths.allocation_calibration, class_names=[x.value for x in PLATFORM_LABELS])
    )
    detc = TwoStageCertifier(uq.load(paths.detection_calibration, class_names=list(det.class_names)))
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
        from perception.types import CameraIntrinsics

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
        Robot(robot_id=uav.robot_id, kind=RobotKind.AERIAL, position_en=uav.start_en, speed_m_s=5.0),
        Robot(robot_id="spot", kind=RobotKind.GROUND, position_en=spec.ground[0].start_en, speed_m_s=1.2),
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
    first_ms, re_ms = [], []
    events = EventLog(__import__("pathlib").Path("/dev/null"), clock=lambda: 0.0)
    for k, frame in enumerate(frames):
        # first dispatch
        t0 = time.perf_counter()
        know = Knowledge(spec.geofence, events)
        know.absorb(pipeline.process(frame, robot_id="uav", time_s=0.0), executing=False)
        tracks = know.occlusions.ready(require_confirmation=False)
        tasks = know.tasks_for([t.occlusion_id for t in tracks], [])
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
    print(f"scene: {n_occ} true occlusions in {args.mission}; {args.frames} frames, "
          f"{args.threads} onnxruntime threads")  # fmt: skip
    print(f"{'decision':<34} {'median ms':>10} {'p95 ms':>10}")
    for name, xs in (("frame -> first dispatch", first_ms), ("frame -> re-plan dispatch", re_ms)):
        print(f"{name:<34} {statistics.median(xs):>10.1f} {_pct(xs, 0.95):>10.1f}")
    print("target: < 250 ms")


if __name__ == "__main__":
    main()
