"""``coglance sim px4``: real PX4 SITL (SIH quadrotor) for a mission, until Ctrl-C.

Starts a fresh PX4 through its ``px4-sih`` script (``--px4-sih`` or
``$COGLANCE_PX4_SIH``) at the mission's drone start (``--mission DIR``) or at
``--home``, prints the URL to give ``coglance run --drone``, and stops it on Ctrl-C
or after ``--duration`` seconds. A build whose ``bin/px4-*`` aliases were flattened
into plain files is run from a private directory of links (see :mod:`sim.px4_sitl`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from coglance.errors import SimulationError
from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from coglance.mission.commands.sim_drone import _home

    p = sub.add_parser(
        "px4",
        help="run real PX4 SITL (SIH) at a mission's drone start until Ctrl-C",
        description=(
            "Start a fresh PX4 SITL (SIH quadrotor) through its px4-sih script and keep it "
            "running; print the MAVSDK URL for 'coglance run --drone'. Stops on Ctrl-C."
        ),
    )
    p.add_argument(
        "--px4-sih", type=Path, metavar="SCRIPT", help="PX4's px4-sih (default $COGLANCE_PX4_SIH)"
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--mission", type=Path, metavar="DIR", help="boot at this mission's drone start"
    )
    where.add_argument("--home", type=_home, metavar="LAT,LON,ALT", help="boot here")
    p.add_argument("--speed", type=float, default=1.0, help="PX4_SIM_SPEED_FACTOR (default 1)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from coglance.sim.px4_sitl import Px4Sitl, script_from_env

    script = args.px4_sih or script_from_env()
    if script is None:
        raise SimulationError(
            "no PX4: give --px4-sih SCRIPT (PX4 SITL's px4-sih) or set COGLANCE_PX4_SIH"
        )
    home = args.home or (47.397742, 8.545594, 488.0)
    if args.mission is not None:
        from coglance.mission.spec import load_mission

        spec = load_mission(args.mission)
        uav = spec.aerial[0]
        home = (uav.start_lat_deg, uav.start_lon_deg, spec.frame.origin_alt_m)
    with Px4Sitl(Path(script), home=home, speed=args.speed) as px4:
        info = {"url": px4.url, "pid": px4.pid, "log": str(px4.log_path), "speed": args.speed,
                "home": list(home)}  # fmt: skip
        emit(
            args,
            info,
            f"PX4 SITL at {home[0]:.7f}, {home[1]:.7f}, {home[2]:.1f} m, {args.speed:g}x: "
            f"{px4.url} (log {px4.log_path}); Ctrl-C stops it",
        )
        deadline = None if args.duration is None else time.monotonic() + args.duration
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
    return 0
