"""``coglance run MISSION_DIR``: fly the mission (embedded simulation by default)."""

from __future__ import annotations

import argparse
from pathlib import Path

from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register"]


def add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission_dir", type=Path, metavar="MISSION_DIR")
    p.add_argument(
        "--speedup",
        type=float,
        default=None,
        help="mission clock and embedded robots this many times faster than real time "
        "(default 20 on the embedded simulation, 1 with --drone; with a PX4 SITL running "
        "at PX4_SIM_SPEED_FACTOR K, give K: the run checks the vehicle's clock against it)",
    )
    p.add_argument("--runs", type=Path, default=Path("runs"), help="where run directories go")
    p.add_argument(
        "--max-mission-s",
        type=float,
        default=3600.0,
        help="mission time after which the run returns home with what is left (default 3600)",
    )
    p.add_argument("--seed", type=int, default=0, help="planner seed (default 0)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    p.add_argument("--quiet", action="store_true", help="no live status lines")
    add_json_flag(p)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "run",
        help="fly a mission: survey, perceive, certify, plan, dispatch, execute, re-plan",
        description=(
            "Run MISSION_DIR end to end and write runs/<id>/ (events.jsonl, report.md, "
            "map.png, mission.plan, ground_route.geojson, summary.json). Robots whose link is "
            "'sim' are the embedded simulation (world from the mission's seed, a PX4-compatible "
            "vehicle on loopback UDP, the quadruped agent on loopback HTTP); --drone/--ground "
            "talk to real endpoints instead (e.g. PX4 SITL at udpin://0.0.0.0:14540), with "
            "frames from --camera."
        ),
    )
    add_run_options(p)
    p.add_argument(
        "--system",
        choices=["coglance", "no-uq", "expert"],
        default="coglance",
        help="coglance: onboard models + two-stage UQ (default); no-uq: argmax labels; "
        "expert: ground-truth masks and labels (simulation only)",
    )
    p.add_argument(
        "--drone", metavar="URL", help="MAVSDK URL of a real PX4 (e.g. udpin://0.0.0.0:14540)"
    )
    p.add_argument("--ground", metavar="URL", help="base URL of a real ground agent")
    p.add_argument("--ground-token-file", type=Path, help="file holding the ground agent's token")
    p.add_argument(
        "--camera",
        help="camera for a real drone: device index/path, stream URL, image folder, or 'sim' "
        "(the mission's simulated world rendered at the drone's telemetry pose, e.g. for "
        "PX4 SITL)",
    )
    p.add_argument(
        "--camera-hfov",
        type=float,
        help="the camera's horizontal field of view, degrees (without an intrinsics file)",
    )
    p.add_argument(
        "--camera-intrinsics",
        type=Path,
        metavar="FILE",
        help="JSON with the camera's fx_px, fy_px, cx_px, cy_px (a device or stream camera)",
    )
    p.add_argument(
        "--run-dir", type=Path, help="exact run directory (default runs/<time>-<mission>-<system>)"
    )
    p.set_defaults(func=run)


def params_from(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from coglance.mission.runner import RunParams

    return RunParams(max_mission_s=args.max_mission_s, seed=args.seed)


def run(args: argparse.Namespace) -> int:
    from coglance.errors import MissionFileError
    from coglance.mission.live import LiveView
    from coglance.mission.session import RunOptions, System, run_mission
    from coglance.mission.spec import load_mission

    spec = load_mission(args.mission_dir)
    token = None
    if args.ground_token_file is not None:
        try:
            token = args.ground_token_file.read_text().strip()
        except OSError as exc:
            raise MissionFileError(
                f"cannot read ({exc.strerror})", path=args.ground_token_file
            ) from exc
    opts = RunOptions(
        system=System(args.system),
        speedup=args.speedup,
        drone_url=args.drone,
        ground_url=args.ground,
        ground_token=token,
        camera=args.camera,
        camera_hfov_deg=args.camera_hfov,
        camera_intrinsics=args.camera_intrinsics,
        run_dir=args.run_dir,
        runs_root=args.runs,
        params=params_from(args),
        threads=args.threads,
    )
    live = None if (args.quiet or args.json) else LiveView()
    result = run_mission(spec, opts, on_status=live)
    d = result.data
    text = [f"run directory: {result.run_dir}", f"outcome: {d['final_state']} — {d['reason']}"]
    if result.score is not None:
        sc = d["score"]
        text.append(
            f"occlusions: {sc['detected']}/{sc['occlusions']} detected, {sc['allocated']} "
            f"allocated correctly, {sc['resolved']} resolved; people found "
            f"{sc['people_found']}/{sc['people']}"
            f" ({sc['false_finds']} false)"
        )
    reqs = d["requests"]
    text.append(
        f"requests: {len(reqs)} raised, "
        f"{sum(r['status'] in ('found', 'clear') for r in reqs)} resolved by the ground robot"
    )
    emit(args, {"run_dir": str(result.run_dir), **d}, "\n".join(text))
    return 0 if d["final_state"] == "complete" else 1
