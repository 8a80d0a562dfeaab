"""``coglance sim obstacles MISSION_DIR``: write the simulated world's obstacle layer."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from coglance.errors import MissionFileError
from coglance.mission.commands._output import add_json_flag, emit

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "obstacles",
        help="write the simulated world's ground-robot obstacles into a mission",
        description=(
            "Generate the mission's simulated world (scenario and seed from [world], the "
            "hand-drawn structures of its obstacle layer built as they are) and write the "
            "world's complete ground-robot obstacle layer (GeoJSON) to the mission's "
            "obstacles file, so planning and simulation agree. Features written by this "
            "command have ids starting with 'sim-' and are regenerated on every run; all "
            "other features are kept exactly. With --check, write nothing and exit 2 if "
            "the file differs from the world."
        ),
    )
    p.add_argument("mission_dir", type=Path, metavar="MISSION_DIR")
    p.add_argument(
        "--out", type=Path, default=None, help="write here instead of the mission's obstacles file"
    )
    p.add_argument(
        "--check", action="store_true", help="only check that the file matches the world"
    )
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from coglance.fleet.geofiles import obstacles_to_geojson
    from coglance.mission.spec import load_mission
    from coglance.sim.layout import seeded_world

    spec = load_mission(args.mission_dir)
    target = args.out or spec.obstacles_path
    if target is None:
        raise MissionFileError(
            'the mission names no obstacles file; add obstacles = "obstacles.geojson" to '
            "[site] (an empty FeatureCollection will do) or pass --out",
            path=args.mission_dir / "mission.toml",
            field="site.obstacles",
        )
    world = seeded_world(spec)
    obstacles = world.obstacles()
    text = json.dumps(obstacles_to_geojson(obstacles, spec.frame), indent=2) + "\n"
    data: dict[str, Any] = {
        "file": str(target),
        "obstacles": len(obstacles),
        "structures": sum(1 for o in world.occluders if o.layer_obstacle is not None),
        "occluders": len(world.occluders),
        "occlusions": world.label_counts(),
        "people": len(world.people),
        "distractors": len(world.distractors),
    }
    if args.check:
        current = Path(target).read_text(encoding="utf-8") if Path(target).exists() else ""
        if current != text:
            raise MissionFileError(
                "obstacle layer differs from the simulated world (scenario "
                f"{spec.world.scenario.value}, seed {spec.world.seed}); run "
                f"'coglance sim obstacles {args.mission_dir}' to rewrite it",
                path=target,
            )
        emit(
            args, {**data, "up_to_date": True}, f"{target}: up to date ({len(obstacles)} obstacles)"
        )
        return 0
    Path(target).write_text(text, encoding="utf-8")
    occ = data["occlusions"]
    emit(
        args,
        data,
        f"wrote {len(obstacles)} obstacles to {target} ({data['structures']} site structures; "
        f"world: {data['occluders']} occluders, occlusions "
        + ", ".join(f"{k} {v}" for k, v in occ.items())
        + f"; {data['people']} people, {data['distractors']} distractors)",
    )
    return 0
