"""The run directory's products: ``report.md``, ``map.png``, ``mission.plan``,
``ground_route.geojson`` and ``summary.json``.

Everything here is derived from the finished run's record (the event log is
written as the run goes); a scored run also gets the comparison with the world's
ground truth.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coglance.fleet.mission_plan import save_mission_plan
from coglance.mission.run_types import RunRecord
from coglance.mission.scoring import FIND_RADIUS_M, RunScore, TruthPerson

__all__ = ["LABEL_COLOURS", "summary_data", "write_map", "write_report"]

LABEL_COLOURS = {
    "ground": "#18b4c8",
    "either": "#e3c21a",
    "both": "#d03cc8",
    "abstained": "#8a8a8a",
}


#: What summary.json keeps of each in-flight replacement.
_REPLACEMENT_FIELDS = (
    "revision",
    "intended_index",
    "reported_index",
    "continued_index",
    "corrected",
    "reflown",
    "skipped",
    "continued",
    "latency_ms",
)


def _pct(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    xs = sorted(values)
    k = min(len(xs) - 1, max(0, round(q * (len(xs) - 1))))
    return float(xs[k])


def summary_data(record: RunRecord, *, score: RunScore | None = None) -> dict[str, Any]:
    """Plain-data summary of a finished run (``summary.json``; also what the report shows)."""
    s = record.summary
    locked = record.knowledge.occlusions.locked()
    decisions: dict[str, int] = {}
    for t in locked:
        key = t.label.value if t.label is not None else "abstained"
        decisions[key] = decisions.get(key, 0) + 1
    certified = sum(1 for t in locked if t.decision.kind.value == "certified")
    reqs = list(record.knowledge.ledger.requests.values())
    replan_ms = s.plan_latency_ms[1:]
    upload_ms = [p["latency_ms"] for p in s.replans]
    visits_by_robot: dict[str, int] = {}
    for v in s.visits:
        visits_by_robot[v.robot_id] = visits_by_robot.get(v.robot_id, 0) + 1
    data: dict[str, Any] = {
        "mission": record.spec.name,
        "final_state": s.final_state.value,
        "reason": s.reason,
        "mission_time_s": round(s.mission_time_s, 1),
        "reflown_viewpoints": s.reflown_viewpoints,
        "skipped_viewpoints": s.skipped_viewpoints,
        "speedup": record.speedup,
        "occlusions": {
            "planned": len(locked),
            "by_decision": decisions,
            "certified": certified,
            "abstained": decisions.get("abstained", 0),
        },
        "plan_revisions": len(s.plans),
        "visits": visits_by_robot,
        "unresolved_tasks": sorted(set(s.unresolved_tasks)),
        "ground_degraded": s.ground_degraded,
        "finds": [
            {
                "id": f.find_id,
                "point_en": [round(c, 2) for c in f.point_en],
                "robot": f.first.robot_id,
                "view": f.first.view,
                "confidence": round(f.first.decision.confidence, 4),
                "guarantee": f.first.decision.guarantee,
                "sightings": len(f.observations),
                "status": f.status.value,
                "standing": f.standing,
                "contested_by": [
                    {
                        "robot": o.robot_id,
                        "view": o.view,
                        "label": o.decision.label,
                        "set": list(o.decision.prediction_set),
                    }
                    for o in f.contested_by
                ],
                "request": f.request_id,
            }
            for f in record.knowledge.ledger.finds.values()
        ],
        "imprecise_sightings": [
            {
                "robot": o.robot_id,
                "view": o.view,
                "point_en": [round(c, 2) for c in o.point_en],
                "distance_m": round(o.distance_m, 1),
                "position_error_m": round(o.position_error_m, 1)
                if o.position_error_m != float("inf")
                else None,
                "label": o.decision.label,
                "set": list(o.decision.prediction_set),
            }
            for o in record.knowledge.ledger.imprecise
        ],
        "requests": [
            {
                "id": r.request_id,
                "point_en": [round(c, 2) for c in r.point_en],
                "raised_by": r.raised_by.robot_id,
                "raised_view": r.raised_by.view,
                "raised_set": list(r.raised_by.decision.prediction_set),
                "raised_confidence": round(r.raised_by.decision.confidence, 4),
                "status": r.status.value,
                "attempts": r.attempts,
                "looked_from_en": [[round(c, 2) for c in q] for q in r.looked_from_en],
                "look_distances_m": [round(m, 1) for m in r.look_distances_m],
                "resolved_by": None if r.resolved_by is None else r.resolved_by.robot_id,
                "resolved_view": None if r.resolved_by is None else r.resolved_by.view,
            }
            for r in reqs
        ],
        "in_flight_replacements": [{k: p[k] for k in _REPLACEMENT_FIELDS} for p in s.replans],
        "replan_latency_ms": {
            "median": None if not replan_ms else round(statistics.median(replan_ms), 1),
            "p95": None if not replan_ms else round(_pct(replan_ms, 0.95) or 0.0, 1),
            "count": len(replan_ms),
        },
        "first_plan_latency_ms": None if not s.plan_latency_ms else round(s.plan_latency_ms[0], 1),
        "replacement_upload_ms": {
            "median": None if not upload_ms else round(statistics.median(upload_ms), 1),
            "p95": _pct(upload_ms, 0.95),
        },
        "perception_ms_per_frame": {
            "median": None if not s.perception_ms else round(statistics.median(s.perception_ms), 2),
            "p95": None if not s.perception_ms else round(_pct(s.perception_ms, 0.95) or 0.0, 2),
            "frames": len(s.perception_ms),
        },
    }
    if score is not None:
        data["score"] = score.as_dict()
        # the standing finds were scored in ledger order: what each was put on
        on = iter(score.find_objects)
        for f in data["finds"]:
            if f["standing"]:
                f["in_world"] = next(on, None)
    return data


def _in_world(find: dict[str, Any]) -> str:
    if not find["standing"]:
        return "(not reported)"
    return find.get("in_world") or "nothing"


def write_map(
    record: RunRecord,
    path: Path,
    *,
    people: Sequence[TruthPerson] = (),
    title: str | None = None,
) -> Path:
    """Fence, obstacles, occlusions by decision, flown and walked tracks, finds, requests."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    spec = record.spec
    fig, ax = plt.subplots(figsize=(9, 8), dpi=110)
    fence = spec.geofence
    for poly in fence.inclusion_polygons:
        ax.plot(*poly.exterior.xy, color="black", lw=1.5)
    for c in fence.inclusion_circles:
        ax.plot(*c.as_polygon().exterior.xy, color="black", lw=1.5)
    for poly in fence.exclusion_polygons:
        ax.fill(*poly.exterior.xy, color="#ff6b6b", alpha=0.25, hatch="//", ec="#c00")
    for c in fence.exclusion_circles:
        ax.fill(*c.as_polygon().exterior.xy, color="#ff6b6b", alpha=0.25, hatch="//", ec="#c00")
    for o in spec.obstacles:
        ax.fill(*o.polygon.exterior.xy, color="#555555", alpha=0.35, lw=0)
    for t in record.knowledge.occlusions.locked():
        key = t.label.value if t.label is not None else "abstained"
        fp = t.footprint
        ax.fill(*fp.exterior.xy, color=LABEL_COLOURS[key], alpha=0.55, ec="black", lw=0.4)
        ax.annotate(t.occlusion_id, t.centroid_en, fontsize=5, ha="center", va="center")
    tr = record.summary.drone_track
    if tr:
        ax.plot(
            [p[1] for p in tr], [p[2] for p in tr], color="#1f4fd8", lw=0.8, label="drone flown"
        )
    gt = record.summary.ground_track
    if gt:
        ax.plot(
            [p[1] for p in gt], [p[2] for p in gt], color="#1b9e3e", lw=1.4, label="ground walked"
        )
    for f in record.knowledge.ledger.finds.values():
        if f.standing:
            ax.plot(*f.point_en, marker="*", ms=14, color="red", mec="black", ls="none")
        else:  # contested or retracted: not reported as a person
            ax.plot(*f.point_en, marker="*", ms=14, mfc="none", mec="red", ls="none")
        ax.annotate(f.find_id, f.point_en, xytext=(4, 4), textcoords="offset points", fontsize=7)
    for r in record.knowledge.ledger.requests.values():
        mk = {"found": "o", "clear": "s", "unresolved": "X", "open": "D"}[r.status.value]
        ax.plot(*r.point_en, marker=mk, ms=9, mfc="none", mec="#ff8c00", mew=2, ls="none")
        ax.annotate(
            r.request_id, r.point_en, xytext=(4, -9), textcoords="offset points", fontsize=7
        )
    for p in people:
        ax.plot(*p.point_en, marker="x", ms=9, color="black", mew=2, ls="none")
    handles = [Patch(color=c, label=k) for k, c in LABEL_COLOURS.items()]
    extra = [
        plt.Line2D([], [], color="#1f4fd8", label="drone flown"),
        plt.Line2D([], [], color="#1b9e3e", lw=1.4, label="ground walked"),
        plt.Line2D([], [], marker="*", color="red", ls="none", ms=10, label="certified person"),
        plt.Line2D(
            [],
            [],
            marker="*",
            mfc="none",
            mec="red",
            ls="none",
            ms=10,
            label="contested / retracted find",
        ),
        plt.Line2D(
            [],
            [],
            marker="o",
            mfc="none",
            mec="#ff8c00",
            ls="none",
            label="active-perception request",
        ),
    ]
    if people:
        extra.append(
            plt.Line2D([], [], marker="x", color="black", ls="none", label="true person (sim)")
        )
    ax.legend(handles=handles + extra, loc="upper left", fontsize=7, framealpha=0.85)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title or f"{spec.name}: {record.summary.final_state.value}")
    ax.grid(alpha=0.2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join("" if v is None else str(v) for v in r) + " |")
    return out


