"""Does the quadruped's closer look settle what the drone could not? (active perception)

For worlds laid out like the example missions (their scenario, density and 8 people/ha;
world seeds the missions do not use), every person, distractor and piece of clutter
(signs, rocks, cones, small bushes, ...) is looked at

* by the drone, from the 8 points of a sweep round it (the mission's sweep radius,
  altitude and camera pitch, camera facing it), and
* by the quadruped, from the ground viewpoint the planner gives a request on that spot
  (``fleet.viewpoints.ground_viewpoint``: standoff, body radius, line of sight past the
  mission's obstacle layer), then from the second attempt's viewpoint (another side),

through the shipped models and calibrations exactly as a mission does
(``mission.session.build_pipeline``). Each look's outcome is the best decided sighting
put on the target (``mission.scoring.put_on``: the nearest person, distractor or
clutter object within the 2.5 m merge radius, so a sighting of a rock beside a hidden
person is the rock's) whose ground point is known to within that radius (the sighting
ledger's rules): a certified ``person``, an abstention whose set holds ``person``
(a request), another decision, or nothing. Prints, per view, the share of looks with
each outcome, for people, distractors and clutter; per target the share the drone's 8
looks or the quadruped's 2 looks certified as a person; and people by placement.

    python bench/closer_look.py [--worlds 8] [--threads 2]
"""

from __future__ import annotations

import argparse
import itertools
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from shapely.geometry import Point

from coglance.fleet.geo import bearing_deg
from coglance.fleet.routing_costs import Site, TravelModel
from coglance.fleet.viewpoints import ground_viewpoint
from coglance.mission.decisions import DecisionKind
from coglance.mission.runner import ground_robot
from coglance.mission.scoring import put_on
from coglance.mission.session import System, build_pipeline
from coglance.mission.sim_wiring import SimCameras, world_truth
from coglance.mission.spec import AerialRobotSpec, GroundRobotSpec, load_mission
from coglance.perception.types import View
from coglance.sim.appearance import FrameLook
from coglance.sim.camera import ground_camera
from coglance.sim.frames import sim_frame
from coglance.sim.layout import seeded_world
from coglance.sim.truth import observe

MISSIONS = ("missions/construction-site", "missions/brush-area")
#: World seeds far from the missions' own (7, 11) and the datasets' (101-303).
SEED0 = 70_000
MERGE_M = 2.5
OUTCOMES = ("certified person", "request (set has person)", "other decision", "nothing")
CERT, REQUEST = OUTCOMES[0], OUTCOMES[1]
NO_VIEW = "no viewpoint"


def _outcome(sightings, target_id: str, people, others) -> str:
    best = 3
    for s in sightings:
        if not s.position_error_m <= MERGE_M:
            continue
        if put_on(s.point_en, people, others, MERGE_M) != target_id:
            continue  # nearer to something else (a rock beside a hidden person, ...)
        d = s.decision
        if d.kind is DecisionKind.CERTIFIED and d.label == "person":
            rank = 0
        elif d.kind is DecisionKind.ABSTAINED and (
            "person" in d.prediction_set or d.top_label == "person"
        ):
            rank = 1
        else:
            rank = 2
        best = min(best, rank)
    return OUTCOMES[best]


@dataclass(frozen=True)
class Target:
    """One thing looked at and the outcome of every look."""

    kind: str  # person, distractor, clutter
    placement: str  # a person's (open, under-canopy, behind-screen, inside-thicket)
    aerial: tuple[str, ...]  # the 8 sweep views
    ground: tuple[str, ...]  # the quadruped's looks ("no viewpoint" when it had none)


def _targets(people, others) -> list[tuple[str, str, str, tuple[float, float]]]:
    """(kind, id, placement, point) of every person, distractor and clutter object."""
    out = [("person", p.person_id, p.placement, p.point_en) for p in people]
    out += [
        ("distractor" if o.footprint is None else "clutter", o.object_id, "", o.point_en)
        for o in others
    ]
    return out


def run(worlds: int, threads: int) -> list[Target]:
    out: list[Target] = []
    looks_seed = itertools.count(SEED0)
    for m, mdir in enumerate(MISSIONS):
        base = load_mission(Path(mdir))
        uav = next(r for r in base.aerial if isinstance(r, AerialRobotSpec))
        ugv = next(r for r in base.ground if isinstance(r, GroundRobotSpec))
        pipe = build_pipeline(base, System.COGLANCE, threads=threads)
        site = Site(fence=base.geofence, obstacles=base.obstacles)
        robot = ground_robot(ugv, position_en=ugv.start_en)
        planner = TravelModel(site).planner(robot)
        for w in range(worlds):
            spec = replace(base, world=replace(base.world, seed=SEED0 + 1000 * m + w))
            world = seeded_world(spec)
            cams = SimCameras(world, seed=SEED0 + 1000 * m + w)
            _occ, people, others = world_truth(world)
            for kind, tid, placement, t in _targets(people, others):
                aerial = []
                for k in range(8):
                    b = 45.0 * k
                    e = t[0] + uav.sweep_radius_m * math.sin(math.radians(b))
                    n = t[1] + uav.sweep_radius_m * math.cos(math.radians(b))
                    fid, rgb, cam = cams.render_aerial(
                        e_m=e,
                        n_m=n,
                        alt_m=uav.sweep_alt_m,
                        yaw_deg=bearing_deg((e, n), t),
                        pitch_deg=uav.camera_pitch_deg,
                    )
                    res = pipe.process(
                        sim_frame(rgb, cam, View.AERIAL, fid), robot_id="uav", time_s=0
                    )
                    aerial.append(_outcome(res.sightings, tid, people, others))
                disc = Point(t).buffer(0.5, quad_segs=4)
                seen: list[tuple[float, float]] = []
                ground = []
                for _attempt in range(2):
                    gv = ground_viewpoint(
                        disc,
                        t,
                        robot,
                        ground=planner,
                        obstacles=site.obstacles,
                        start_en=seen[-1] if seen else ugv.start_en,
                        looked_from=seen,
                    )
                    if gv.viewpoint is None:
                        ground.append(NO_VIEW)
                        continue
                    vp = gv.viewpoint
                    seen.append(vp.en)
                    cam = ground_camera(
                        vp.e_m, vp.n_m, height_m=ugv.camera_height_m, yaw_deg=vp.yaw_deg
                    )
                    rendered, _truth = observe(world, cam, FrameLook.sample(next(looks_seed)))
                    res = pipe.process(
                        sim_frame(rendered.rgb, cam, View.GROUND, "g"), robot_id="spot", time_s=0
                    )
                    ground.append(_outcome(res.sightings, tid, people, others))
                out.append(
                    Target(
                        kind=kind, placement=placement, aerial=tuple(aerial), ground=tuple(ground)
                    )
                )
    return out


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion ``k / n``."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return c - h, c + h


