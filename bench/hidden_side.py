"""Does the quadruped look at the side of an occluder the drone could not see?

A person behind a screen (wall, stack, vehicle …) or under a canopy that the drone's
survey frames did not show is what the quadruped's visit to that occlusion is for. Its
viewpoint is one ground-level stand clear of known obstacles (the paper's rule); which
side of the occluder it stands on decides whether it can see the person at all.

For worlds laid out like the example missions (world seeds they do not use) this
flies the mission's survey (``mission.survey``: its grid, altitude, headings and camera
pitch), takes every person the survey frames do not show (under 30 % visible in all)
whose host occluder they do show (≥ 40 pixels in some frame, the occlusion model's
smallest mask), and puts the quadruped on the host's footprint as the mission would
have it (its true mask in the nearest survey view, cast as ``perception.georef`` casts
a prediction: screens onto the ground, which takes in the ground behind them) twice,
through ``fleet.viewpoints.ground_viewpoint`` as the planner would:

* **nearest side**: no preference, the viewpoint that sees most of the footprint,
  then the shortest walk (from the quadruped's start);
* **hidden side**: the survey cameras that showed the occluder passed as
  ``looked_from``, so a side at least 60° round from all of them is taken when one
  sees more than half of the footprint (tried on 2026-12-21 and not adopted: it
  gained one or two people of dozens, within what another seed moves).

Each stand is rendered at the quadruped's camera and run through the shipped models and
calibrations (``mission.session.build_pipeline``). Prints, per placement and viewpoint
rule, how many of those people the frame shows (≥ 30 % visible) and certifies (a
certified ``person`` put on them, ``mission.scoring.put_on``), and the walk to the stand.

    python bench/hidden_side.py [--worlds 20] [--threads 2]   # about 1 minute
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from shapely.geometry import MultiPolygon, Point, Polygon

from coglance.errors import CoGlanceError
from coglance.fleet.routing_costs import Site, TravelModel
from coglance.fleet.viewpoints import SightIndex, ground_viewpoint
from coglance.mission.decisions import DecisionKind
from coglance.mission.runner import ground_robot
from coglance.mission.scoring import FIND_RADIUS_M, put_on
from coglance.mission.session import System, build_pipeline
from coglance.mission.sim_wiring import SimCameras, truth_prediction, world_truth
from coglance.mission.spec import AerialRobotSpec, GroundRobotSpec, load_mission
from coglance.mission.survey import SurveyParams, survey_points
from coglance.perception.georef import georeference_occlusion
from coglance.perception.types import View
from coglance.sim.appearance import FrameLook
from coglance.sim.camera import ground_camera
from coglance.sim.frames import sim_frame
from coglance.sim.layout import seeded_world
from coglance.sim.truth import observe

MISSIONS = ("missions/construction-site", "missions/brush-area")
#: World seeds far from the missions' own (7, 11), the datasets' (101-303) and
#: bench/closer_look.py's (70 000 …).
SEED0 = 80_000
VISIBLE = 0.3
MIN_OCCLUDER_PX = 40
RULES = ("nearest side", "hidden side")


@dataclass(frozen=True)
class Look:
    placement: str
    rule: str
    visible: bool
    certified: bool
    walk_m: float | None  # None: no viewpoint


def run(worlds: int, threads: int) -> list[Look]:
    looks: list[Look] = []  # (nearest side, hidden side) for each person in turn
    looks_seed = 0
    for m, mdir in enumerate(MISSIONS):
        base = load_mission(Path(mdir))
        uav = next(r for r in base.aerial if isinstance(r, AerialRobotSpec))
        ugv = next(r for r in base.ground if isinstance(r, GroundRobotSpec))
        pipe = build_pipeline(base, System.COGLANCE, threads=threads)
        site = Site(fence=base.geofence, obstacles=base.obstacles)
        robot = ground_robot(ugv, position_en=ugv.start_en)
        planner = TravelModel(site).planner(robot)
        sight = SightIndex(site.obstacles)
        params = SurveyParams()
        points = survey_points(base.geofence, uav.start_en, params)
        for w in range(worlds):
            seed = SEED0 + 1000 * m + w
            world = seeded_world(replace(base, world=replace(base.world, seed=seed)))
            cams = SimCameras(world, seed=seed)
            _occ, people, others = world_truth(world)
            seen_by: dict[str, list[tuple[float, float]]] = {}
            nearest: dict[str, tuple[float, Polygon]] = {}  # the decisive footprint
            shown: dict[str, float] = {}
            for e, n in points:
                for yaw in params.yaws_deg:
                    fid, rgb, cam = cams.render_aerial(
                        e_m=e, n_m=n, alt_m=uav.survey_alt_m, yaw_deg=yaw,
                        pitch_deg=uav.camera_pitch_deg,
                    )  # fmt: skip
                    truth = cams.truths.pop(fid)
                    frame = sim_frame(rgb, cam, View.AERIAL)
                    for ov in truth.occlusions:
                        if ov.label is None or ov.pixels < MIN_OCCLUDER_PX:
                            continue
                        try:
                            fp = georeference_occlusion(truth_prediction(ov), frame).footprint_enu
                        except CoGlanceError:
                            continue
                        if fp is None or fp.is_empty:
                            continue
                        if isinstance(fp, MultiPolygon):
                            fp = max(fp.geoms, key=lambda g: g.area)
                        seen_by.setdefault(ov.occluder_id, []).append((e, n))
                        d = fp.centroid.distance(Point(e, n))
                        if ov.occluder_id not in nearest or d < nearest[ov.occluder_id][0]:
                            nearest[ov.occluder_id] = (d, fp)
                    for tv in truth.people:
                        frac = tv.visible_px / max(1, tv.full_px)
                        shown[tv.object_id] = max(shown.get(tv.object_id, 0.0), frac)
            hosts = {o.occluder_id: o for o in world.occluders}
            for p in world.people:
                host = hosts.get(p.host_id or "")
                if host is None or shown.get(p.person_id, 0.0) >= VISIBLE:
                    continue
                cameras = seen_by.get(host.occluder_id)
                if not cameras:
                    continue  # the survey did not show the occluder: nothing is planned
                footprint = nearest[host.occluder_id][1]
                c = footprint.centroid
                for rule in RULES:
                    gv = ground_viewpoint(
                        footprint,
                        (c.x, c.y),
                        robot,
                        ground=planner,
                        obstacles=site.obstacles,
                        start_en=ugv.start_en,
                        sight=sight,
                        looked_from=cameras if rule == "hidden side" else (),
                    )
                    if gv.viewpoint is None:
                        looks.append(Look(p.placement.value, rule, False, False, None))
                        continue
                    vp = gv.viewpoint
                    cam = ground_camera(
                        vp.e_m, vp.n_m, height_m=ugv.camera_height_m, yaw_deg=vp.yaw_deg
                    )
                    looks_seed += 1
                    rendered, truth = observe(world, cam, FrameLook.sample(looks_seed))
                    tv = next((t for t in truth.people if t.object_id == p.person_id), None)
                    visible = tv is not None and tv.visible_px >= VISIBLE * max(1, tv.full_px)
                    res = pipe.process(
                        sim_frame(rendered.rgb, cam, View.GROUND), robot_id="spot", time_s=0
                    )
                    certified = any(
                        s.decision.kind is DecisionKind.CERTIFIED
                        and s.decision.label == "person"
                        and s.position_error_m <= FIND_RADIUS_M
                        and put_on(s.point_en, people, others) == p.person_id
                        for s in res.sightings
                    )
                    looks.append(Look(p.placement.value, rule, visible, certified, gv.approach_m))
    return looks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--worlds", type=int, default=20, help="worlds per example mission (20)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    looks = run(args.worlds, args.threads)
    people = len(looks) // len(RULES)
    print(
        f"hidden side: {2 * args.worlds} worlds like the example missions; {people} people "
        "the survey did not show, behind or under an occluder it did show"
    )
    print()
    print(
        "| placement | viewpoint | people | no viewpoint | visible (≥ 30 %) | certified "
        "| walk from the start, median m |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    pairs = list(zip(looks[::2], looks[1::2], strict=True))  # (nearest, hidden) per person
    assert all(a.rule == RULES[0] and b.rule == RULES[1] for a, b in pairs)
    for pl in [*sorted({lk.placement for lk in looks}), "all"]:
        for rule in RULES:
            sel = [lk for lk in looks if lk.rule == rule and pl in ("all", lk.placement)]
            walks = [lk.walk_m for lk in sel if lk.walk_m is not None]
            print(
                f"| {pl} | {rule} | {len(sel)} | {sum(lk.walk_m is None for lk in sel)} | "
                f"{sum(lk.visible for lk in sel)} | {sum(lk.certified for lk in sel)} | "
                f"{np.median(walks):.1f} |"
                if walks
                else f"| {pl} | {rule} | {len(sel)} | {len(sel)} | 0 | 0 | — |"
            )
    only = [sum(a.certified and not b.certified for a, b in pairs)]
    only.append(sum(b.certified and not a.certified for a, b in pairs))
    print()
    print(
        f"certified from one side only: nearest {only[0]}, hidden {only[1]} "
        f"(of {len(pairs)} people)"
    )


if __name__ == "__main__":
    main()
