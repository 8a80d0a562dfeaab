"""Laying out a world: scenario recipes and seeded placement inside a geofence.

Objects are placed biggest first by rejection sampling. Separate objects keep a gap
(:data:`GAP_M`) between their footprints, canopies included, so a free-standing crown
never overhangs another object's wall (the label rules are per object); exceptions are
deliberate: trees in a clump may overlap crowns, containers in a row and wall runs
touch — they stay separate instances. People are placed last, in the open, under a
cover, behind a screen or inside a thicket, according to the scenario's mix.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.affinity import scale
from shapely.geometry import Point, Polygon

from coglance.errors import SimulationError
from coglance.fleet.geo import Geofence, Obstacles
from coglance.sim.labels import Rule
from coglance.sim.objects import (
    Clothing,
    DistractorKind,
    OccluderKind,
    Placement,
    Posture,
    build_distractor,
    build_occluder,
    container,
    person,
    structure,
)
from coglance.sim.parts import Part, Role
from coglance.sim.world import GENERATED_PREFIX, Distractor, Occluder, Person, World
from coglance.world import Scenario, WorldSource

__all__ = ["GAP_M", "RECIPES", "Recipe", "generate_world", "seeded_world"]

#: Minimum gap between separate objects' footprints (m).
GAP_M = 0.6
#: Radius kept free around each robot's start (m).
START_CLEAR_M = 4.0
#: How far past the fence the ground plane reaches (m).
GROUND_MARGIN_M = 80.0
_K = OccluderKind
_D = DistractorKind


@dataclass(frozen=True, kw_only=True)
class Recipe:
    """Expected counts per hectare of every kind, and the people's mix."""

    brush: bool
    occluders: dict[OccluderKind, float]
    container_rows: float
    tree_clumps: float
    tree_row_spacing_m: float | None
    negatives: dict[OccluderKind, float]
    distractors: dict[DistractorKind, float]
    people: float
    clothing: dict[Clothing, float]
    placement: dict[Placement, float]
    crouching: float


RECIPES: dict[Scenario, Recipe] = {
    Scenario.CONSTRUCTION: Recipe(
        brush=False,
        occluders={
            _K.BUILDING: 3.0,
            _K.SHELTER_OVER_VEHICLE: 2.5,
            _K.TREE_OVER_WALL: 4.0,
            _K.TREE_OVER_STRUCTURE: 3.0,
            _K.SHELTER: 4.0,
            _K.THICKET: 3.0,
            _K.TRAILER: 4.0,
            _K.EXCAVATOR: 2.0,
            _K.VEHICLE: 9.0,
            _K.WALL: 18.0,
            _K.STACK: 12.0,
            _K.TREE: 6.0,
            _K.HEDGE: 3.0,
        },
        container_rows=6.0,
        tree_clumps=0.0,
        tree_row_spacing_m=7.0,
        negatives={
            _K.MARKING: 18.0,
            _K.POLE: 8.0,
            _K.BARRIER: 6.0,
            _K.LOW_STACK: 8.0,
            _K.CONE: 10.0,
            _K.SIGN: 4.0,
            _K.SMALL_BUSH: 8.0,
            _K.ROCK: 4.0,
            _K.LOW_PLANT: 4.0,
        },
        distractors={
            _D.BARREL: 6.0,
            _D.BULK_BAG: 5.0,
            _D.CRATE: 5.0,
            _D.POST: 4.0,
            _D.DUFFEL_BAG: 2.0,
        },
        people=10.0,
        clothing={Clothing.HIVIS: 0.45, Clothing.PLAIN: 0.4, Clothing.CAMOUFLAGE: 0.15},
        placement={
            Placement.OPEN: 0.3,
            Placement.UNDER_CANOPY: 0.25,
            Placement.BEHIND_SCREEN: 0.35,
            Placement.INSIDE_THICKET: 0.1,
        },
        crouching=0.4,
    ),
    Scenario.BRUSH: Recipe(
        brush=True,
        occluders={
            _K.BUILDING: 1.0,
            _K.TREE_OVER_WALL: 3.0,
            _K.TREE_OVER_STRUCTURE: 2.0,
            _K.THICKET: 11.0,
            _K.CRATE_LARGE: 8.0,
            _K.VEHICLE: 2.0,
            _K.SHELTER: 2.0,
            _K.WALL: 9.0,
            _K.BOULDER: 10.0,
            _K.HEDGE: 12.0,
            _K.TREE: 8.0,
        },
        container_rows=0.0,
        tree_clumps=8.0,
        tree_row_spacing_m=None,
        negatives={
            _K.SMALL_BUSH: 30.0,
            _K.LOW_PLANT: 20.0,
            _K.ROCK: 14.0,
            _K.STUMP: 8.0,
            _K.POLE: 3.0,
            _K.SIGN: 2.0,
        },
        distractors={
            _D.POST: 5.0,
            _D.CRATE: 6.0,
            _D.DUFFEL_BAG: 5.0,
            _D.BULK_BAG: 2.0,
            _D.BARREL: 2.0,
        },
        people=10.0,
        clothing={Clothing.CAMOUFLAGE: 0.6, Clothing.PLAIN: 0.3, Clothing.HIVIS: 0.1},
        placement={
            Placement.OPEN: 0.2,
            Placement.UNDER_CANOPY: 0.25,
            Placement.BEHIND_SCREEN: 0.2,
            Placement.INSIDE_THICKET: 0.35,
        },
        crouching=0.5,
    ),
}


