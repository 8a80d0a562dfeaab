"""``coglance compare MISSION_DIR``: Expert vs this system vs no UQ, same world and robots."""

from __future__ import annotations

import argparse
import json

from coglance.mission.commands._output import emit
from coglance.mission.commands.run import add_run_options, params_from

__all__ = ["register"]

SYSTEMS = ("expert", "coglance", "no-uq")
NAMES = {
    "expert": "Expert (ground-truth masks)",
    "coglance": "Co-GLANCE (this system)",
    "no-uq": "No UQ (argmax labels)",
}


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "compare",
        help="score Expert / this system / no-UQ on the simulated world (the paper's system table)",
        description=(
            "Run the embedded simulation of MISSION_DIR three times — with ground-truth masks "
            "and labels (Expert), with the onboard models and the two-stage UQ (this system), "
            "and with raw argmax labels (no UQ) — through the same planner and robots, and print "
            "the table: occlusions detected, allocated correctly, resolved; people found; "
            "perception ms/frame. Writes runs/<time>-<mission>-compare/compare.{md,json}."
        ),
    )
    add_run_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import datetime as dt

    from coglance.mission.live import LiveView
    from coglance.mission.session import RunOptions, System, run_mission
    from coglance.mission.spec import load_mission

    spec = load_mission(args.mission_dir)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%d-%H%M%S")
    out = args.runs / f"{stamp}-{spec.name}-compare"
    out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for name in SYSTEMS:
        live = None if (args.quiet or args.json) else LiveView()
        opts = RunOptions(
            system=System(name),
            speedup=args.speedup,
            run_dir=out / name,
            runs_root=args.runs,
            params=params_from(args),
            threads=args.threads,
        )
        res = run_mission(spec, opts, on_status=live)
        d = res.data
        sc = d["score"]
        reqs = d["requests"]
        rows[name] = {
            "system": NAMES[name],
            "final_state": d["final_state"],
            "occlusions": sc["occlusions"],
            "detected": sc["detected"],
            "allocated": sc["allocated"],
            "resolved": sc["resolved"],
            "people": sc["people"],
            "people_found": sc["people_found"],
            "false_finds": sc["false_finds"],
            "requests": len(reqs),
            "requests_resolved": sum(r["status"] in ("found", "clear") for r in reqs),
            "perception_ms_median": d["perception_ms_per_frame"]["median"],
            "mission_time_s": d["mission_time_s"],
            "run_dir": str(res.run_dir),
        }
    n = rows["expert"]["occlusions"]
    lines = [
        f"# {spec.name}: system comparison (simulated world, seed {spec.world.seed})",
        "",
        "| System | Det. | Alloc. | Resolved | People found | False finds | Requests (resolved) "
        "| ms/frame | Mission s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows.values():
        lines.append(
            f"| {r['system']} | {r['detected']}/{n} | {r['allocated']}/{n} | {r['resolved']}/{n} | "
            f"{r['people_found']}/{r['people']} | {r['false_finds']} | {r['requests']} "
            f"({r['requests_resolved']}) | {r['perception_ms_median']} | "
            f"{r['mission_time_s']:.0f} |"
        )
    md = "\n".join(lines) + "\n"
    (out / "compare.md").write_text(md)
    (out / "compare.json").write_text(json.dumps(rows, indent=2) + "\n")
    emit(args, {"compare_dir": str(out), "systems": rows}, md)
    return 0
