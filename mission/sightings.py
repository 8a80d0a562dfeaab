"""Person sightings, certified finds and active-perception requests.

Every person-detector output, georeferenced to an ENU ground point and decided by the
detection certifier, goes through :meth:`SightingLedger.observe`:

* a *certified* ``person`` is a find (merged with a find within ``merge_radius_m``) and
  resolves any open request near it;
* an *abstention* whose prediction set holds ``person`` (or whose top label is
  ``person``) raises an active-perception request — the ground robot is sent for a
  closer look — unless a find or an open request already covers that spot;
* a *certified* non-person seen by the ground robot near an open request resolves it
  as clear ("certified post", …);
* a decided sighting that excludes a person (a certified non-person, or an abstention
  whose set lacks ``person``) near a find *contests* it: conflicting views mean one of
  them is wrong, so the find stops standing as a person and a request sends the ground
  robot; only its certified answer settles that request (person: the find is
  *confirmed*; non-person: *retracted*); unsettled, the find stays contested;
* a sighting whose ground point is not known to within ``max_position_error_m`` (a far
  person seen from the ground robot's low camera: metres per pixel of box edge) is
  recorded as *imprecise* and changes nothing: a find or a request there would be in
  the wrong place, and it cannot settle a request it may not be near.

When the ground robot has stood at a request's viewpoint and nothing settled it,
:meth:`SightingLedger.visited` counts an attempt; after ``max_attempts`` the request is
closed as unresolved (reported, never silently dropped). :meth:`SightingLedger.looked`
records where its camera stood, so that the next attempt looks from another side.

Pure: no I/O, no clock.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from coglance.mission.decisions import Decision

__all__ = [
    "ActiveRequest",
    "Find",
    "FindStatus",
    "LedgerEvent",
    "RequestStatus",
    "SightingLedger",
    "SightingObservation",
]

PERSON = "person"


class RequestStatus(enum.Enum):
    OPEN = "open"  # raised, waiting for the ground robot
    FOUND = "found"  # a certified person settled it
    CLEAR = "clear"  # a certified non-person settled it
    UNRESOLVED = "unresolved"  # attempts used up without a certified answer


@dataclass(frozen=True, kw_only=True)
class SightingObservation:
    """One detection, georeferenced and decided."""

    point_en: tuple[float, float]
    decision: Decision
    robot_id: str
    view: str  # "aerial" | "ground"
    frame_id: str
    time_s: float
    camera_en: tuple[float, float]
    #: How far ``point_en`` may be from where the object stands (0 = exact, inf = the
    #: point sits at the horizon); see ``Pipeline.box_edge_error_px``.
    position_error_m: float = 0.0

    @property
    def distance_m(self) -> float:
        return math.dist(self.point_en, self.camera_en)


class FindStatus(enum.Enum):
    CERTIFIED = "certified"  # certified person, nothing against it
    CONTESTED = "contested"  # another view there said "not a person": the ground robot looks
    CONFIRMED = "confirmed"  # contested, then the ground robot certified a person there
    RETRACTED = "retracted"  # contested, then the ground robot certified a non-person there


@dataclass(kw_only=True)
class Find:
    """A certified person (and what was seen against it)."""

    find_id: str
    point_en: tuple[float, float]
    first: SightingObservation
    observations: list[SightingObservation] = field(default_factory=list)
    status: FindStatus = FindStatus.CERTIFIED
    #: Decided sightings there whose verdict excludes ``person``.
    contested_by: list[SightingObservation] = field(default_factory=list)
    #: The request that sent the ground robot to settle the contest.
    request_id: str | None = None

    @property
    def standing(self) -> bool:
        """Reported as a person: certified and uncontested, or confirmed from the ground."""
        return self.status in (FindStatus.CERTIFIED, FindStatus.CONFIRMED)


@dataclass(kw_only=True)
class ActiveRequest:
    """An uncertain sighting the ground robot must look at more closely."""

    request_id: str
    point_en: tuple[float, float]
    raised_by: SightingObservation
    status: RequestStatus = RequestStatus.OPEN
    attempts: int = 0
    resolved_by: SightingObservation | None = None
    observations: list[SightingObservation] = field(default_factory=list)
    #: Set for a contested find: only the ground robot's certified answer settles it.
    find_id: str | None = None
    #: Where the ground robot's camera stood for its looks (the next attempt's
    #: viewpoint is taken from another side).
    looked_from_en: list[tuple[float, float]] = field(default_factory=list)

    @property
    def open(self) -> bool:
        return self.status is RequestStatus.OPEN

    @property
    def look_distances_m(self) -> list[float]:
        """How far from the request's point the camera stood for each look."""
        return [math.dist(q, self.point_en) for q in self.looked_from_en]

    @property
    def task_request_id(self) -> str:
        """The id the planner's node uses (changes per attempt, so a re-visit is new)."""
        return self.request_id if self.attempts == 0 else f"{self.request_id}.{self.attempts}"


