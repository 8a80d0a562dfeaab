"""``coglance sim drone``: run the simulated PX4 multicopter on a MAVLink/UDP link.

Like PX4 SITL it sends from its own port (default 14580) to the offboard-API port
14540, where a client listens (MAVSDK ``udpin://0.0.0.0:14540``), and answers whoever
talks to it; ``--mavlink udpin:0.0.0.0:14580`` waits for a client to dial in instead.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from coglance.errors import MissionFileError
from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register", "run"]

_GF_ACTIONS = ("none", "warn", "hold", "rtl", "terminate", "land")


def _home(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"--home must be LAT,LON,ALT in degrees and metres AMSL, got {text!r}"
        ) from exc
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"--home {text!r} is not a WGS84 position")
    return lat, lon, alt


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "drone",
        help="run the simulated PX4 multicopter (MAVLink over UDP)",
        description=(
            "Run a simulated PX4 multicopter that MAVSDK, QGroundControl or pymavlink talk "
            "to as they would to PX4 SITL: heartbeat, commands, mission/fence/rally "
            "protocol with PX4's checks, telemetry and kinematic flight. Stops on Ctrl-C."
        ),
    )
    p.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14540",
        metavar="URL",
        help="udpout:HOST:PORT sends to a listening client, as PX4 SITL does (default "
        "%(default)s); udpin:HOST:PORT waits for a client to dial in",
    )
    p.add_argument(
        "--bind-port",
        type=int,
        default=14580,
        help="own UDP port for udpout (default %(default)s, PX4 SITL's; 0 = any)",
    )
    p.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        metavar="K",
        help="simulated seconds per wall-clock second (default %(default)s)",
    )
    p.add_argument(
        "--home",
        type=_home,
        metavar="LAT,LON,ALT",
        help="home position (default: PX4 SITL's, 47.397742,8.545594,488)",
    )
    p.add_argument(
        "--mission",
        type=Path,
        metavar="MISSION_DIR",
        help="take home from a mission: the aerial robot's start, at the site altitude",
    )
    p.add_argument(
        "--gf-action",
        choices=_GF_ACTIONS,
        default="hold",
        help="what a geofence breach does, PX4's GF_ACTION (default %(default)s)",
    )
    p.add_argument(
        "--camera-pitch",
        type=float,
        default=-45.0,
        metavar="DEG",
        help="gimbal pitch, negative down (default %(default)s)",
    )
    p.add_argument(
        "--loss",
        type=float,
        default=0.0,
        metavar="P",
        help="put a lossy relay in front (udpout only): drop probability each way; also "
        "duplicates and reorders 5%% (default 0: no relay)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the lossy relay")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S wall-clock seconds (default: run until Ctrl-C)",
    )
    add_json_flag(p)
    p.set_defaults(func=run)


def _home_from(args: argparse.Namespace) -> tuple[float, float, float]:
    if args.mission is not None:
        from coglance.mission.spec import load_mission

        spec = load_mission(args.mission)
        if not spec.aerial:
            raise MissionFileError("the mission has no aerial robot", path=args.mission)
        r = spec.aerial[0]
        return r.start_lat_deg, r.start_lon_deg, spec.frame.origin_alt_m
    return args.home or (47.397742, 8.545594, 488.0)


def run(args: argparse.Namespace) -> int:
    from coglance.sim.px4 import (
        GeofenceAction,
        Px4Params,
        SimulatedPX4,
        VehicleConfig,
        parse_mavlink_url,
    )
    from coglance.sim.relay import LinkImpairment, LossyRelay

    lat, lon, alt = _home_from(args)
    mode, host, port = parse_mavlink_url(args.mavlink)
    relay = None
    url = args.mavlink
    if args.loss > 0:
        if mode != "udpout":
            raise MissionFileError("--loss needs a udpout address (the relay sits in front)")
        relay = LossyRelay((host, port), impairment=LinkImpairment(drop=args.loss), seed=args.seed)
        url = f"udpout:127.0.0.1:{relay.vehicle_port}"
    action = GeofenceAction(_GF_ACTIONS.index(args.gf_action))
    config = VehicleConfig(
        home_lat_deg=lat,
        home_lon_deg=lon,
        home_alt_amsl_m=alt,
        mavlink=url,
        bind_port=args.bind_port,
        speedup=args.speedup,
        camera_pitch_deg=args.camera_pitch,
        params=Px4Params(gf_action=action),
    )
    vehicle = SimulatedPX4(config)
    t0 = time.monotonic()
    if relay is not None:
        relay.start()
    vehicle.start()
    h, p = vehicle.address
    if not args.json:
        target = f"{host}:{port}" if mode == "udpout" else "the first client that dials in"
        via = f" through a {args.loss:.0%} lossy relay" if relay else ""
        print(
            f"simulated PX4 on udp {h}:{p}, sending to {target}{via}; home {lat:.7f}, "
            f"{lon:.7f}, {alt:g} m; speed-up {args.speedup:g}; Ctrl-C stops",
            flush=True,
        )
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        state = vehicle.state()
        vehicle.stop()
        if relay is not None:
            relay.stop()
    summary: dict[str, Any] = {
        "address": [h, p],
        "mavlink": args.mavlink,
        "wall_s": round(time.monotonic() - t0, 2),
        "sim_s": round(vehicle.nav.t, 2),
        "received": dict(sorted(vehicle.received.items())),
        "armed": state.armed,
        "mode": state.mode.name,
        "mission_items": state.mission_count,
        "statustexts": [t for _, _, t in vehicle.statustexts],
    }
    if relay is not None:
        summary["relay"] = vars(relay.stats)
    text = (
        f"stopped after {summary['wall_s']} s ({summary['sim_s']} s simulated); "
        f"received {sum(vehicle.received.values())} messages; mode {state.mode.name}, "
        f"{'armed' if state.armed else 'disarmed'}, {state.mission_count} mission items"
    )
    emit(args, summary, text)
    return 0