class _Site:
    """Free space bookkeeping: footprints placed so far, checked by bounding box first."""

    def __init__(self, region: shapely.Geometry, rng: np.random.Generator) -> None:
        self.region = region
        shapely.prepare(region)
        self.rng = rng
        self.polys: list[Polygon] = []
        self.cores: list[Polygon | None] = []  # tree crowns' cores; None for others
        self.bounds = np.zeros((0, 4))

    def point(self, tries: int = 64) -> tuple[float, float] | None:
        x0, y0, x1, y1 = self.region.bounds
        xs = self.rng.uniform(x0, x1, tries)
        ys = self.rng.uniform(y0, y1, tries)
        ok = shapely.contains_xy(self.region, xs, ys)
        if not ok.any():
            return None
        i = int(np.argmax(ok))
        return float(xs[i]), float(ys[i])

    def fits(self, poly: Polygon, *, gap: float = GAP_M, core: Polygon | None = None) -> bool:
        """Whether ``poly`` lies in the region and ``gap`` clear of everything placed.

        With ``core`` (a tree crown's inner part), other trees' crowns may overlap
        ``poly`` as long as the cores stay apart.
        """
        if not self.region.contains(poly):
            return False
        if not len(self.polys):
            return True
        b = poly.bounds
        near = np.nonzero(
            (self.bounds[:, 0] <= b[2] + gap)
            & (self.bounds[:, 2] >= b[0] - gap)
            & (self.bounds[:, 1] <= b[3] + gap)
            & (self.bounds[:, 3] >= b[1] - gap)
        )[0]
        for i in near:
            other_core = self.cores[i]
            if core is not None and other_core is not None:
                if core.intersects(other_core):
                    return False
            elif poly.distance(self.polys[i]) < gap:
                return False
        return True

    def add(self, poly: Polygon, *, core: Polygon | None = None) -> None:
        self.polys.append(poly)
        self.cores.append(core)
        self.bounds = np.vstack([self.bounds, poly.bounds])


def _outline(parts: Sequence[Part]) -> Polygon:
    u = shapely.union_all([p.footprint for p in parts])
    return u if u.geom_type == "Polygon" else u.convex_hull  # type: ignore[return-value]


def _crown_core(parts: Sequence[Part]) -> Polygon | None:
    crowns = [p for p in parts if p.role is Role.CANOPY]
    trunk = [p for p in parts if p.role is Role.THIN]
    if not crowns or not trunk:
        return None
    big = max(crowns, key=lambda p: p.footprint.area)
    t = trunk[0]
    return scale(big.footprint, 0.45, 0.45, origin=(t.east_m, t.north_m))  # type: ignore[return-value]


