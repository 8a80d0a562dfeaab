"""Routing benchmark: first-solve time, solver cost per backend, and re-plan latency.

Instances live on the construction-site mission: its fence with the crane exclusion
zone, its real obstacle layer (``obstacles.geojson``, ~175 walls, shelters, trunks,
containers, cones …), and the mission's drone and quadruped at their starts. Occlusion
footprints (2–6 m rectangles, random orientation) are scattered over free ground with
the paper's label mix (either 54.7 %, ground 32.2 %, both 13.1 %); a ``both`` occlusion
makes two nodes, and N counts nodes. The first-solve table also runs the simulated
world's own occlusions (``sim.layout.seeded_world`` for the mission, ~110 nodes).

* first solve: a fresh problem (nothing memoised), so the time includes the free-space
  planners, every viewpoint and the distance matrices, then OR-Tools GLS for 1 s.
* solvers: for each N and seed every backend/limit is run on the same instance (memo
  warm); the gap is to the best cost any run found (including the long runs) and, at
  N = 10, to the exact optimum (Held-Karp).
* re-plan: a 50-node plan in progress gets one new request.

Run:  OMP_NUM_THREADS=1 python bench/routing.py [--seeds 3] [--long-s 30]
      [--only first|solvers|makespan|replan|ortools]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import box

from coglance.fleet.routing import (
    REPLAN_PARAMS,
    Objective,
    Plan,
    Problem,
    RobotProgress,
    Site,
    SolveParams,
    Solver,
    matrices,
    replan,
    solve,
)
from coglance.fleet.tasks import OcclusionTarget, Request, Robot, RobotKind, build_tasks
from coglance.labels import PlatformLabel
from coglance.mission.spec import load_mission

REPO = Path(__file__).resolve().parents[1]

MIX = ((PlatformLabel.EITHER, 0.547), (PlatformLabel.GROUND, 0.322), (PlatformLabel.BOTH, 0.131))


def site_and_robots() -> tuple[Site, tuple[Robot, ...]]:
    m = load_mission(REPO / "missions" / "construction-site")
    a, g = m.aerial[0], m.ground[0]
    robots = (
        Robot(
            robot_id=a.robot_id,
            kind=RobotKind.AERIAL,
            position_en=a.start_en,
            speed_m_s=a.cruise_speed_m_s,
            hold_s=a.hold_s,
            sweep_alt_m=a.sweep_alt_m,
            sweep_radius_m=a.sweep_radius_m,
        ),
        Robot(
            robot_id=g.robot_id,
            kind=RobotKind.GROUND,
            position_en=g.start_en,
            speed_m_s=g.cruise_speed_m_s,
            hold_s=g.hold_s,
            standoff_m=g.standoff_m,
            body_radius_m=g.body_radius_m,
        ),
    )
    return Site(fence=m.geofence, obstacles=m.obstacles), robots


def occlusions(site: Site, n_nodes: int, seed: int) -> list[OcclusionTarget]:
    rng = np.random.default_rng(seed)
    lo_e, lo_n, hi_e, hi_n = site.fence.bounds
    grown = site.obstacles.buffered(1.0).union()
    shapely.prepare(grown)
    inner = site.fence.region.buffer(-3.0)
    shapely.prepare(inner)
    out: list[OcclusionTarget] = []
    nodes = 0
    labels = [lab for lab, _ in MIX]
    probs = np.array([p for _, p in MIX])
    while nodes < n_nodes:
        c = rng.uniform((lo_e, lo_n), (hi_e, hi_n))
        w, h = rng.uniform(2.0, 6.0, size=2)
        fp = affinity.rotate(
            box(c[0] - w / 2, c[1] - h / 2, c[0] + w / 2, c[1] + h / 2), rng.uniform(0, 180)
        )
        if not inner.covers(fp) or grown.intersects(fp):
            continue
        label = labels[int(rng.choice(3, p=probs / probs.sum()))]
        if label is PlatformLabel.BOTH and nodes + 2 > n_nodes:
            label = PlatformLabel.EITHER
        out.append(OcclusionTarget(occlusion_id=f"o{len(out)}", footprint=fp, label=label))
        nodes += 2 if label is PlatformLabel.BOTH else 1
    return out


def world_occlusions(site: Site) -> list[OcclusionTarget]:
    """The simulated world's occlusions inside the fence (the mission's own scene)."""
    from coglance.sim.layout import seeded_world

    spec = load_mission(REPO / "missions" / "construction-site")
    world = seeded_world(spec)
    return [
        OcclusionTarget(occlusion_id=o.occluder_id, footprint=o.footprint, label=o.label)
        for o in world.occlusions
        if site.fence.contains(tuple(o.footprint.centroid.coords[0]))
    ]


def bench_first_solve(site: Site, robots: tuple[Robot, ...], seeds: int) -> None:
    """Cold first solves: planners, viewpoints and matrices included, then GLS 1 s."""
    params = SolveParams(time_limit_s=1.0)
    cases: list[tuple[str, list[list[OcclusionTarget]]]] = [
        ("50 random", [occlusions(site, 50, s) for s in range(seeds)]),
        ("110 random", [occlusions(site, 110, s) for s in range(seeds)]),
        ("sim world", [world_occlusions(site)] * seeds),
        ("200 random", [occlusions(site, 200, s) for s in range(seeds)]),
    ]
    rows = []
    for name, instances in cases:
        geo, geo_cpu, total, nodes = [], [], [], 0
        for occ in instances:
            tasks = build_tasks(occ)
            nodes = len(tasks)
            t, c = time.perf_counter(), time.process_time()
            matrices(Problem(tasks=tasks, robots=robots, site=site))  # a fresh memo
            geo.append(time.perf_counter() - t)
            geo_cpu.append(time.process_time() - c)
            t = time.perf_counter()
            solve(Problem(tasks=tasks, robots=robots, site=site), params)  # another
            total.append(time.perf_counter() - t)
        rows.append(
            [
                name,
                str(nodes),
                f"{statistics.median(geo) * 1000:.0f}",
                f"{statistics.median(geo_cpu) * 1000:.0f}",
                f"{statistics.median(total) * 1000:.0f}",
                f"{max(total) * 1000:.0f}",
            ]
        )
        print(f"  first solve {name} done", file=sys.stderr, flush=True)
    print(
        f"\nFirst solve from scratch ({len(cases[0][1])} runs each; geometry = free-space "
        "planners + viewpoints + matrices, wall and CPU; total = solve() wall, geometry "
        "included, OR-Tools GLS 1 s, routes)\n"
    )
    print(
        table(
            rows,
            ["instance", "N", "geometry ms", "geometry CPU ms", "total ms", "max total ms"],
        )
    )


def timed(problem: Problem, params: SolveParams) -> tuple[Plan, float]:
    t = time.perf_counter()
    plan = solve(problem, params)
    return plan, time.perf_counter() - t


CONFIGS = {
    "ortools first": SolveParams(first_solution_only=True, time_limit_s=None),
    "ortools GLS 1s": SolveParams(time_limit_s=1.0),
    "ortools GLS 5s": SolveParams(time_limit_s=5.0),
    "pyvrp 1s": SolveParams(solver=Solver.PYVRP, time_limit_s=1.0),
    "pyvrp 5s": SolveParams(solver=Solver.PYVRP, time_limit_s=5.0),
}


def table(rows: list[list[str]], head: list[str]) -> str:
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = [
        "| " + " | ".join(str(x).ljust(w) for x, w in zip(r, widths, strict=True)) + " |"
        for r in rows
    ]
    return "\n".join([line, sep, *body])


def bench_solvers(site: Site, robots: tuple[Robot, ...], seeds: int, long_s: float) -> None:
    rows: list[list[str]] = []
    for n in (10, 50, 200):
        results: dict[str, list[tuple[float, float]]] = {k: [] for k in CONFIGS}
        gaps: dict[str, list[float]] = {k: [] for k in CONFIGS}
        for seed in range(seeds):
            tasks = build_tasks(occlusions(site, n, seed))
            problem = Problem(tasks=tasks, robots=robots, site=site)
            solve(problem, SolveParams(first_solution_only=True, time_limit_s=None))  # warm memo
            costs: dict[str, float] = {}
            for name, params in CONFIGS.items():
                plan, dt = timed(problem, replace(params, seed=seed))
                costs[name] = plan.objective_units
                results[name].append((dt, plan.cost))
            if n <= 12:
                best = solve(problem, SolveParams(solver=Solver.EXACT)).objective_units
                assert best <= min(costs.values()), (best, costs)
            else:
                long_runs = [
                    solve(
                        problem, SolveParams(solver=Solver.PYVRP, time_limit_s=long_s, seed=seed)
                    ),
                    solve(problem, SolveParams(time_limit_s=long_s, seed=seed)),
                ]
                best = min([*costs.values(), *(p.objective_units for p in long_runs)])
            for name, c in costs.items():
                gaps[name].append(100.0 * (c - best) / best)
        for name in CONFIGS:
            ts = [t for t, _ in results[name]]
            cs = [c for _, c in results[name]]
            rows.append(
                [
                    str(n),
                    name,
                    f"{statistics.median(ts) * 1000:.0f}",
                    f"{statistics.mean(cs):.0f}",
                    f"{statistics.mean(gaps[name]):.2f}",
                    f"{max(gaps[name]):.2f}",
                    "exact" if n <= 12 else f"long run ({long_s:g} s x2)",
                ]
            )
        print(f"  N={n} done", file=sys.stderr, flush=True)
    print(f"\nSolvers ({seeds} seeded instances per N; gap = cost over the reference)\n")
    print(
        table(
            rows,
            ["N", "solver", "median ms", "mean cost", "mean gap %", "max gap %", "reference"],
        )
    )


def bench_makespan(site: Site, robots: tuple[Robot, ...], seeds: int) -> None:
    rows = []
    for w in (0.0, 2.0, 5.0, 10.0):
        stats = []
        for seed in range(seeds):
            occ = occlusions(site, 50, seed)
            tasks = build_tasks(occ)
            problem = Problem(
                tasks=tasks, robots=robots, site=site, objective=Objective(makespan_weight_per_s=w)
            )
            plan = solve(problem, SolveParams(time_limit_s=2.0, seed=seed))
            either = {f"occ-{o.occlusion_id}" for o in occ if o.label is PlatformLabel.EITHER}
            to_ground = sum(1 for t in plan.route("spot").task_ids if t in either)
            stats.append(
                (
                    plan.travel_cost,
                    plan.makespan_s,
                    plan.route_time_s["uav"],
                    plan.route_time_s["spot"],
                    to_ground / max(1, len(either)),
                )
            )
        a = np.mean(np.array(stats), axis=0)
        rows.append(
            [
                f"{w:g}",
                f"{a[0]:.0f}",
                f"{a[1]:.0f}",
                f"{a[2]:.0f}",
                f"{a[3]:.0f}",
                f"{100 * a[4]:.0f}",
            ]
        )
    print(f"\nMakespan weight (N = 50, OR-Tools GLS 2 s, mean of {seeds} instances)\n")
    print(
        table(
            rows,
            [
                "weight /s",
                "travel cost",
                "makespan s",
                "uav time s",
                "spot time s",
                "either→ground %",
            ],
        )
    )


def progress_after(plan: Plan, k: int) -> list[RobotProgress]:
    """Each robot has done its first ``k`` stops and is heading to the next."""
    out = []
    for route, robot in zip(plan.routes, plan.problem.robots, strict=True):
        ids = route.task_ids
        done = ids[:k]
        pos = route.stops[k - 1].viewpoints[-1].en if k and len(ids) >= k else robot.position_en
        cur = ids[k] if len(ids) > k else None
        out.append(
            RobotProgress(
                robot_id=robot.robot_id,
                position_en=pos,
                visited=frozenset(done),
                current_task_id=cur,
            )
        )
    return out


REPLAN_CONFIGS = {
    "default (REPLAN_PARAMS)": REPLAN_PARAMS,
    "ortools warm GLS 0.2s": SolveParams(time_limit_s=0.2),
    "ortools cold GLS 0.2s": SolveParams(time_limit_s=0.2, warm_start=False),
    "pyvrp warm 0.2s": SolveParams(solver=Solver.PYVRP, time_limit_s=0.2),
}


def bench_replan(site: Site, robots: tuple[Robot, ...], seeds: int, long_s: float) -> None:
    rows = []
    lat: dict[str, list[float]] = {k: [] for k in REPLAN_CONFIGS}
    gap: dict[str, list[float]] = {k: [] for k in REPLAN_CONFIGS}
    for seed in range(seeds):
        tasks = build_tasks(occlusions(site, 50, seed))
        problem = Problem(tasks=tasks, robots=robots, site=site)
        plan = solve(problem, SolveParams(time_limit_s=2.0, seed=seed))
        prog = progress_after(plan, 3)
        rng = np.random.default_rng(1000 + seed)
        lo_e, lo_n, hi_e, hi_n = site.fence.region.buffer(-5).bounds
        while True:
            p = tuple(rng.uniform((lo_e, lo_n), (hi_e, hi_n)))
            if site.fence.contains(p) and not site.obstacles.buffered(2).blocked_points([p])[0]:
                break
        new = build_tasks(requests=[Request(request_id=f"r{seed}", point_en=p)])
        results = {}
        for name, params in REPLAN_CONFIGS.items():
            t = time.perf_counter()
            p2 = replan(plan, prog, new_tasks=new, params=replace(params, seed=seed))
            lat[name].append(time.perf_counter() - t)
            results[name] = p2.objective_units
        ref = replan(plan, prog, new_tasks=new, params=SolveParams(time_limit_s=long_s))
        ref2 = replan(
            plan, prog, new_tasks=new, params=SolveParams(solver=Solver.PYVRP, time_limit_s=long_s)
        )
        best = min(ref.objective_units, ref2.objective_units, *results.values())
        for name, c in results.items():
            gap[name].append(100.0 * (c - best) / best)
    for name in REPLAN_CONFIGS:
        rows.append(
            [
                name,
                f"{statistics.median(lat[name]) * 1000:.0f}",
                f"{max(lat[name]) * 1000:.0f}",
                f"{statistics.mean(gap[name]):.2f}",
                f"{max(gap[name]):.2f}",
            ]
        )
    print(
        f"\nRe-plan: 50-node plan in progress (3 stops done per robot, heading to the 4th), "
        f"+1 request; gap to a {long_s:g} s run ({seeds} instances)\n"
    )
    print(table(rows, ["re-plan", "median ms", "max ms", "mean gap %", "max gap %"]))


def bench_matrix_vs_callback(site: Site, robots: tuple[Robot, ...]) -> None:
    """OR-Tools with RegisterTransitMatrix vs a Python transit callback, same search."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    from coglance.fleet.routing_ortools import build_model

    def run(m, callback: bool) -> tuple[float, int]:
        _, model = build_model(m, python_callbacks=callback)
        sp = pywrapcp.DefaultRoutingSearchParameters()
        sp.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.SAVINGS
        sp.local_search_metaheuristic = (
            routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
        )
        sp.solution_limit = 300
        t = time.perf_counter()
        sol = model.SolveWithParameters(sp)
        return time.perf_counter() - t, sol.ObjectiveValue()

    rows = []
    for n in (50, 100):
        m = matrices(Problem(tasks=build_tasks(occlusions(site, n, 0)), robots=robots, site=site))
        (tm, cm), (tc, cc) = run(m, False), run(m, True)
        rows.append(
            [str(n), f"{tm * 1000:.0f}", f"{tc * 1000:.0f}", f"{tc / tm:.1f}", str(cm == cc)]
        )
    print("\nOR-Tools: cost matrix vs Python callback (GLS, solution_limit 300)\n")
    print(table(rows, ["N", "matrix ms", "callback ms", "ratio", "same cost"]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="instances per N (default 3)")
    ap.add_argument("--long-s", type=float, default=30.0, help="reference run length, s")
    ap.add_argument(
        "--only", choices=("first", "solvers", "makespan", "replan", "ortools"), default=None
    )
    ap.add_argument("--png", type=Path, default=None, help="write a 50-node route map here")
    args = ap.parse_args(argv)
    site, robots = site_and_robots()
    print(
        f"site: construction-site, fence {site.fence.area_m2:.0f} m², "
        f"{len(site.obstacles)} obstacles"
    )
    if args.only in (None, "first"):
        bench_first_solve(site, robots, args.seeds)
    if args.only in (None, "solvers"):
        bench_solvers(site, robots, args.seeds, args.long_s)
    if args.only in (None, "makespan"):
        bench_makespan(site, robots, args.seeds)
    if args.only in (None, "replan"):
        bench_replan(site, robots, args.seeds, min(args.long_s, 10.0))
    if args.only in (None, "ortools"):
        bench_matrix_vs_callback(site, robots)
    if args.png is not None:
        from coglance.fleet.routemap import save_route_map

        occ = occlusions(site, 50, 0)
        occ[3] = replace(occ[3], label=None)
        plan = solve(
            Problem(
                tasks=build_tasks(occ, [Request(request_id="p1", point_en=(5.0, 5.0))]),
                robots=robots,
                site=site,
                objective=Objective(makespan_weight_per_s=5.0),
            ),
            SolveParams(time_limit_s=2.0),
        )
        print(f"\nroute map: {save_route_map(plan, args.png)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
