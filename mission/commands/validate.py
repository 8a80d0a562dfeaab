"""``coglance validate MISSION_DIR``: load a mission and print what it describes."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from coglance.mission.commands._output import add_json_flag, emit
from coglance.mission.spec import AerialRobotSpec, GroundRobotSpec, MissionSpec, load_mission

__all__ = ["register", "summary"]


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "validate",
        help="check a mission directory and summarise it",
        description=(
            "Load MISSION_DIR/mission.toml and every file it references (geofence, obstacles, "
            "calibration artifacts, models), check them, and print a summary: fence area, "
            "robots and where they start, obstacle count, UQ levels. Exit status 2 with a "
            "one-line message naming the file and field if anything is wrong."
        ),
    )
    p.add_argument("mission_dir", type=Path, nargs="+", metavar="MISSION_DIR")
    add_json_flag(p)
    p.set_defaults(func=run)


def summary(spec: MissionSpec) -> dict[str, Any]:
    """Plain-data summary of a mission (what ``validate --json`` prints)."""
    robots = []
    for r in spec.robots:
        entry: dict[str, Any] = {
            "id": r.robot_id,
            "kind": r.kind.value,
            "link": r.link,
            "start": {"lat_deg": r.start_lat_deg, "lon_deg": r.start_lon_deg},
            "start_enu_m": [round(r.start_e_m, 2), round(r.start_n_m, 2)],
            "cruise_speed_m_s": r.cruise_speed_m_s,
            "distance_to_fence_m": round(spec.geofence.distance_to_boundary(r.start_en), 2),
        }
        if isinstance(r, AerialRobotSpec):
            entry.update(survey_alt_m=r.survey_alt_m, sweep_radius_m=r.sweep_radius_m)
        if isinstance(r, GroundRobotSpec):
            entry.update(standoff_m=r.standoff_m, body_radius_m=r.body_radius_m)
        robots.append(entry)
    fence = spec.geofence
    return {
        "name": spec.name,
        "directory": str(spec.directory),
        "origin": {
            "lat_deg": spec.frame.origin_lat_deg,
            "lon_deg": spec.frame.origin_lon_deg,
            "alt_m": spec.frame.origin_alt_m,
        },
        "geofence": {
            "file": spec.geofence_path.name,
            "area_m2": round(fence.area_m2, 1),
            "inclusion_polygons": len(fence.inclusion_polygons),
            "inclusion_circles": len(fence.inclusion_circles),
            "exclusion_polygons": len(fence.exclusion_polygons),
            "exclusion_circles": len(fence.exclusion_circles),
            "min_alt_m": fence.min_alt_m,
            "max_alt_m": fence.max_alt_m,
        },
        "obstacles": {
            "file": spec.obstacles_path.name if spec.obstacles_path else None,
            "count": len(spec.obstacles),
            "area_m2": round(float(spec.obstacles.union().area), 1),
        },
        "robots": robots,
        "uq": {
            task: {
                "alpha": lv.alpha,
                "delta": lv.delta,
                "epsilon": lv.epsilon,
                "artifact": str(lv.artifact) if lv.artifact else None,
            }
            for task, lv in (("allocation", spec.uq.allocation), ("detection", spec.uq.detection))
        },
        "world": {"scenario": spec.world.scenario.value, "seed": spec.world.seed},
    }


def _text(s: dict[str, Any]) -> str:
    g = s["geofence"]
    shapes = f"{g['inclusion_polygons'] + g['inclusion_circles']} inclusion"
    excl = g["exclusion_polygons"] + g["exclusion_circles"]
    if excl:
        shapes += f", {excl} exclusion"
    alt = ""
    if g["max_alt_m"] is not None:
        alt = f", ceiling {g['max_alt_m']:g} m"
    lines = [
        f"mission {s['name']!r} OK ({s['directory']})",
        f"  origin      {s['origin']['lat_deg']:.6f}, {s['origin']['lon_deg']:.6f}, "
        f"{s['origin']['alt_m']:g} m",
        f"  geofence    {g['file']}: {g['area_m2'] / 1e4:.2f} ha, {shapes}{alt}",
        f"  obstacles   {s['obstacles']['count']} ({s['obstacles']['area_m2']:.0f} m²)",
    ]
    for r in s["robots"]:
        lines.append(
            f"  robot       {r['id']} ({r['kind']}, link {r['link']}) starts at "
            f"{r['start']['lat_deg']:.6f}, {r['start']['lon_deg']:.6f} "
            f"= ({r['start_enu_m'][0]:.1f} E, {r['start_enu_m'][1]:.1f} N), "
            f"{r['distance_to_fence_m']:.1f} m inside the fence"
        )
    for task, lv in s["uq"].items():
        art = lv["artifact"] or "shipped default"
        lines.append(
            f"  uq          {task}: alpha={lv['alpha']:g} delta={lv['delta']:g} "
            f"epsilon={lv['epsilon']:g} ({art})"
        )
    lines.append(f"  world       scenario {s['world']['scenario']}, seed {s['world']['seed']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    results = [summary(load_mission(d)) for d in args.mission_dir]
    data: Any = results[0] if len(results) == 1 else results
    emit(args, data, "\n".join(_text(s) for s in results))
    return 0