class _Builder:
    def __init__(self, site: _Site, recipe: Recipe, rng: np.random.Generator) -> None:
        self.site = site
        self.recipe = recipe
        self.rng = rng
        self.occluders: list[Occluder] = []
        self.distractors: list[Distractor] = []
        self.people: list[Person] = []
        self.counts: Counter[str] = Counter()
        self.next_iid = 1

    def _id(self, stem: str) -> str:
        self.counts[stem] += 1
        return f"{stem}-{self.counts[stem]:02d}"

    def _iid(self) -> int:
        self.next_iid += 1
        return self.next_iid - 1

    def add_occluder(
        self,
        kind: OccluderKind,
        parts: Sequence[Part],
        *,
        core: Polygon | None = None,
        **kw: object,
    ) -> Occluder:
        occ = Occluder.of(self._id(kind.value), self._iid(), kind, parts, **kw)  # type: ignore[arg-type]
        self.site.add(occ.footprint, core=core)
        self.occluders.append(occ)
        return occ

    def try_place(self, kind: OccluderKind, *, tries: int = 30) -> Occluder | None:
        for _ in range(tries):
            pt = self.site.point()
            if pt is None:
                return None
            yaw = float(self.rng.uniform(0, 360))
            parts = build_occluder(kind, self.rng, pt[0], pt[1], yaw, brush=self.recipe.brush)
            outline = _outline(parts)
            core = _crown_core(parts) if kind is OccluderKind.TREE else None
            if self.site.fits(outline, core=core):
                return self.add_occluder(kind, parts, core=core)
        return None

    def container_row(self, *, tries: int = 30) -> None:
        n = int(self.rng.integers(2, 5))
        for _ in range(tries):
            pt = self.site.point()
            if pt is None:
                return
            yaw = float(self.rng.uniform(0, 360))
            long = bool(self.rng.random() < 0.35)
            step = 2.44 + float(self.rng.uniform(0.05, 0.4))
            rows = []
            for k in range(n):
                y = math.radians(yaw)
                d = (k - (n - 1) / 2) * step
                e, nn = pt[0] + d * math.cos(y), pt[1] - d * math.sin(y)
                rows.append(container(self.rng, e, nn, yaw, long=long))
            whole = shapely.union_all([_outline(p) for p in rows]).convex_hull
            if self.site.fits(whole):  # type: ignore[arg-type]
                for parts in rows:
                    occ = Occluder.of(
                        self._id("container"), self._iid(), OccluderKind.CONTAINER, parts
                    )
                    self.occluders.append(occ)
                self.site.add(whole)  # type: ignore[arg-type]
                return

    def wall_run(self, *, tries: int = 30) -> None:
        """One to three wall segments end to end (touching, separate instances)."""
        n = int(self.rng.choice([1, 1, 2, 3]))
        for _ in range(tries):
            pt = self.site.point()
            if pt is None:
                return
            yaw = float(self.rng.uniform(0, 360))
            segs, at = [], 0.0
            for _k in range(n):
                length = float(self.rng.uniform(2.5, 6.0))
                y = math.radians(yaw)
                c = at + length / 2
                e, nn = pt[0] + c * math.sin(y), pt[1] + c * math.cos(y)
                parts = build_occluder(
                    OccluderKind.WALL, self.rng, e, nn, yaw, brush=self.recipe.brush
                )
                segs.append(parts)
                at += parts[0].length_m + float(self.rng.uniform(0.0, 0.1))
            whole = shapely.union_all([_outline(p) for p in segs]).convex_hull
            if self.site.fits(whole):  # type: ignore[arg-type]
                for parts in segs:
                    self.occluders.append(
                        Occluder.of(self._id("wall"), self._iid(), OccluderKind.WALL, parts)
                    )
                self.site.add(whole)  # type: ignore[arg-type]
                return

    def tree_clump(self) -> None:
        pt = self.site.point()
        if pt is None:
            return
        for _ in range(int(self.rng.integers(2, 6))):
            for _try in range(12):
                ang, r = self.rng.uniform(0, 2 * math.pi), self.rng.uniform(0, 6.0)
                e, n = pt[0] + r * math.cos(ang), pt[1] + r * math.sin(ang)
                parts = build_occluder(
                    OccluderKind.TREE, self.rng, e, n, 0.0, brush=self.recipe.brush
                )
                core = _crown_core(parts)
                if self.site.fits(_outline(parts), core=core):
                    self.add_occluder(OccluderKind.TREE, parts, core=core)
                    break

    def tree_row(self, fence_region: shapely.Geometry, spacing: float) -> None:
        """Trees along the fence, a few metres inside it."""
        inner = fence_region.buffer(-4.0)
        if inner.is_empty:
            return
        rings = (
            [inner.exterior] if inner.geom_type == "Polygon" else [g.exterior for g in inner.geoms]
        )
        for ring in rings:
            length = ring.length
            s = float(self.rng.uniform(0, spacing))
            while s < length:
                if self.rng.random() < 0.4:  # gaps in the row
                    p = ring.interpolate(s)
                    parts = build_occluder(OccluderKind.TREE, self.rng, p.x, p.y, 0.0)
                    core = _crown_core(parts)
                    if self.site.fits(_outline(parts), core=core):
                        self.add_occluder(OccluderKind.TREE, parts, core=core)
                s += spacing * float(self.rng.uniform(0.8, 1.3))

    def distractor(self, kind: DistractorKind, *, tries: int = 20) -> None:
        for _ in range(tries):
            pt = self.site.point()
            if pt is None:
                return
            parts = build_distractor(kind, self.rng, pt[0], pt[1], float(self.rng.uniform(0, 360)))
            outline = _outline(parts)
            if self.site.fits(outline, gap=0.5):
                iid = self._iid()
                self.distractors.append(
                    Distractor(
                        distractor_id=self._id(kind.value),
                        instance_id=iid,
                        kind=kind,
                        east_m=pt[0],
                        north_m=pt[1],
                        parts=parts,
                    )
                )
                self.site.add(outline)
                return

    # -- people -------------------------------------------------------------------
    def person(self, placement: Placement) -> None:
        r = self.recipe
        clothing = _choice(self.rng, r.clothing)
        posture = Posture.CROUCHING if self.rng.random() < r.crouching else Posture.STANDING
        yaw = float(self.rng.uniform(0, 360))
        spot = self._spot(placement, posture)
        if spot is None:
            placement = Placement.OPEN
            spot = self._spot(placement, posture)
            if spot is None:
                return
        (e, n), host, posture = spot
        parts = person(self.rng, e, n, yaw, posture=posture, clothing=clothing)
        self.people.append(
            Person(
                person_id=self._id("person"),
                instance_id=self._iid(),
                east_m=e,
                north_m=n,
                yaw_deg=yaw,
                posture=posture,
                clothing=clothing,
                placement=placement,
                host_id=None if host is None else host.occluder_id,
                parts=parts,
            )
        )
        self.site.add(Point(e, n).buffer(0.4, quad_segs=2))  # type: ignore[arg-type]

    def _hosts(self, rules: tuple[str, ...]) -> list[Occluder]:
        return [o for o in self.occluders if o.rule in rules]

    def _free_of_others(
        self, e: float, n: float, host: Occluder | None, radius: float = 0.35
    ) -> bool:
        me = Point(e, n).buffer(radius, quad_segs=2)
        if not self.site.region.contains(me):
            return False
        for o in self.occluders:
            if o is host:
                continue
            if o.footprint.distance(me) < 0.2 and any(p.role is not Role.FLAT for p in o.parts):
                return False
        for d in self.distractors:
            if any(p.footprint.distance(me) < 0.2 for p in d.parts):
                return False
        return not any(Point(p.east_m, p.north_m).distance(me) < 0.6 for p in self.people)

    def _spot(
        self, placement: Placement, posture: Posture
    ) -> tuple[tuple[float, float], Occluder | None, Posture] | None:
        rng = self.rng
        if placement is Placement.OPEN:
            for _ in range(30):
                pt = self.site.point()
                if pt is not None and self.site.fits(Point(pt).buffer(0.4, quad_segs=2), gap=1.0):  # type: ignore[arg-type]
                    return pt, None, posture
            return None
        if placement is Placement.UNDER_CANOPY:
            hosts = self._hosts((Rule.COVER, Rule.COVER_OVER_SCREEN))
            rng.shuffle(hosts)  # type: ignore[arg-type]
            for host in hosts[:6]:
                covers = [p for p in host.parts if p.role is Role.CANOPY]
                big = max(covers, key=lambda p: p.footprint.area)
                inner = big.footprint.buffer(-1.0)
                if inner.is_empty:
                    continue
                solid = [p.footprint for p in host.parts if p.role is not Role.CANOPY]
                for _ in range(15):
                    x0, y0, x1, y1 = inner.bounds
                    e, n = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
                    if not inner.contains(Point(e, n)):
                        continue
                    me = Point(e, n).buffer(0.4, quad_segs=2)
                    if any(f.distance(me) < 0.15 for f in solid) or not self._free_of_others(
                        e, n, host
                    ):
                        continue
                    clear = big.base_up_m
                    post = (
                        Posture.STANDING
                        if posture is Posture.STANDING and clear >= 1.95
                        else Posture.CROUCHING
                    )
                    return (e, n), host, post
            return None
        if placement is Placement.BEHIND_SCREEN:
            hosts = self._hosts((Rule.SCREEN,))
            rng.shuffle(hosts)  # type: ignore[arg-type]
            for host in hosts[:6]:
                ring = host.footprint.buffer(float(rng.uniform(0.45, 0.75)), quad_segs=4).exterior
                for _ in range(10):
                    p = ring.interpolate(float(rng.uniform(0, ring.length)))
                    if self._free_of_others(p.x, p.y, host):
                        tall = max(q.top_up_m for q in host.parts)
                        post = posture if tall >= 1.9 else Posture.CROUCHING
                        return (float(p.x), float(p.y)), host, post
            return None
        hosts = self._hosts((Rule.INTERIOR,))
        rng.shuffle(hosts)  # type: ignore[arg-type]
        for host in hosts[:6]:
            dense = [p for p in host.parts if p.role is Role.DENSE]
            if not dense:
                continue
            big = max(dense, key=lambda p: p.footprint.area)
            r = 0.2 * big.extents_m()[0]
            for _ in range(8):
                e = big.east_m + float(rng.uniform(-r, r))
                n = big.north_m + float(rng.uniform(-r, r))
                if self._free_of_others(e, n, host):
                    post = posture if big.top_up_m >= 1.95 else Posture.CROUCHING
                    return (e, n), host, post
        return None


