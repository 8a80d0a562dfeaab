"""``coglance ground-agent``: run the ground robot's agent (HTTP API) in the foreground.

This is the program that runs on the quadruped's computer. Only the simulated backend
exists here (``--backend sim``); a real robot needs an adapter (see
:mod:`fleet.ground_agent`).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from coglance.errors import CoGlanceError

__all__ = ["register"]

log = logging.getLogger("coglance.ground_agent")

BACKENDS = ("sim",)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "ground-agent",
        help="serve the ground robot's agent API (simulated quadruped backend)",
        description=(
            "Serve the ground agent's HTTP API (/v1: route, status, hold, resume, frame; "
            "schema at /v1/openapi.json) and drive the robot through a backend. Prints the "
            "base URL once listening. A non-loopback --listen address needs --token-file. "
            "The sim backend walks routes kinematically; it starts at the ground robot of "
            "--mission, or at --start. It has no camera until the simulated world supplies "
            "one, so frame requests are refused (503 no_camera)."
        ),
    )
    p.add_argument("--backend", choices=BACKENDS, default="sim", help="robot backend (sim)")
    p.add_argument(
        "--listen",
        default="127.0.0.1:8080",
        metavar="HOST:PORT",
        help="address to serve on (default 127.0.0.1:8080; port 0 = any free port)",
    )
    p.add_argument(
        "--token-file",
        type=Path,
        metavar="PATH",
        help="file holding the shared token clients must send (Authorization: Bearer); "
        "without it authentication is off, which is allowed on loopback only",
    )
    p.add_argument(
        "--mission",
        type=Path,
        metavar="MISSION_DIR",
        help="take the site origin, start, speed and camera height from this mission's "
        "ground robot",
    )
    p.add_argument("--robot", metavar="ID", help="which ground robot of --mission (default: first)")
    p.add_argument(
        "--start",
        metavar="LAT,LON",
        help="start position (WGS84 degrees); also the site origin without --mission",
    )
    p.add_argument("--heading", type=float, default=0.0, metavar="DEG", help="start heading")
    p.add_argument("--speed", type=float, metavar="M_S", help="walking speed (default 1.2)")
    p.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        metavar="K",
        help="simulated seconds per real second (default 1)",
    )
    p.set_defaults(func=run)


def _lat_lon(text: str) -> tuple[float, float]:
    try:
        lat_text, lon_text = text.split(",")
        lat, lon = float(lat_text), float(lon_text)
    except ValueError as exc:
        raise CoGlanceError(f"--start {text!r}: expected LAT,LON in degrees") from exc
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise CoGlanceError(
            f"--start {text!r}: latitude must be in [-90, 90], longitude in [-180, 180]"
        )
    return lat, lon


def run(args: argparse.Namespace) -> int:
    from coglance.fleet.geo import LocalFrame
    from coglance.fleet.ground_agent import create_app
    from coglance.fleet.ground_server import (
        check_listen_address,
        parse_listen,
        read_token_file,
        serve,
    )
    from coglance.mission.spec import GroundRobotSpec, load_mission
    from coglance.sim.quadruped import QuadrupedParams, SimQuadruped

    host, port = parse_listen(args.listen)
    token = None if args.token_file is None else read_token_file(args.token_file)
    check_listen_address(host, token)
    if token is None:
        log.warning("no --token-file: authentication is off (loopback only)")

    speed = args.speed
    camera_height_m = 0.5
    robot_id = None
    if args.mission is not None:
        spec = load_mission(args.mission)
        grounds = [r for r in spec.robots if isinstance(r, GroundRobotSpec)]
        if args.robot is not None:
            grounds = [r for r in grounds if r.robot_id == args.robot]
        if not grounds:
            which = f" with id {args.robot!r}" if args.robot else ""
            raise CoGlanceError(f"{args.mission}: the mission has no ground robot{which}")
        robot = grounds[0]
        frame = spec.frame
        start_en = (robot.start_e_m, robot.start_n_m)
        if args.start is not None:
            start_en = frame.to_en(*_lat_lon(args.start))
        speed = robot.cruise_speed_m_s if speed is None else speed
        camera_height_m = robot.camera_height_m
        robot_id = robot.robot_id
    elif args.start is not None:
        lat, lon = _lat_lon(args.start)
        frame = LocalFrame(origin_lat_deg=lat, origin_lon_deg=lon)
        start_en = (0.0, 0.0)
    else:
        raise CoGlanceError("the sim backend needs --mission MISSION_DIR or --start LAT,LON")

    params = QuadrupedParams(
        speed_m_s=1.2 if speed is None else speed, camera_height_m=camera_height_m
    )
    backend = SimQuadruped(
        frame=frame,
        start_en=start_en,
        start_heading_deg=args.heading,
        params=params,
        time_scale=args.speedup,
    )
    app = create_app(backend, token=token, robot_id=robot_id)

    def ready(url: str) -> None:
        auth = f"token from {args.token_file}" if token else "no token"
        print(f"ground agent ({args.backend}) serving {url}/v1 ({auth})", flush=True)
        log.info("ground agent listening on %s", url)

    serve(app, host=host, port=port, token=token, on_ready=ready)
    return 0
