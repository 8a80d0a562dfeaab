"""What the team knows: occlusion tracks, sightings, and which planner task serves which.

:class:`Knowledge` takes each frame's decided observations (:mod:`mission.pipeline`),
fuses them (:class:`~mission.occlusion_map.OcclusionMap`,
:class:`~mission.sightings.SightingLedger`), logs what changed, and turns tracks and
requests into planner tasks, remembering which task serves which occlusion or request
so that visits can be explained and scored.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from coglance.fleet.geo import Geofence
from coglance.fleet.tasks import OcclusionTarget, Request, Task, build_tasks
from coglance.mission.events import EventLog
from coglance.mission.occlusion_map import FusionParams, OcclusionMap
from coglance.mission.pipeline import FrameResult
from coglance.mission.scoring import PlannedOcclusion
from coglance.mission.sightings import SightingLedger

__all__ = ["Knowledge"]


class Knowledge:
    """Tracks, sightings and the task mapping of one run."""

    def __init__(
        self, fence: Geofence, events: EventLog, fusion: FusionParams | None = None
    ) -> None:
        self.events = events
        self.occlusions = OcclusionMap(fence, fusion or FusionParams())
        self.ledger = SightingLedger()
        self.task_of_occlusion: dict[str, list[str]] = {}
        self.request_task: dict[str, str] = {}  # task_id -> request id
        self.perception_ms: list[float] = []

    def absorb(self, res: FrameResult, *, executing: bool) -> tuple[list[str], list[str]]:
        """Fuse a frame's observations; return (new occlusion tracks, new requests)."""
        self.perception_ms.append(res.perception_ms)
        new, _updated = self.occlusions.add(res.occlusions, executing=executing)
        self.events.emit(
            "prediction",
            frame_id=res.frame_id,
            robot=res.robot_id,
            view=res.view,
            occlusions=[
                {
                    "probs": [round(p, 4) for p in o.probs],
                    "decision": o.decision.kind.value,
                    "label": o.decision.label,
                    "set": list(o.decision.prediction_set),
                    "area_m2": round(o.footprint.area, 1),
                }
                for o in res.occlusions
            ],
            detections=[
                {
                    "point": [round(s.point_en[0], 2), round(s.point_en[1], 2)],
                    "decision": s.decision.kind.value,
                    "label": s.decision.label,
                    "top": s.decision.top_label,
                    "set": list(s.decision.prediction_set),
                    "confidence": round(s.decision.confidence, 4),
                }
                for s in res.sightings
            ],
            raw_occlusions=res.raw_occlusions,
            raw_detections=res.raw_detections,
            perception_ms=round(res.perception_ms, 2),
            new_tracks=new,
        )
        new_requests: list[str] = []
        for s in res.sightings:
            for ev in self.ledger.observe(s):
                if ev.kind in (
                    "find",
                    "request",
                    "resolved",
                    "uncertain",
                    "imprecise",
                    "contested",
                ):
                    self.events.emit(
                        ev.kind if ev.kind != "resolved" else "request_resolved",
                        ref=ev.ref,
                        detail=ev.detail,
                        robot=s.robot_id,
                        view=s.view,
                        point=[round(s.point_en[0], 2), round(s.point_en[1], 2)],
                        decision=s.decision.kind.value,
                        confidence=round(s.decision.confidence, 4),
                        guarantee=s.decision.guarantee,
                        frame_id=s.frame_id,
                    )
                if ev.kind == "request" and ev.ref is not None:
                    new_requests.append(ev.ref)
        return new, new_requests

    def certification_event(self, oid: str) -> None:
        t = self.occlusions.tracks[oid]
        d = t.decision
        self.events.emit(
            "certification",
            occlusion=oid,
            decision=d.kind.value,
            label=d.label,
            top=d.top_label,
            set=list(d.prediction_set),
            confidence=round(d.confidence, 4),
            guarantee=d.guarantee,
            centroid=[round(c, 2) for c in t.centroid_en],
            area_m2=round(t.footprint.area, 1),
            observations=len(t.observations),
        )

    def tasks_for(self, oids: list[str], request_ids: list[str]) -> list[Task]:
        targets = []
        for oid in oids:
            t = self.occlusions.tracks[oid]
            targets.append(
                OcclusionTarget(
                    occlusion_id=oid,
                    footprint=t.footprint,
                    label=t.label,
                    prediction_set=t.prediction_set,
                )
            )
        reqs = []
        for rid in request_ids:
            r = self.ledger.requests[rid]
            reqs.append(
                Request(
                    request_id=r.task_request_id,
                    point_en=r.point_en,
                    looked_from_en=tuple(r.looked_from_en),
                )
            )
        tasks = list(build_tasks(targets, reqs))
        for task in tasks:
            if task.reason.startswith("occlusion:"):
                self.task_of_occlusion.setdefault(task.source_id, []).append(task.task_id)
            else:
                base = task.source_id.split(".")[0]
                self.request_task[task.task_id] = base
        return tasks

    def planned_occlusions(
        self, visits: Iterable[tuple[str, str]], kind_of: Mapping[str, str]
    ) -> list[PlannedOcclusion]:
        """Locked tracks with the robot kinds that visited their tasks.

        ``visits`` are ``(task_id, robot_id)``; ``kind_of`` maps robot ids to kinds.
        """
        visited_by: dict[str, set[str]] = {}
        for task_id, robot_id in visits:
            visited_by.setdefault(task_id, set()).add(kind_of.get(robot_id, robot_id))
        out = []
        for t in self.occlusions.locked():
            kinds: set[str] = set()
            for tid in self.task_of_occlusion.get(t.occlusion_id, []):
                kinds |= visited_by.get(tid, set())
            out.append(
                PlannedOcclusion(
                    occlusion_id=t.occlusion_id,
                    footprint=t.footprint,
                    label=t.label,
                    visited_by=frozenset(kinds),
                )
            )
        return out
