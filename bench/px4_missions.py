"""Each example mission flown end to end against real PX4 SITL, several times over.

For every run: a fresh PX4 SITL (SIH quadrotor) booted at the mission's drone start
and run at ``--speed`` times real time, then ``coglance run MISSION --drone URL
--camera sim --speedup SPEED`` as a user would type it (the drone's camera renders the
mission's seeded world at PX4's telemetry pose; the quadruped is the embedded
simulation at the same speed). Prints one row per run: outcome, mission time, wall
time, in-flight replacements and how they went on, viewpoints flown twice or skipped.

    python bench/px4_missions.py --px4-sih ../shared/px4-sitl/px4-sih
    python bench/px4_missions.py --runs 3 --speed 5 --json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from coglance.mission.spec import load_mission
from coglance.sim.px4_sitl import Px4Sitl, script_from_env

REPO = Path(__file__).resolve().parents[1]


def one_run(mission_dir: Path, script: Path, speed: float, out: Path) -> dict:
    spec = load_mission(mission_dir)
    uav = spec.aerial[0]
    home = (uav.start_lat_deg, uav.start_lon_deg, spec.frame.origin_alt_m)
    with Px4Sitl(script, home=home, speed=speed) as px4:
        cmd = [
            sys.executable, "-m", "coglance.mission.cli", "run", str(mission_dir),
            "--drone", px4.url, "--camera", "sim", "--speedup", f"{speed:g}",
            "--run-dir", str(out), "--quiet", "--json",
        ]  # fmt: skip
        t0 = time.monotonic()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, check=False)
        wall = time.monotonic() - t0
    try:
        d = json.loads(proc.stdout)
    except ValueError:
        return {"mission": mission_dir.name, "outcome": f"no result: {proc.stderr[-300:]}"}
    repl = d["in_flight_replacements"]
    return {
        "mission": mission_dir.name,
        "outcome": d["final_state"],
        "mission_s": d["mission_time_s"],
        "wall_s": round(wall, 1),
        "replacements": len(repl),
        "continued": sum(p["continued"] for p in repl),
        "corrected": sum(p["corrected"] for p in repl),
        "reflown": d["reflown_viewpoints"],
        "skipped": d["skipped_viewpoints"],
        "resolved": (d.get("score") or {}).get("resolved"),
        "occlusions": (d.get("score") or {}).get("occlusions"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--px4-sih", type=Path, help="PX4 SITL's px4-sih (default $COGLANCE_PX4_SIH)")
    ap.add_argument("--speed", type=float, default=5.0, help="PX4 speed factor (default 5)")
    ap.add_argument("--runs", type=int, default=3, help="runs per mission (default 3)")
    ap.add_argument("--missions", nargs="*", type=Path, help="mission dirs (default: examples)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    script = args.px4_sih or script_from_env()
    if script is None:
        print("skipped: no PX4 SITL (give --px4-sih SCRIPT or set COGLANCE_PX4_SIH)")
        return 0
    missions = args.missions or sorted(p.parent for p in (REPO / "missions").glob("*/mission.toml"))
    rows = []
    with tempfile.TemporaryDirectory(prefix="px4-missions-") as tmp:
        for m in missions:
            for k in range(args.runs):
                row = one_run(m, Path(script), args.speed, Path(tmp) / f"{m.name}-{k}")
                rows.append(row)
                if not args.json:
                    print(row, file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    head = (
        "| mission | run | outcome | mission time (s) | wall (s) | replacements | "
        "continued as intended | moved past what was flown during the upload | "
        "viewpoints flown twice / skipped | occlusions resolved |"
    )
    print(head)
    print("|" + "---|" * 10)
    runs: dict[str, int] = {}
    for r in rows:
        runs[r["mission"]] = runs.get(r["mission"], 0) + 1
        if "mission_s" not in r:
            print(f"| {r['mission']} | {runs[r['mission']]} | {r['outcome']} |" + " |" * 7)
            continue
        print(
            f"| {r['mission']} | {runs[r['mission']]} | {r['outcome']} | {r['mission_s']:.0f} | "
            f"{r['wall_s']:.0f} | {r['replacements']} | {r['continued']} | {r['corrected']} | "
            f"{r['reflown']} / {r['skipped']} | {r['resolved']}/{r['occlusions']} |"
        )
    print(f"\nPX4 SITL at {args.speed:g}x, {os.cpu_count()} CPU cores")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
