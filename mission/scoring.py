"""Scoring a run against the simulated world's ground truth (the paper's system table).

For every true occlusion (an occluder that could hide a person, with its platform
label) the run is asked three things:

* **detected** — some occlusion the run planned for overlaps its footprint;
* **allocated** — the run's decision for that occlusion agrees with the true label
  (an abstention is dispatched to both robots, so it agrees with ``both``);
* **resolved** — the platforms the true label needs (``ground``: the ground robot;
  ``either``: either; ``both``: both) actually visited it.

People: a true person counts as **found** when a certified find lies within
``find_radius_m``; finds near no true person are **false finds**.

Pure: the truth comes in as plain :class:`TruthOcclusion` / :class:`TruthPerson`
records (the CLI wiring converts the simulator's world into them).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from shapely.geometry import Polygon

from coglance.labels import PlatformLabel

__all__ = [
    "OccScore",
    "RunScore",
    "TruthOcclusion",
    "TruthPerson",
    "footprint_overlap",
    "score_run",
]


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
    min_overlap: float = 0.2,
    find_radius_m: float = 2.5,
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
    found = sum(any(math.dist(f, pp.point_en) <= find_radius_m for f in finds) for pp in people)
    false = sum(not any(math.dist(f, pp.point_en) <= find_radius_m for pp in people) for f in finds)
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
        false_finds=false,
        tracks_planned=len(planned),
        tracks_unmatched=sum(p.occlusion_id not in used for p in planned),
        per_label=per,
    )