def _choice(rng: np.random.Generator, weights: dict) -> object:  # type: ignore[type-arg]
    keys = list(weights)
    p = np.array([weights[k] for k in keys], float)
    return keys[int(rng.choice(len(keys), p=p / p.sum()))]


def _count(rng: np.random.Generator, per_ha: float, area_ha: float, density: float) -> int:
    return int(rng.poisson(per_ha * area_ha * density))


def seeded_world(
    mission: WorldSource | None = None,
    *,
    fence: Geofence | None = None,
    scenario: Scenario | None = None,
    seed: int | None = None,
    structures: Obstacles | None = None,
    keep_clear: Iterable[tuple[float, float]] = (),
    density: float | None = None,
    people_per_ha: float | None = None,
) -> World:
    """Lay out a world from a seed (the one way to make a simulated world).

    Parameters
    ----------
    mission
        Take the fence, scenario, seed, hand-drawn structures (obstacle features
        whose id does not start with :data:`GENERATED_PREFIX`) and the robots'
        start positions (kept clear) from this mission. Explicit keywords override.
    fence
        The region to fill (its allowed area, exclusions removed).
    scenario, seed
        Scenario type and seed; the same three inputs always give the same world.
    structures
        Site structures to build first (their ids, kinds and heights are kept).
    keep_clear
        ``(east_m, north_m)`` points to keep free of objects (robot starts).
    density
        Multiplies every object count (1.0 = the scenario's defaults); ``None``: the
        mission's ``[world] density``, else 1.0.
    people_per_ha
        Expected people per hectare instead of the scenario's default (10); ``None``:
        the mission's ``[world] people_per_ha``, else the default.
    """
    starts: list[tuple[float, float]] = list(keep_clear)
    if mission is not None:
        fence = fence if fence is not None else mission.geofence
        scenario = scenario if scenario is not None else mission.world.scenario
        seed = seed if seed is not None else mission.world.seed
        density = density if density is not None else mission.world.density
        if people_per_ha is None:
            people_per_ha = mission.world.people_per_ha
        if structures is None:
            structures = Obstacles(
                items=tuple(
                    o for o in mission.obstacles if not o.obstacle_id.startswith(GENERATED_PREFIX)
                )
            )
        starts += [r.start_en for r in mission.robots]
    if fence is None or scenario is None or seed is None:
        raise SimulationError("seeded_world needs a mission, or a fence, a scenario and a seed")
    return generate_world(
        fence=fence,
        scenario=scenario,
        seed=int(seed),
        structures=structures if structures is not None else Obstacles(),
        keep_clear=starts,
        density=1.0 if density is None else density,
        people_per_ha=people_per_ha,
    )


