"""Scoring a run against the simulated world's ground truth (the paper's system table).

For every true occlusion (an occluder that could hide a person, with its platform
label) the run is asked three things:

* **detected** — some occlusion the run planned for overlaps its footprint;
* **allocated** — the run's decision for that occlusion agrees with the true label
  (an abstention is dispatched to both robots, so it agrees with ``both``);
* **resolved** — the platforms the true label needs (``ground``: the ground robot;
  ``either``: either; ``both``: both) actually visited it.

People: each certified find is put on the nearest thing in the world a detector could
have taken for a person, within ``find_radius_m``: a true person, a person-sized
distractor or a piece of clutter (sign, rock, cone, ...). A true person counts as
**found** when a find was put on them; every other find is a **false find**. A find on a
rock 2 m from a person hidden in a thicket the drone cannot see into is false, though a
rule by distance alone would have counted it as finding that person; such finds are
also counted apart (``false_finds_near_people``).

Pure: the truth comes in as plain :class:`TruthOcclusion` / :class:`TruthPerson`
records (the CLI wiring converts the simulator's world into them).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from shapely.geometry import Point, Polygon

from coglance.labels import PlatformLabel

__all__ = [
    "FIND_RADIUS_M",
    "OccScore",
    "RunScore",
    "TruthObject",
    "TruthOcclusion",
    "TruthPerson",
    "footprint_overlap",
    "put_on",
    "score_run",
]


#: How near a find must be to a person (or an object) to be put on it, metres: the
#: sighting ledger's merge radius.
FIND_RADIUS_M = 2.5


@dataclass(frozen=True, kw_only=True)
class TruthOcclusion:
    occlusion_id: str
    footprint: Polygon
    label: PlatformLabel
    kind: str = ""


@dataclass(frozen=True, kw_only=True)
class TruthPerson:
    person_id: str
    point_en: tuple[float, float]
    placement: str = ""


@dataclass(frozen=True, kw_only=True)
class TruthObject:
    """Something that is not a person but may be taken for one: a distractor (bag,
    crate, post, ...) or clutter that hides nothing (sign, rock, cone, ...)."""

    object_id: str
    point_en: tuple[float, float]
    kind: str = ""
    #: Its ground outline, when it has one (a barrier is long): distances are to it.
    footprint: Polygon | None = None

    def distance_m(self, point_en: tuple[float, float]) -> float:
        if self.footprint is None:
            return math.dist(point_en, self.point_en)
        return float(self.footprint.distance(Point(point_en)))


@dataclass(frozen=True, kw_only=True)
class PlannedOcclusion:
    """An occlusion the run acted on: its footprint, decision, and who visited it."""

    occlusion_id: str
    footprint: Polygon
    label: PlatformLabel | None  # None = abstained → both
    visited_by: frozenset[str]  # robot kinds: "aerial", "ground"


@dataclass(frozen=True, kw_only=True)
class OccScore:
    truth_id: str
    label: PlatformLabel
    matched: str | None
    decided: str | None  # the matched track's label, "abstained", or None
    detected: bool
    allocated: bool
    resolved: bool


@dataclass(frozen=True, kw_only=True)
class RunScore:
    occlusions: tuple[OccScore, ...]
    people_total: int
    people_found: int
    false_finds: int
    tracks_planned: int
    tracks_unmatched: int
    per_label: Mapping[str, dict[str, int]] = field(default_factory=dict)
    #: False finds put on another object though within ``find_radius_m`` of a person.
    false_finds_near_people: int = 0
    #: Per find, in the order given: the id of the person or object it was put on
    #: (``None``: nothing within ``find_radius_m``).
    find_objects: tuple[str | None, ...] = ()

    @property
    def total(self) -> int:
        return len(self.occlusions)

    @property
    def detected(self) -> int:
        return sum(s.detected for s in self.occlusions)

    @property
    def allocated(self) -> int:
        return sum(s.allocated for s in self.occlusions)

    @property
    def resolved(self) -> int:
        return sum(s.resolved for s in self.occlusions)

    def as_dict(self) -> dict[str, object]:
        return {
            "occlusions": self.total,
            "detected": self.detected,
            "allocated": self.allocated,
            "resolved": self.resolved,
            "people": self.people_total,
            "people_found": self.people_found,
            "false_finds": self.false_finds,
            "false_finds_near_people": self.false_finds_near_people,
            "find_objects": list(self.find_objects),
            "tracks_planned": self.tracks_planned,
            "tracks_unmatched": self.tracks_unmatched,
            "per_label": dict(self.per_label),
        }


_NEEDS = {
    PlatformLabel.GROUND: ({"ground"},),
    PlatformLabel.EITHER: ({"ground"}, {"aerial"}),
    PlatformLabel.BOTH: ({"ground", "aerial"},),
}


def footprint_overlap(a: Polygon, b: Polygon) -> float:
    """Intersection over the smaller area: how a planned footprint matches a true one
    (a flat-cast screen can be much larger than the object and still be on it)."""
    if not a.intersects(b):
        return 0.0
    inter = a.intersection(b).area
    return inter / max(min(a.area, b.area), 1e-9)


def score_run(
    truth: Sequence[TruthOcclusion],
    planned: Sequence[PlannedOcclusion],
    people: Sequence[TruthPerson],
    finds: Iterable[tuple[float, float]],
    *,
    others: Sequence[TruthObject] = (),
    min_overlap: float = 0.2,
    find_radius_m: float = FIND_RADIUS_M,
) -> RunScore:
    """Score one run (see the module docstring).

    Parameters
    ----------
    truth
        The world's occlusions.
    planned
        The run's locked occlusion tracks with who visited them.
    people
        The world's people.
    finds
        Positions of the run's certified finds.
    others
        Distractors and clutter: a find nearer to one of them than to any person was
        not a find of that person.
    min_overlap
        Overlap (intersection over the smaller area) for a track to match a truth.
    """
    scores = []
    used: set[str] = set()
    for t in truth:
        best: tuple[float, PlannedOcclusion] | None = None
        for p in planned:
            ov = footprint_overlap(t.footprint, p.footprint)
            if ov >= min_overlap and (best is None or ov > best[0]):
                best = (ov, p)
        if best is None:
            scores.append(
                OccScore(
                    truth_id=t.occlusion_id,
                    label=t.label,
                    matched=None,
                    decided=None,
                    detected=False,
                    allocated=False,
                    resolved=False,
                )
            )
            continue
        p = best[1]
        used.add(p.occlusion_id)
        decided = PlatformLabel.BOTH if p.label is None else p.label
        resolved = any(need <= set(p.visited_by) for need in _NEEDS[t.label])
        scores.append(
            OccScore(
                truth_id=t.occlusion_id,
                label=t.label,
                matched=p.occlusion_id,
                decided="abstained" if p.label is None else p.label.value,
                detected=True,
                allocated=decided is t.label,
                resolved=resolved,
            )
        )
    finds = list(finds)
    on = [put_on(f, people, others, find_radius_m) for f in finds]
    person_ids = {pp.person_id for pp in people}
    found = len(person_ids & set(on))
    false_at = [f for f, o in zip(finds, on, strict=True) if o not in person_ids]
    near = sum(any(math.dist(f, pp.point_en) <= find_radius_m for pp in people) for f in false_at)
    per: dict[str, dict[str, int]] = {}
    for s in scores:
        d = per.setdefault(
            s.label.value, {"total": 0, "detected": 0, "allocated": 0, "resolved": 0}
        )
        d["total"] += 1
        d["detected"] += s.detected
        d["allocated"] += s.allocated
        d["resolved"] += s.resolved
    return RunScore(
        occlusions=tuple(scores),
        people_total=len(people),
        people_found=found,
        false_finds=len(false_at),
        tracks_planned=len(planned),
        tracks_unmatched=sum(p.occlusion_id not in used for p in planned),
        per_label=per,
        false_finds_near_people=near,
        find_objects=tuple(on),
    )


def put_on(
    find: tuple[float, float],
    people: Sequence[TruthPerson],
    others: Sequence[TruthObject],
    radius_m: float = FIND_RADIUS_M,
) -> str | None:
    """The id of the nearest person or object within ``radius_m`` of ``find`` (a person
    on a tie), or ``None``."""
    near = [(math.dist(find, p.point_en), 0, p.person_id) for p in people]
    near += [(o.distance_m(find), 1, o.object_id) for o in others]
    best = min((c for c in near if c[0] <= radius_m), default=None)
    return None if best is None else best[2]