@dataclass(frozen=True, kw_only=True)
class LedgerEvent:
    """What an observation changed: ``kind`` is ``find``, ``find_seen``,
    ``request``, ``request_seen``, ``resolved``, ``uncertain``, ``imprecise``,
    ``contested``, ``ignored``."""

    kind: str
    ref: str | None
    detail: str


class SightingLedger:
    """Finds and requests across the mission.

    Parameters
    ----------
    merge_radius_m
        Sightings this close are the same person (or request).
    resolve_radius_m
        A certified answer this close to a request settles it.
    max_attempts
        Ground visits a request gets before it is closed as unresolved.
    request_views
        Views whose uncertain detections raise a request (default: the drone's). An
        uncertain detection from the ground robot is already the closer look a request
        would send it for: it raises none and is recorded as ``uncertain`` (reported),
        otherwise the robot's own doubts would keep it walking from one to the next.
    max_position_error_m
        Sightings with a larger ``position_error_m`` are only recorded (``imprecise``);
        default ``merge_radius_m``: a point less sure than that could not even be merged.
    """

    def __init__(
        self,
        *,
        merge_radius_m: float = 2.5,
        resolve_radius_m: float = 3.0,
        max_attempts: int = 2,
        request_views: tuple[str, ...] = ("aerial",),
        max_position_error_m: float | None = None,
    ) -> None:
        self.request_views = tuple(request_views)
        self.max_position_error_m = (
            merge_radius_m if max_position_error_m is None else float(max_position_error_m)
        )
        if not self.max_position_error_m >= 0.0:
            raise ValueError(
                f"max_position_error_m must be >= 0 metres, got {max_position_error_m}"
            )
        self.merge_radius_m = merge_radius_m
        self.resolve_radius_m = resolve_radius_m
        self.max_attempts = max_attempts
        self.finds: dict[str, Find] = {}
        self.requests: dict[str, ActiveRequest] = {}
        #: Abstained close-up ground detections (no request raised; reported).
        self.uncertain: list[SightingObservation] = []
        #: Sightings whose ground point was too unsure to act on (no find, no request).
        self.imprecise: list[SightingObservation] = []
        #: Decided sightings whose verdict excludes a person (they contest finds near them).
        self.dissent: list[SightingObservation] = []
        self._next_find = 1
        self._next_request = 1

    # -- queries --------------------------------------------------------------------
    def open_requests(self) -> list[ActiveRequest]:
        return [r for r in self.requests.values() if r.open]

    def people(self) -> list[Find]:
        """The finds reported as people (:attr:`Find.standing`)."""
        return [f for f in self.finds.values() if f.standing]

    def _near_find(self, p: tuple[float, float]) -> Find | None:
        best = None
        for f in self.finds.values():
            d = math.dist(p, f.point_en)
            if d <= self.merge_radius_m and (best is None or d < best[0]):
                best = (d, f)
        return None if best is None else best[1]

    def _near_open_request(self, p: tuple[float, float], radius: float) -> ActiveRequest | None:
        best = None
        for r in self.open_requests():
            d = math.dist(p, r.point_en)
            if d <= radius and (best is None or d < best[0]):
                best = (d, r)
        return None if best is None else best[1]

    def _near_settled_request(self, p: tuple[float, float]) -> ActiveRequest | None:
        for r in self.requests.values():
            if not r.open and math.dist(p, r.point_en) <= self.merge_radius_m:
                return r
        return None

    def request_by_task_id(self, task_request_id: str) -> ActiveRequest | None:
        for r in self.requests.values():
            if r.task_request_id == task_request_id:
                return r
        return None

    def _dissent_near(self, p: tuple[float, float]) -> list[SightingObservation]:
        return [o for o in self.dissent if math.dist(p, o.point_en) <= self.merge_radius_m]

    def _settled_by(self, obs: SightingObservation) -> ActiveRequest | None:
        """The open request a certified person settles: any near it, except that a
        contest needs the ground robot's answer (the drone already disagreed there)."""
        best = None
        for r in self.open_requests():
            if r.find_id is not None and obs.view != "ground":
                continue
            dist = math.dist(obs.point_en, r.point_en)
            if dist <= self.resolve_radius_m and (best is None or dist < best[0]):
                best = (dist, r)
        return None if best is None else best[1]

    def _contest(self, find: Find, obs: SightingObservation) -> list[LedgerEvent]:
        """Another view near ``find`` excluded a person: unless the ground robot already
        confirmed it, the find stops standing and the ground robot is sent to look."""
        find.contested_by.append(obs)
        if find.status is not FindStatus.CERTIFIED:
            return [LedgerEvent(kind="ignored", ref=find.find_id, detail=find.status.value)]
        find.status = FindStatus.CONTESTED
        what = obs.decision.label or f"set {list(obs.decision.prediction_set)}"
        out = [
            LedgerEvent(
                kind="contested",
                ref=find.find_id,
                detail=f"{what} by {obs.robot_id} ({obs.view}) "
                f"{math.dist(obs.point_en, find.point_en):.1f} m from it",
            )
        ]
        req = self._near_open_request(find.point_en, self.merge_radius_m)
        if req is not None:
            req.find_id = find.find_id
            find.request_id = req.request_id
            return out
        rid = f"r{self._next_request}"
        self._next_request += 1
        self.requests[rid] = ActiveRequest(
            request_id=rid,
            point_en=find.point_en,
            raised_by=find.first,
            observations=[find.first, obs],
            find_id=find.find_id,
        )
        find.request_id = rid
        out.append(LedgerEvent(kind="request", ref=rid, detail=f"contested find {find.find_id}"))
        return out

    # -- updates --------------------------------------------------------------------
    def observe(self, obs: SightingObservation) -> list[LedgerEvent]:
        d = obs.decision
        out: list[LedgerEvent] = []
        if not obs.position_error_m <= self.max_position_error_m:
            self.imprecise.append(obs)
            what = d.label if d.label is not None else f"abstained, set {list(d.prediction_set)}"
            return [
                LedgerEvent(
                    kind="imprecise",
                    ref=None,
                    detail=f"{what} ({obs.view}) {obs.distance_m:.1f} m away: its ground point "
                    f"is only known to ±{obs.position_error_m:.1f} m "
                    f"(> {self.max_position_error_m:.1f} m)",
                )
            ]
        if d.label == PERSON:
            find = self._near_find(obs.point_en)
            if find is None:
                fid = f"p{self._next_find}"
                self._next_find += 1
                find = Find(find_id=fid, point_en=obs.point_en, first=obs, observations=[obs])
                self.finds[fid] = find
                out.append(LedgerEvent(kind="find", ref=fid, detail=f"certified by {obs.robot_id}"))
                for other in self._dissent_near(find.point_en):
                    out += self._contest(find, other)
            else:
                find.observations.append(obs)
                if find.status is FindStatus.RETRACTED and obs.view == "ground":
                    find.status = FindStatus.CONFIRMED  # the ground robot's latest word
                out.append(LedgerEvent(kind="find_seen", ref=find.find_id, detail=obs.robot_id))
            while (req := self._settled_by(obs)) is not None:
                req.status = RequestStatus.FOUND
                req.resolved_by = obs
                req.observations.append(obs)
                contest = self.finds.get(req.find_id or "")
                if contest is not None and contest.status is FindStatus.CONTESTED:
                    contest.status = FindStatus.CONFIRMED
                out.append(
                    LedgerEvent(
                        kind="resolved",
                        ref=req.request_id,
                        detail=f"found: certified person by {obs.robot_id} ({find.find_id})",
                    )
                )
            return out
        if d.label is not None:
            # A certified non-person: settles a request only if the ground robot saw it,
            # and contests a certified find near it.
            self.dissent.append(obs)
            req = self._near_open_request(obs.point_en, self.resolve_radius_m)
            if req is not None and obs.view == "ground":
                req.status = RequestStatus.CLEAR
                req.resolved_by = obs
                req.observations.append(obs)
                contest = self.finds.get(req.find_id or "")
                if contest is not None and contest.status is FindStatus.CONTESTED:
                    contest.status = FindStatus.RETRACTED
                out.append(
                    LedgerEvent(
                        kind="resolved", ref=req.request_id, detail=f"clear: certified {d.label}"
                    )
                )
                return out
            find = self._near_find(obs.point_en)
            if find is not None:
                return out + self._contest(find, obs)
            out.append(LedgerEvent(kind="ignored", ref=None, detail=f"certified {d.label}"))
            return out
        # Abstained.
        if PERSON not in d.prediction_set and d.top_label != PERSON:
            self.dissent.append(obs)
            find = self._near_find(obs.point_en)
            if find is not None:
                return out + self._contest(find, obs)
            out.append(
                LedgerEvent(kind="ignored", ref=None, detail=f"set {list(d.prediction_set)}")
            )
            return out
        if self._near_find(obs.point_en) is not None:
            out.append(LedgerEvent(kind="ignored", ref=None, detail="near a certified find"))
            return out
        req = self._near_open_request(obs.point_en, self.merge_radius_m)
        if req is not None:
            req.observations.append(obs)
            out.append(LedgerEvent(kind="request_seen", ref=req.request_id, detail=obs.robot_id))
            return out
        settled = self._near_settled_request(obs.point_en)
        if settled is not None:
            settled.observations.append(obs)
            out.append(
                LedgerEvent(
                    kind="ignored",
                    ref=settled.request_id,
                    detail=f"already looked at ({settled.status.value})",
                )
            )
            return out
        if obs.view not in self.request_views:
            self.uncertain.append(obs)
            out.append(
                LedgerEvent(
                    kind="uncertain",
                    ref=None,
                    detail=f"abstained ({obs.view}) at {obs.distance_m:.1f} m: set "
                    f"{list(d.prediction_set)}, confidence {d.confidence:.2f}",
                )
            )
            return out
        rid = f"r{self._next_request}"
        self._next_request += 1
        self.requests[rid] = ActiveRequest(
            request_id=rid, point_en=obs.point_en, raised_by=obs, observations=[obs]
        )
        out.append(
            LedgerEvent(
                kind="request",
                ref=rid,
                detail=f"abstained ({obs.view}): set {list(d.prediction_set)}, "
                f"confidence {d.confidence:.2f}",
            )
        )
        return out

    def looked(self, request_id: str, from_en: tuple[float, float]) -> None:
        """The ground robot took a frame for this request from ``from_en`` (ENU m)."""
        req = self.requests[request_id]
        p = (float(from_en[0]), float(from_en[1]))
        if not req.looked_from_en or math.dist(req.looked_from_en[-1], p) > 0.5:
            req.looked_from_en.append(p)

    def visited(self, request_id: str) -> LedgerEvent | None:
        """The ground robot has looked from the request's viewpoint.

        Returns the resulting event when the request is still open afterwards: another
        attempt (``request``, the planner gets a new node) or ``resolved`` as
        unresolved when the attempts are used up; ``None`` if it was already settled.
        """
        req = self.requests[request_id]
        if not req.open:
            return None
        req.attempts += 1
        if req.attempts >= self.max_attempts:
            req.status = RequestStatus.UNRESOLVED
            dists = req.look_distances_m
            seen = (
                f" (looked from {len(dists)} stand{'s' if len(dists) != 1 else ''}, "
                + ", ".join(f"{m:.1f}" for m in dists)
                + " m away; no certified answer)"
                if dists
                else " (no frame from it)"
            )
            return LedgerEvent(
                kind="resolved",
                ref=request_id,
                detail=f"unresolved after {req.attempts} ground visits{seen}",
            )
        return LedgerEvent(
            kind="request", ref=request_id, detail=f"attempt {req.attempts + 1} (closer look)"
        )