def write_report(
    record: RunRecord,
    run_dir: Path,
    *,
    score: RunScore | None = None,
    people: Sequence[TruthPerson] = (),
) -> dict[str, Any]:
    """Write every product of the run into ``run_dir``; return the summary data."""
    run_dir = Path(run_dir)
    data = summary_data(record, score=score)
    (run_dir / "summary.json").write_text(json.dumps(data, indent=2) + "\n")
    write_map(record, run_dir / "map.png", people=people)
    s = record.summary
    if s.aerial_missions:
        save_mission_plan(
            run_dir / "mission.plan",
            s.aerial_missions[-1],
            record.spec.frame,
            fence=record.spec.geofence,
            cruise_speed_m_s=record.spec.aerial[0].cruise_speed_m_s,
        )
    if s.ground_routes:
        (run_dir / "ground_route.geojson").write_text(
            json.dumps(s.ground_routes[-1].to_geojson(), indent=2) + "\n"
        )
    lines = [
        f"# Co-GLANCE run: {record.spec.name}",
        "",
        f"**Outcome:** {data['final_state']} — {data['reason']}. Mission time "
        f"{data['mission_time_s']:.0f} s (simulation speed-up ×{data['speedup']:g}).",
        "",
        "## Summary",
        "",
    ]
    occ = data["occlusions"]
    perc = data["perception_ms_per_frame"]
    rl = data["replan_latency_ms"]
    reqs = data["requests"]
    lines += _md_table(
        ["figure", "value"],
        [
            ["occlusions planned", occ["planned"]],
            ["… by decision", ", ".join(f"{k} {v}" for k, v in sorted(occ["by_decision"].items()))],
            [
                "… certified singletons / abstained (both dispatched)",
                f"{occ['certified']} / {occ['abstained']}",
            ],
            ["plan revisions", data["plan_revisions"]],
            ["visits", ", ".join(f"{k} {v}" for k, v in data["visits"].items())],
            ["certified people (reported)", sum(f["standing"] for f in data["finds"])],
            [
                "… contested by another view (ground robot sent): confirmed / retracted / "
                "still contested",
                " / ".join(
                    str(sum(f["status"] == st for f in data["finds"]))
                    for st in ("confirmed", "retracted", "contested")
                ),
            ],
            [
                "sightings too far to place (imprecise; not acted on)",
                len(data["imprecise_sightings"]),
            ],
            ["active-perception requests", len(reqs)],
            [
                "… resolved (found / clear / unresolved / open)",
                " / ".join(
                    str(sum(r["status"] == st for r in reqs))
                    for st in ("found", "clear", "unresolved", "open")
                ),
            ],
            [
                "in-flight mission replacements (continued as intended; moved past what "
                "was flown during the upload)",
                f"{len(data['in_flight_replacements'])} "
                f"({sum(p['continued'] for p in data['in_flight_replacements'])}; "
                f"{sum(p['corrected'] for p in data['in_flight_replacements'])})",
            ],
            [
                "sweep viewpoints flown twice / skipped",
                f"{data['reflown_viewpoints']} / {data['skipped_viewpoints']}",
            ],
            ["first plan latency (ms)", data["first_plan_latency_ms"]],
            [
                "re-plan latency median / p95 (ms)",
                f"{rl['median']} / {rl['p95']} ({rl['count']} re-plans)",
            ],
            [
                "in-flight upload + verify median / p95 (ms)",
                "{median} / {p95}".format(**data["replacement_upload_ms"]),
            ],
            [
                "perception ms/frame median / p95",
                f"{perc['median']} / {perc['p95']} ({perc['frames']} frames)",
            ],
            ["unresolved tasks", ", ".join(data["unresolved_tasks"]) or "none"],
            ["ground robot lost (degraded)", "yes" if data["ground_degraded"] else "no"],
        ],
    )
    if score is not None:
        sc = data["score"]
        lines += ["", "## Against the simulated world's ground truth", ""]
        lines += _md_table(
            ["", "count"],
            [
                ["true occlusions", sc["occlusions"]],
                ["detected (a planned occlusion overlaps it)", sc["detected"]],
                ["allocated correctly (decision = true label; abstained = both)", sc["allocated"]],
                ["resolved (visited by the platforms its label needs)", sc["resolved"]],
                ["people found / present", f"{sc['people_found']} / {sc['people']}"],
                [
                    "false finds (on a distractor, clutter or nothing; of them beside a "
                    "person they were not on)",
                    f"{sc['false_finds']} ({sc['false_finds_near_people']})",
                ],
                ["planned occlusions matching no true one", sc["tracks_unmatched"]],
            ],
        )
        lines += ["", "Per true label:", ""]
        lines += _md_table(
            ["label", "total", "detected", "allocated", "resolved"],
            [
                [k, v["total"], v["detected"], v["allocated"], v["resolved"]]
                for k, v in sorted(sc["per_label"].items())
            ],
        )
    lines += ["", "## Certified people", ""]
    if data["finds"]:
        world = score is not None
        lines += _md_table(
            ["id", "position (E, N m)", "by", "view", "confidence", "guarantee", "status"]
            + ([f"in the world (nearest within {FIND_RADIUS_M:g} m)"] if world else []),
            [
                [
                    f["id"],
                    f["point_en"],
                    f["robot"],
                    f["view"],
                    f["confidence"],
                    ", ".join(f"{k}={v}" for k, v in f["guarantee"].items()) or "—",
                    f["status"]
                    + (
                        " (against: "
                        + ", ".join(
                            f"{c['label'] or c['set']} by {c['robot']}" for c in f["contested_by"]
                        )
                        + ")"
                        if f["contested_by"]
                        else ""
                    ),
                ]
                + ([_in_world(f)] if world else [])
                for f in data["finds"]
            ],
        )
    else:
        lines.append("None.")
    lines += ["", "## Active-perception requests", ""]
    if reqs:
        lines += _md_table(
            [
                "id",
                "position (E, N m)",
                "raised by",
                "set",
                "confidence",
                "status",
                "ground visits",
                "looked from (m away)",
                "settled by",
            ],
            [
                [
                    r["id"],
                    r["point_en"],
                    f"{r['raised_by']} ({r['raised_view']})",
                    r["raised_set"],
                    r["raised_confidence"],
                    r["status"],
                    r["attempts"],
                    ", ".join(f"{m:.1f}" for m in r["look_distances_m"]) or "—",
                    None
                    if r["resolved_by"] is None
                    else f"{r['resolved_by']} ({r['resolved_view']})",
                ]
                for r in reqs
            ],
        )
    else:
        lines.append("None.")
    lines += ["", "## Who visited what", ""]
    by_task: dict[str, list[str]] = {}
    for v in s.visits:
        by_task.setdefault(v.task_id, []).append(f"{v.robot_id} @ {v.time_s:.0f} s")
    rows = []
    for t in record.knowledge.occlusions.locked():
        d = t.decision
        label = d.label or f"abstained {list(d.prediction_set)}"
        tasks = record.knowledge.task_of_occlusion.get(t.occlusion_id, [])
        rows.append(
            [
                t.occlusion_id,
                label,
                f"{d.confidence:.2f}",
                ", ".join(tasks),
                "; ".join(x for tid in tasks for x in by_task.get(tid, [])) or "not visited",
            ]
        )
    lines += _md_table(["occlusion", "decision", "confidence", "tasks", "visited by"], rows)
    lines += [
        "",
        "## Files",
        "",
        "- `events.jsonl` — every transition, prediction, certification, plan, upload, request",
        "- `map.png` — fence, obstacles, occlusions by decision, tracks, finds, requests",
        "- `mission.plan` — the last aerial mission (QGroundControl)",
        "- `ground_route.geojson` — the last ground route",
        "- `summary.json` — the figures above, machine-readable",
        "",
    ]
    (run_dir / "report.md").write_text("\n".join(lines))
    return data