def _share(xs: list[bool]) -> str:
    return f"{np.mean(xs):.2f}" if xs else "—"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--worlds", type=int, default=8, help="worlds per example mission (8)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    targets = run(args.worlds, args.threads)
    kinds = ("person", "distractor", "clutter")
    print(
        f"closer look: {2 * args.worlds} worlds like the example missions, shipped models; "
        f"targets: " + ", ".join(f"{sum(t.kind == k for t in targets)} {k}" for k in kinds)
    )
    cols = (*OUTCOMES, NO_VIEW)
    print()
    print(f"| target | look | looks | {' | '.join(cols)} |")
    print("|---|---|---:|" + "---:|" * len(cols))
    for k in kinds:
        of_k = [t for t in targets if t.kind == k]
        for view, lst in (
            ("drone, each sweep view", [o for t in of_k for o in t.aerial]),
            ("quadruped, first look", [t.ground[0] for t in of_k]),
            ("quadruped, second look (other side)", [t.ground[1] for t in of_k]),
        ):
            if lst:
                row = " | ".join(f"{lst.count(c) / len(lst):.2f}" for c in cols)
                print(f"| {k} | {view} | {len(lst)} | {row} |")
    print()
    print(
        "| look | looks that certified a person | not at a person | precision "
        "(95 % Wilson interval) |"
    )
    print("|---|---:|---:|---:|")
    for view, pick in (
        ("drone, each sweep view", lambda t: t.aerial),
        ("quadruped, each look", lambda t: t.ground),
    ):
        hits = [t.kind == "person" for t in targets for o in pick(t) if o == CERT]
        lo, hi = _wilson(sum(hits), len(hits))
        print(
            f"| {view} | {len(hits)} | {len(hits) - sum(hits)} | {_share(hits)} "
            f"({lo:.2f}–{hi:.2f}) |"
        )
    print()
    print(
        "| target | the drone's 8 views | targets | drone certified a person "
        "(in ≥ 1 view / in ≥ 2 views) | quadruped's 2 looks certified a person |"
    )
    print("|---|---|---:|---:|---:|")
    for k in kinds:
        of_k = [t for t in targets if t.kind == k]
        for what, sel in (
            ("all", of_k),
            (
                "no certified person, a request raised",
                [t for t in of_k if CERT not in t.aerial and REQUEST in t.aerial],
            ),
            ("no certified person", [t for t in of_k if CERT not in t.aerial]),
        ):
            one = _share([t.aerial.count(CERT) >= 1 for t in sel])
            two = _share([t.aerial.count(CERT) >= 2 for t in sel])
            print(
                f"| {k} | {what} | {len(sel)} | {one} / {two} | "
                f"{_share([CERT in t.ground for t in sel])} |"
            )
    print()
    print("| finds (targets certified as a person) | people | distractors | clutter | precision |")
    print("|---|---:|---:|---:|---:|")
    for what, ok in (
        ("drone, in ≥ 1 of 8 views (the paper's rule)", lambda t: t.aerial.count(CERT) >= 1),
        (
            "drone, in ≥ 2 of 8 views (a two-frame rule; not used)",
            lambda t: t.aerial.count(CERT) >= 2,
        ),
        ("quadruped, in either of its 2 looks", lambda t: CERT in t.ground),
    ):
        n = {k: sum(ok(t) for t in targets if t.kind == k) for k in kinds}
        tot = sum(n.values())
        prec = f"{n['person'] / tot:.2f}" if tot else "—"
        print(f"| {what} | {n['person']} | {n['distractor']} | {n['clutter']} | {prec} |")
    print()
    print(
        "| people, by where they are | people | drone certified (≥ 1 of 8 views) "
        "| quadruped certified (either look) |"
    )
    print("|---|---:|---:|---:|")
    people = [t for t in targets if t.kind == "person"]
    for pl in sorted({t.placement for t in people}):
        sel = [t for t in people if t.placement == pl]
        print(
            f"| {pl} | {len(sel)} | {_share([CERT in t.aerial for t in sel])} | "
            f"{_share([CERT in t.ground for t in sel])} |"
        )


if __name__ == "__main__":
    main()
