"""The simulated outdoor site: occluders, people and distractors in the mission's ENU frame.

A :class:`World` is plain, frozen data. :func:`sim.layout.seeded_world` lays one out from a
seed and a scenario inside a geofence (or straight from a :class:`~mission.spec.MissionSpec`,
whose hand-drawn obstacle structures it builds first); :meth:`World.from_objects`
assembles a hand-built scene (tests, demos). Every occluder carries its ground truth —
whether it is an occlusion and its platform label — computed from its parts by the
rules in :mod:`sim.labels`. :meth:`World.obstacles` is the ground robot's obstacle
layer, in the same type the planner reads from the mission's ``obstacles.geojson``.

Instance ids (1, 2, …) number every object once, occluders first; the renderer's
instance image uses them and ``0`` means ground or sky.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.ops import unary_union

from coglance.errors import SimulationError
from coglance.fleet.geo import Geofence, Obstacle, Obstacles
from coglance.labels import PlatformLabel
from coglance.sim.labels import classify
from coglance.sim.objects import Clothing, DistractorKind, OccluderKind, Placement, Posture
from coglance.sim.parts import Part, Role
from coglance.world import Scenario

__all__ = [
    "GENERATED_PREFIX",
    "WALK_CLEARANCE_M",
    "Distractor",
    "Occluder",
    "Person",
    "World",
]

#: Obstacle ids written by ``coglance sim obstacles`` start with this; a world built
#: from a mission regenerates those from its seed and builds every other one as a
#: hand-drawn site structure.
GENERATED_PREFIX = "sim-"
#: Parts whose bottom is at least this high can be walked under (canopies, roofs, jibs).
WALK_CLEARANCE_M = 0.6


def _outline(parts: Sequence[Part]) -> Polygon:
    """One polygon around a set of parts (their union, or its convex hull if split)."""
    u = unary_union([p.footprint for p in parts])
    if u.geom_type != "Polygon":
        u = u.convex_hull
    return u  # type: ignore[return-value]


def _ring(poly: Polygon) -> list[list[float]]:
    return [[round(x, 3), round(y, 3)] for x, y in np.asarray(poly.exterior.coords)[:-1]]


def _blocking(parts: Sequence[Part]) -> list[Polygon]:
    """Footprints of the parts the ground robot cannot walk through, merged."""
    feet = [
        p.footprint for p in parts if p.role is not Role.FLAT and p.base_up_m < WALK_CLEARANCE_M
    ]
    if not feet:
        return []
    u = unary_union(feet)
    polys = [u] if u.geom_type == "Polygon" else list(u.geoms)  # type: ignore[attr-defined]
    return [shapely.simplify(q, 0.02) for q in polys]


@dataclass(frozen=True, kw_only=True)
class Occluder:
    """An object that may hide space, with its ground truth.

    ``footprint`` is the outline seen from above (ENU metres), ``height_m`` the top of
    its highest part. ``is_occlusion``/``label``/``rule`` come from
    :func:`sim.labels.classify`; ``label`` is ``None`` for negatives. ``source`` is
    ``"generated"`` or ``"mission"``: a hand-drawn structure of the mission's obstacle
    layer, built on that feature (``layer_obstacle``) and keeping its id.
    """

    occluder_id: str
    instance_id: int
    kind: OccluderKind
    parts: tuple[Part, ...]
    is_occlusion: bool
    label: PlatformLabel | None
    rule: str
    footprint: Polygon
    height_m: float
    source: str = "generated"
    layer_obstacle: Obstacle | None = None

    @classmethod
    def of(
        cls,
        occluder_id: str,
        instance_id: int,
        kind: OccluderKind,
        parts: Sequence[Part],
        *,
        source: str = "generated",
        layer_obstacle: Obstacle | None = None,
    ) -> Occluder:
        if not parts:
            raise SimulationError(f"occluder {occluder_id!r} has no parts")
        v = classify(parts)
        return cls(
            occluder_id=occluder_id,
            instance_id=instance_id,
            kind=kind,
            parts=tuple(parts),
            is_occlusion=v.is_occlusion,
            label=v.label,
            rule=v.rule,
            footprint=_outline(parts),
            height_m=max(p.top_up_m for p in parts),
            source=source,
            layer_obstacle=layer_obstacle,
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.occluder_id,
            "instance_id": self.instance_id,
            "kind": self.kind.value,
            "is_occlusion": self.is_occlusion,
            "label": None if self.label is None else self.label.value,
            "rule": self.rule,
            "height_m": round(self.height_m, 3),
            "footprint_enu": _ring(self.footprint),
            "source": self.source,
        }


class _Placed:
    """What people and distractors share: an ENU ground point and parts above it."""

    instance_id: int
    east_m: float
    north_m: float
    parts: tuple[Part, ...]

    @property
    def height_m(self) -> float:
        return max(p.top_up_m for p in self.parts)

    @property
    def position(self) -> np.ndarray:
        """ENU ground point under it (``up = 0``)."""
        return np.array([self.east_m, self.north_m, 0.0])

    def _placed_json(self) -> dict[str, Any]:
        return {
            "instance_id": self.instance_id,
            "east_m": round(self.east_m, 3),
            "north_m": round(self.north_m, 3),
            "height_m": round(self.height_m, 3),
        }


@dataclass(frozen=True, kw_only=True)
class Person(_Placed):
    """A person to be found. ``host_id`` is the occluder they hide under/behind/inside."""

    person_id: str
    instance_id: int
    east_m: float
    north_m: float
    yaw_deg: float
    posture: Posture
    clothing: Clothing
    placement: Placement
    host_id: str | None
    parts: tuple[Part, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.person_id,
            **self._placed_json(),
            "yaw_deg": round(self.yaw_deg, 2),
            "posture": self.posture.value,
            "clothing": self.clothing.value,
            "placement": self.placement.value,
            "host_id": self.host_id,
        }


@dataclass(frozen=True, kw_only=True)
class Distractor(_Placed):
    """A person-sized object that is not a person (post, bag, crate, barrel)."""

    distractor_id: str
    instance_id: int
    kind: DistractorKind
    east_m: float
    north_m: float
    parts: tuple[Part, ...]

    def to_json(self) -> dict[str, Any]:
        return {"id": self.distractor_id, "kind": self.kind.value, **self._placed_json()}


#: What a world may be asked to look up by instance id.
WorldObject = Occluder | Person | Distractor


@dataclass(frozen=True, kw_only=True)
class World:
    """A simulated site.

    Parameters
    ----------
    occluders, people, distractors
        The objects; instance ids unique and ``>= 1``.
    ground_bounds
        ``(min_e, min_n, max_e, max_n)`` of the ground plane the renderer lays, ENU m.
    scenario, seed
        How it was generated (``None`` for hand-built worlds).
    fence
        The geofence it was generated in, if any.
    """

    occluders: tuple[Occluder, ...]
    people: tuple[Person, ...] = ()
    distractors: tuple[Distractor, ...] = ()
    ground_bounds: tuple[float, float, float, float] = (-100.0, -100.0, 100.0, 100.0)
    scenario: Scenario | None = None
    seed: int | None = None
    fence: Geofence | None = None
    _by_instance: dict[int, WorldObject] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        by: dict[int, WorldObject] = {}
        ids: set[str] = set()
        for obj in (*self.occluders, *self.people, *self.distractors):
            if obj.instance_id < 1 or obj.instance_id in by:
                raise SimulationError(f"instance id {obj.instance_id} is not unique and >= 1")
            by[obj.instance_id] = obj
            oid = _object_id(obj)
            if oid in ids:
                raise SimulationError(f"object id {oid!r} is used twice")
            ids.add(oid)
        object.__setattr__(self, "_by_instance", by)

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_objects(
        cls,
        *,
        occluders: Sequence[tuple[OccluderKind, Sequence[Part]]] = (),
        people: Sequence[dict[str, Any]] = (),
        distractors: Sequence[tuple[DistractorKind, Sequence[Part]]] = (),
        ground_bounds: tuple[float, float, float, float] = (-60.0, -60.0, 60.0, 60.0),
    ) -> World:
        """A hand-built world; ids and instance ids are assigned in order.

        ``people`` items are keyword dicts for :class:`Person` without the ids
        (``east_m, north_m, yaw_deg, posture, clothing, placement, host_id, parts``).
        """
        iid = 0
        occ = []
        for kind, parts in occluders:
            iid += 1
            occ.append(Occluder.of(f"{kind.value}-{iid:02d}", iid, kind, parts))
        dis = []
        for kind, parts in distractors:
            iid += 1
            p0 = parts[0]
            dis.append(
                Distractor(
                    distractor_id=f"distractor-{iid:02d}",
                    instance_id=iid,
                    kind=kind,
                    east_m=p0.east_m,
                    north_m=p0.north_m,
                    parts=tuple(parts),
                )
            )
        ppl = []
        for spec in people:
            iid += 1
            ppl.append(Person(person_id=f"person-{iid:02d}", instance_id=iid, **spec))
        return cls(
            occluders=tuple(occ),
            people=tuple(ppl),
            distractors=tuple(dis),
            ground_bounds=ground_bounds,
        )

    # -- queries ------------------------------------------------------------------
    @property
    def occlusions(self) -> tuple[Occluder, ...]:
        """The occluders that are occlusions (ground truth the planner should cover)."""
        return tuple(o for o in self.occluders if o.is_occlusion)

    def by_instance(self, instance_id: int) -> WorldObject | None:
        """The object drawn with ``instance_id`` in the renderer's instance image."""
        return self._by_instance.get(int(instance_id))

    def occluder(self, occluder_id: str) -> Occluder:
        for o in self.occluders:
            if o.occluder_id == occluder_id:
                return o
        raise KeyError(occluder_id)

    @property
    def max_instance_id(self) -> int:
        return max(self._by_instance, default=0)

    def label_counts(self) -> dict[str, int]:
        """How many occlusions carry each platform label."""
        out = {lab.value: 0 for lab in PlatformLabel}
        for o in self.occlusions:
            assert o.label is not None
            out[o.label.value] += 1
        return out

    def obstacles(self) -> Obstacles:
        """Everything the ground robot cannot walk through, as the planner's type.

        Mission structures keep their id, polygon, kind and height exactly as drawn;
        every generated object contributes the merged footprints of its parts that
        reach below :data:`WALK_CLEARANCE_M` (not markings or ground cover), under
        ids ``sim-<object id>`` (``.k`` suffixes when split). People are not obstacles.
        """
        items: list[Obstacle] = []
        for o in self.occluders:
            if o.layer_obstacle is not None:
                items.append(o.layer_obstacle)
                continue
            items += _obstacles_of(o.occluder_id, o.kind.value, o.parts)
        for d in self.distractors:
            items += _obstacles_of(d.distractor_id, d.kind.value, d.parts)
        return Obstacles(items=tuple(items))

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": None if self.scenario is None else self.scenario.value,
            "seed": self.seed,
            "ground_bounds_enu": [round(v, 3) for v in self.ground_bounds],
            "label_counts": self.label_counts(),
            "occluders": [o.to_json() for o in self.occluders],
            "people": [p.to_json() for p in self.people],
            "distractors": [d.to_json() for d in self.distractors],
        }


def _object_id(obj: WorldObject) -> str:
    if isinstance(obj, Occluder):
        return obj.occluder_id
    if isinstance(obj, Person):
        return obj.person_id
    return obj.distractor_id


def _obstacles_of(object_id: str, kind: str, parts: Sequence[Part]) -> list[Obstacle]:
    polys = _blocking(parts)
    if not polys:
        return []
    height = round(max(p.top_up_m for p in parts if p.base_up_m < WALK_CLEARANCE_M), 2)
    out = []
    for k, q in enumerate(polys):
        oid = f"{GENERATED_PREFIX}{object_id}" + (f".{k}" if len(polys) > 1 else "")
        out.append(Obstacle(obstacle_id=oid, polygon=q, height_m=height, kind=kind))
    return out