def generate_world(
    *,
    fence: Geofence,
    scenario: Scenario,
    seed: int,
    structures: Obstacles,
    keep_clear: Sequence[tuple[float, float]],
    density: float = 1.0,
    people_per_ha: float | None = None,
) -> World:
    """Lay out a world (see :func:`seeded_world`, which fills these in from a mission)."""
    if not density > 0:
        raise SimulationError(f"density must be > 0, got {density}")
    recipe = RECIPES[scenario]
    rng = np.random.default_rng([int(seed), list(Scenario).index(scenario), 7])
    region = fence.region.buffer(-0.5)
    if region.is_empty:
        raise SimulationError("the geofence leaves no room for a world")
    site = _Site(region, rng)
    b = _Builder(site, recipe, rng)
    for s in structures:
        okind, parts = structure(s.polygon, kind=s.kind, height_m=s.height_m, rng=rng)
        occ = Occluder.of(s.obstacle_id, b._iid(), okind, parts, source="mission", layer_obstacle=s)
        b.occluders.append(occ)
        site.add(s.polygon.buffer(0.5))  # type: ignore[arg-type]
    for e, n in keep_clear:
        site.add(Point(e, n).buffer(START_CLEAR_M, quad_segs=4))  # type: ignore[arg-type]

    area_ha = region.area / 1e4
    if recipe.tree_row_spacing_m is not None:
        # a sparser site has sparser rows: spacing grows as density falls
        b.tree_row(fence.region, recipe.tree_row_spacing_m / min(density, 1.0))
    for _ in range(_count(rng, recipe.container_rows, area_ha, density)):
        b.container_row()
    for _ in range(_count(rng, recipe.tree_clumps, area_ha, density)):
        b.tree_clump()
    for kind, per_ha in recipe.occluders.items():
        for _ in range(_count(rng, per_ha, area_ha, density)):
            if kind is OccluderKind.WALL:
                b.wall_run()
            else:
                b.try_place(kind)
    for kind, per_ha in recipe.negatives.items():
        for _ in range(_count(rng, per_ha, area_ha, density)):
            b.try_place(kind, tries=10)
    for dkind, per_ha in recipe.distractors.items():
        for _ in range(_count(rng, per_ha, area_ha, density)):
            b.distractor(dkind)
    # An explicit people density is what it says; the recipe's default scales with the rest.
    if people_per_ha is None:
        n_people = _count(rng, recipe.people, area_ha, density)
    else:
        n_people = _count(rng, people_per_ha, area_ha, 1.0)
    for _ in range(max(1, n_people)):
        b.person(_choice(rng, recipe.placement))  # type: ignore[arg-type]

    x0, y0, x1, y1 = fence.region.bounds
    m = GROUND_MARGIN_M
    return World(
        occluders=tuple(b.occluders),
        people=tuple(b.people),
        distractors=tuple(b.distractors),
        ground_bounds=(x0 - m, y0 - m, x1 + m, y1 + m),
        scenario=scenario,
        seed=int(seed),
        fence=fence,
    )
