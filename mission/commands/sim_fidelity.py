"""``coglance sim fidelity``: the simulated PX4 side by side with real PX4 SITL.

One scripted MAVSDK session (:mod:`sim.fidelity`) runs against real PX4 — started here
through its ``px4-sih`` script, or already running at a URL — and then against the
simulated vehicle, at the same home and speed; every observable is printed for both,
with the differences marked. Exit status 1 when there is a difference.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from coglance.errors import SimulationError
from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register", "run"]

_HOME = (47.397742, 8.545594, 488.0)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "fidelity",
        help="compare the simulated PX4 with real PX4 SITL on one scripted MAVSDK session",
        description=(
            "Run the same MAVSDK session (boot, fence, first upload and an early start, a "
            "sweep flight with in-flight replacements under each of PX4's index rules, a "
            "mission PX4 accepts then rejects, a refused item, 400-item transfers, return "
            "and landing) against real PX4 SITL and the simulated vehicle; print each "
            "observable side by side. Exit 1 on any difference."
        ),
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--px4-sih",
        type=Path,
        metavar="SCRIPT",
        help="PX4 SITL's px4-sih script: start a fresh PX4 with it (default: $COGLANCE_PX4_SIH)",
    )
    src.add_argument(
        "--px4-url",
        metavar="URL",
        help="a freshly started PX4 already running (MAVSDK URL, e.g. udpin://127.0.0.1:14540),"
        " booted at the site home, at --speed",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=5.0,
        help="PX4's speed factor and the simulated vehicle's speed-up (default %(default)s)",
    )
    p.add_argument(
        "--timing-factor",
        type=float,
        default=2.0,
        help="timings agree when within this factor (default %(default)s)",
    )
    p.add_argument("--save", type=Path, metavar="FILE", help="write both records as JSON")
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from coglance.sim.fidelity import render, side_by_side
    from coglance.sim.px4_sitl import Px4Sitl, script_from_env

    if not args.speed > 0 or not args.timing_factor >= 1:
        raise SimulationError("--speed must be > 0 and --timing-factor >= 1")
    if args.px4_url:
        result = side_by_side(
            args.px4_url, speed=args.speed, home=_HOME, timing_factor=args.timing_factor
        )
    else:
        script = args.px4_sih or script_from_env()
        if script is None:
            raise SimulationError(
                "no PX4 to compare with: give --px4-sih SCRIPT (PX4 SITL's px4-sih), "
                "--px4-url URL, or set COGLANCE_PX4_SIH"
            )
        with Px4Sitl(Path(script), home=_HOME, speed=args.speed) as px4:
            result = side_by_side(
                px4.url, speed=args.speed, home=_HOME, timing_factor=args.timing_factor
            )
    data = {
        "speed": result.speed,
        "differences": [r.name for r in result.differences],
        "px4": result.px4.to_json(),
        "sim": result.sim.to_json(),
    }
    if args.save is not None:
        args.save.write_text(json.dumps(data, indent=1) + "\n")
    text = render(result.rows, "PX4 SITL", "simulated PX4")
    text += f"\n\n{len(result.differences)} difference(s) at speed {result.speed:g}x"
    emit(args, data, text)
    return 1 if result.differences else 0
