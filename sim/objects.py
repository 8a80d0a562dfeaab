"""Builders for every kind of object in the simulated world, as tuples of parts.

Each builder takes an ``rng`` (for sizes and colours) and a pose, and returns the
parts in ENU metres. Sizes follow real objects (ISO containers, vehicles, street trees,
chaparral thickets, people); the label of an occluder is *not* set here but computed
from its parts by :func:`sim.labels.classify`.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence

import numpy as np
from shapely.geometry import Polygon

from sim.parts import Part, Role, Shape, Surface

__all__ = [
    "Clothing",
    "DistractorKind",
    "OccluderKind",
    "Placement",
    "Posture",
    "build_distractor",
    "build_occluder",
    "person",
    "structure",
]

RGB = tuple[float, float, float]


class OccluderKind(enum.Enum):
    """Object kinds that may hide space (occlusions) and the negatives that do not."""

    # occluders
    TREE = "tree"
    THICKET = "thicket"
    HEDGE = "hedge"
    WALL = "wall"
    CONTAINER = "container"
    TRAILER = "trailer"
    VEHICLE = "vehicle"
    EXCAVATOR = "excavator"
    BUILDING = "building"
    SHELTER = "shelter"
    STACK = "stack"
    BOULDER = "boulder"
    CRATE_LARGE = "large-crate"
    TREE_OVER_WALL = "tree-over-wall"
    TREE_OVER_STRUCTURE = "tree-over-structure"
    SHELTER_OVER_VEHICLE = "shelter-over-vehicle"
    # site structures from a mission's obstacle layer
    TANK = "tank"
    CRANE = "crane"
    STRUCTURE = "structure"
    # negatives: visible objects that hide no person-sized space
    SMALL_BUSH = "small-bush"
    LOW_PLANT = "low-plant"
    POLE = "pole"
    ROCK = "rock"
    MARKING = "marking"
    STUMP = "stump"
    BARRIER = "barrier"
    LOW_STACK = "low-stack"
    CONE = "cone"
    SIGN = "sign"


class DistractorKind(enum.Enum):
    """Person-sized things a detector could mistake for a person."""

    POST = "post"
    BULK_BAG = "bulk-bag"
    CRATE = "crate"
    BARREL = "barrel"
    DUFFEL_BAG = "duffel-bag"


class Posture(enum.Enum):
    STANDING = "standing"
    CROUCHING = "crouching"


class Clothing(enum.Enum):
    PLAIN = "plain"
    HIVIS = "hivis"
    CAMOUFLAGE = "camouflage"


class Placement(enum.Enum):
    """Where a person was put relative to the occluders."""

    OPEN = "open"
    UNDER_CANOPY = "under-canopy"
    BEHIND_SCREEN = "behind-screen"
    INSIDE_THICKET = "inside-thicket"


# -- colours ------------------------------------------------------------------------

_GREENS: tuple[RGB, ...] = (
    (0.32, 0.5, 0.22),
    (0.25, 0.42, 0.2),
    (0.4, 0.55, 0.25),
    (0.3, 0.45, 0.3),
)
_OLIVES: tuple[RGB, ...] = (
    (0.42, 0.45, 0.26),
    (0.36, 0.4, 0.24),
    (0.5, 0.5, 0.3),
    (0.33, 0.36, 0.22),
)
_BARK: tuple[RGB, ...] = ((0.4, 0.3, 0.22), (0.35, 0.3, 0.26), (0.5, 0.42, 0.33))
_CONTAINER: tuple[RGB, ...] = (
    (0.65, 0.15, 0.12),
    (0.12, 0.3, 0.6),
    (0.15, 0.45, 0.25),
    (0.85, 0.45, 0.1),
    (0.6, 0.6, 0.6),
    (0.75, 0.7, 0.55),
    (0.45, 0.2, 0.4),
)
_VEHICLE: tuple[RGB, ...] = (
    (0.9, 0.9, 0.9),
    (0.15, 0.15, 0.17),
    (0.7, 0.1, 0.1),
    (0.2, 0.3, 0.55),
    (0.55, 0.55, 0.58),
    (0.9, 0.75, 0.1),
    (0.3, 0.4, 0.3),
)
_CONCRETE: tuple[RGB, ...] = ((0.75, 0.74, 0.7), (0.62, 0.6, 0.58), (0.82, 0.8, 0.74))
_BRICK: tuple[RGB, ...] = ((0.62, 0.3, 0.22), (0.7, 0.45, 0.35), (0.55, 0.35, 0.3))
_WOOD: tuple[RGB, ...] = ((0.62, 0.48, 0.3), (0.5, 0.38, 0.25), (0.72, 0.6, 0.42))
_STONE: tuple[RGB, ...] = ((0.6, 0.57, 0.52), (0.5, 0.47, 0.42), (0.68, 0.64, 0.58))
_SHIRTS: tuple[RGB, ...] = (
    (0.8, 0.2, 0.2),
    (0.2, 0.35, 0.7),
    (0.9, 0.9, 0.9),
    (0.15, 0.15, 0.15),
    (0.3, 0.6, 0.3),
    (0.85, 0.75, 0.3),
    (0.5, 0.3, 0.6),
    (0.6, 0.6, 0.65),
    (0.9, 0.5, 0.2),
)
_TROUSERS: tuple[RGB, ...] = (
    (0.2, 0.25, 0.4),
    (0.12, 0.12, 0.12),
    (0.55, 0.5, 0.38),
    (0.35, 0.35, 0.35),
)
_SKIN: tuple[RGB, ...] = (
    (0.95, 0.78, 0.65),
    (0.8, 0.6, 0.45),
    (0.55, 0.38, 0.28),
    (0.4, 0.28, 0.2),
)


def _pick(rng: np.random.Generator, palette: Sequence[RGB], jitter: float = 0.06) -> RGB:
    c = np.asarray(palette[int(rng.integers(len(palette)))])
    c = np.clip(c * (1.0 + rng.uniform(-jitter, jitter, 3)), 0.02, 1.0)
    return (float(c[0]), float(c[1]), float(c[2]))


def _seed(rng: np.random.Generator) -> int:
    return int(rng.integers(2**31 - 1))


def _offset(e: float, n: float, yaw_deg: float, along: float, across: float) -> tuple[float, float]:
    y = math.radians(yaw_deg)
    return (
        e + along * math.sin(y) + across * math.cos(y),
        n + along * math.cos(y) - across * math.sin(y),
    )


def _box(
    e: float,
    n: float,
    *,
    length: float,
    width: float,
    height: float,
    role: Role,
    surface: Surface,
    color: RGB,
    yaw: float = 0.0,
    base: float = 0.0,
) -> Part:
    return Part(
        shape=Shape.BOX,
        east_m=e,
        north_m=n,
        base_up_m=base,
        length_m=length,
        width_m=width,
        height_m=height,
        yaw_deg=yaw,
        role=role,
        surface=surface,
        color_rgb=color,
    )


def _cyl(
    e: float, n: float, *, diameter: float, height: float, role: Role, surface: Surface, color: RGB
) -> Part:
    return Part(
        shape=Shape.CYLINDER,
        east_m=e,
        north_m=n,
        length_m=diameter,
        width_m=diameter,
        height_m=height,
        role=role,
        surface=surface,
        color_rgb=color,
    )


def _blob(
    rng: np.random.Generator,
    e: float,
    n: float,
    *,
    length: float,
    width: float,
    height: float,
    base: float,
    role: Role,
    color: RGB,
    yaw: float,
    surface: Surface = Surface.FOLIAGE,
    lumpiness: float = 0.22,
    underside: float = 1.0,
) -> Part:
    return Part(
        shape=Shape.ELLIPSOID,
        east_m=e,
        north_m=n,
        base_up_m=base,
        length_m=length,
        width_m=width,
        height_m=height,
        yaw_deg=yaw,
        role=role,
        surface=surface,
        color_rgb=color,
        lumpiness=lumpiness,
        underside=underside,
        seed=_seed(rng),
    )


# -- occluders ----------------------------------------------------------------------


def tree(
    rng: np.random.Generator,
    e: float,
    n: float,
    *,
    crown_m: float | None = None,
    clearance_m: float | None = None,
    palette: Sequence[RGB] = _GREENS,
) -> tuple[Part, ...]:
    """A trunk and a crown (one to three lobes) with walkable clearance beneath."""
    crown = crown_m if crown_m is not None else float(rng.uniform(3.0, 6.5))
    clear = clearance_m if clearance_m is not None else float(rng.uniform(1.5, 2.8))
    depth = float(rng.uniform(0.55, 0.9)) * crown
    trunk_d = float(np.clip(crown * 0.06, 0.18, 0.45))
    flat = float(rng.uniform(0.15, 0.35))  # crowns are flatter underneath than on top
    color = _pick(rng, palette)
    yaw = float(rng.uniform(0, 180))
    parts = [
        _cyl(
            e,
            n,
            diameter=trunk_d,
            height=clear + depth * 0.5,
            role=Role.THIN,
            surface=Surface.BARK,
            color=_pick(rng, _BARK),
        ),
        _blob(
            rng,
            e,
            n,
            length=crown,
            width=crown * float(rng.uniform(0.8, 1.0)),
            height=depth,
            base=clear,
            role=Role.CANOPY,
            color=color,
            yaw=yaw,
            underside=flat,
        ),
    ]
    for _ in range(int(rng.integers(0, 3))):
        ang = rng.uniform(0, 2 * math.pi)
        r = crown * float(rng.uniform(0.15, 0.3))
        size = crown * float(rng.uniform(0.5, 0.7))
        parts.append(
            _blob(
                rng,
                e + r * math.cos(ang),
                n + r * math.sin(ang),
                length=size,
                width=size * 0.9,
                height=depth * 0.7,
                base=clear + depth * float(rng.uniform(0.1, 0.3)),
                role=Role.CANOPY,
                color=color,
                yaw=float(rng.uniform(0, 180)),
                underside=flat,
            )
        )
    return tuple(parts)


def thicket(
    rng: np.random.Generator,
    e: float,
    n: float,
    *,
    size_m: float | None = None,
    palette: Sequence[RGB] = _OLIVES,
) -> tuple[Part, ...]:
    """A dense bush mass from the ground: two to four overlapping foliage lobes."""
    size = size_m if size_m is not None else float(rng.uniform(2.6, 5.5))
    height = float(rng.uniform(1.5, 2.6))
    color = _pick(rng, palette)
    yaw = float(rng.uniform(0, 180))
    parts = [
        _blob(
            rng,
            e,
            n,
            length=size,
            width=size * float(rng.uniform(0.65, 0.9)),
            height=height * 1.25,
            base=-0.25 * height,
            role=Role.DENSE,
            color=color,
            yaw=yaw,
            lumpiness=0.25,
        )
    ]
    for _ in range(int(rng.integers(1, 4))):
        ang = rng.uniform(0, 2 * math.pi)
        r = size * float(rng.uniform(0.25, 0.4))
        s = size * float(rng.uniform(0.45, 0.65))
        h = height * float(rng.uniform(0.6, 0.95))
        parts.append(
            _blob(
                rng,
                e + r * math.cos(ang),
                n + r * math.sin(ang),
                length=s,
                width=s * 0.85,
                height=h * 1.25,
                base=-0.25 * h,
                role=Role.DENSE,
                color=_pick(rng, [color], 0.08),
                yaw=float(rng.uniform(0, 180)),
                lumpiness=0.25,
            )
        )
    return tuple(parts)


def hedge(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    length = float(rng.uniform(3.0, 9.0))
    return (
        _blob(
            rng,
            e,
            n,
            length=length,
            width=float(rng.uniform(0.7, 1.1)),
            height=float(rng.uniform(1.4, 2.2)) * 1.15,
            base=-0.15,
            role=Role.DENSE,
            color=_pick(rng, _GREENS + _OLIVES),
            yaw=yaw,
            lumpiness=0.12,
        ),
    )


def wall(
    rng: np.random.Generator,
    e: float,
    n: float,
    yaw: float,
    *,
    stone: bool = False,
    length_m: float | None = None,
) -> tuple[Part, ...]:
    """A free-standing wall or site hoarding."""
    length = length_m if length_m is not None else float(rng.uniform(3.0, 9.0))
    if stone:
        surface, color, height, thick = (
            Surface.ROCK,
            _pick(rng, _STONE),
            rng.uniform(1.1, 1.6),
            rng.uniform(0.4, 0.6),
        )
    else:
        surface = [Surface.CONCRETE, Surface.BRICK, Surface.WOOD, Surface.CORRUGATED][
            int(rng.integers(4))
        ]
        palette = {Surface.CONCRETE: _CONCRETE, Surface.BRICK: _BRICK, Surface.WOOD: _WOOD}.get(
            surface, _CONTAINER
        )
        color, height, thick = _pick(rng, palette), rng.uniform(1.6, 2.6), rng.uniform(0.15, 0.3)
    return (
        _box(
            e,
            n,
            length=length,
            width=float(thick),
            height=float(height),
            role=Role.SOLID,
            surface=surface,
            color=color,
            yaw=yaw,
        ),
    )


def container(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, long: bool | None = None
) -> tuple[Part, ...]:
    """An ISO shipping container, 20 ft (6.06 m) or 40 ft (12.19 m)."""
    is_long = bool(rng.random() < 0.35) if long is None else long
    return (
        _box(
            e,
            n,
            length=12.19 if is_long else 6.06,
            width=2.44,
            height=2.59,
            role=Role.SOLID,
            surface=Surface.CORRUGATED,
            color=_pick(rng, _CONTAINER),
            yaw=yaw,
        ),
    )


def trailer(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A box trailer or site welfare unit on a chassis."""
    length = float(rng.uniform(5.0, 8.5))
    body = _pick(rng, _VEHICLE + _CONTAINER)
    return (
        _box(
            e,
            n,
            length=length * 0.95,
            width=2.1,
            height=0.55,
            role=Role.SOLID,
            surface=Surface.METAL,
            color=(0.12, 0.12, 0.12),
            yaw=yaw,
            base=0.3,
        ),
        _box(
            e,
            n,
            length=length,
            width=2.45,
            height=2.3,
            role=Role.SOLID,
            surface=Surface.METAL,
            color=body,
            yaw=yaw,
            base=0.85,
        ),
    )


def vehicle(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A pickup truck or a van: body, cab and dark wheels."""
    color = _pick(rng, _VEHICLE)
    dark = (0.08, 0.08, 0.08)
    parts = []
    if rng.random() < 0.5:  # pickup
        length, width = 5.4, 1.9
        parts.append(
            _box(
                e,
                n,
                length=length,
                width=width,
                height=0.75,
                role=Role.SOLID,
                surface=Surface.METAL,
                color=color,
                yaw=yaw,
                base=0.45,
            )
        )
        ce, cn = _offset(e, n, yaw, 0.6, 0.0)
        parts.append(
            _box(
                ce,
                cn,
                length=2.2,
                width=width * 0.96,
                height=0.75,
                role=Role.SOLID,
                surface=Surface.METAL,
                color=color,
                yaw=yaw,
                base=1.2,
            )
        )
    else:  # van
        length, width = 5.2, 2.0
        parts.append(
            _box(
                e,
                n,
                length=length,
                width=width,
                height=1.9,
                role=Role.SOLID,
                surface=Surface.METAL,
                color=color,
                yaw=yaw,
                base=0.4,
            )
        )
    for sa in (-1, 1):
        for sb in (-1, 1):
            we, wn = _offset(e, n, yaw, sa * length * 0.32, sb * width * 0.42)
            parts.append(
                _box(
                    we,
                    wn,
                    length=0.7,
                    width=0.25,
                    height=0.7,
                    role=Role.SOLID,
                    surface=Surface.PLASTIC,
                    color=dark,
                    yaw=yaw,
                )
            )
    return tuple(parts)


def excavator(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    yellow = _pick(rng, [(0.9, 0.7, 0.1), (0.9, 0.55, 0.1)])
    dark = (0.12, 0.12, 0.12)
    parts = []
    for s in (-1, 1):
        te, tn = _offset(e, n, yaw, 0.0, s * 1.1)
        parts.append(
            _box(
                te,
                tn,
                length=3.8,
                width=0.6,
                height=0.85,
                role=Role.SOLID,
                surface=Surface.METAL,
                color=dark,
                yaw=yaw,
            )
        )
    parts.append(
        _box(
            e,
            n,
            length=3.0,
            width=2.5,
            height=1.1,
            role=Role.SOLID,
            surface=Surface.METAL,
            color=yellow,
            yaw=yaw,
            base=0.85,
        )
    )
    ce, cn = _offset(e, n, yaw, 0.5, -0.6)
    parts.append(
        _box(
            ce,
            cn,
            length=1.6,
            width=1.0,
            height=1.2,
            role=Role.SOLID,
            surface=Surface.METAL,
            color=yellow,
            yaw=yaw,
            base=1.95,
        )
    )
    ae, an = _offset(e, n, yaw, 2.6, 0.3)
    parts.append(
        _box(
            ae,
            an,
            length=3.0,
            width=0.4,
            height=0.45,
            role=Role.THIN,
            surface=Surface.METAL,
            color=yellow,
            yaw=yaw,
            base=1.8,
        )
    )
    return tuple(parts)


def building(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A portable site office or shed with a slightly overhanging roof."""
    length, width = float(rng.uniform(4.0, 9.0)), float(rng.uniform(2.8, 4.5))
    height = float(rng.uniform(2.5, 3.2))
    surface = [Surface.CORRUGATED, Surface.WOOD, Surface.CONCRETE][int(rng.integers(3))]
    color = _pick(rng, {Surface.WOOD: _WOOD, Surface.CONCRETE: _CONCRETE}.get(surface, _CONTAINER))
    return (
        _box(
            e,
            n,
            length=length,
            width=width,
            height=height,
            role=Role.SOLID,
            surface=surface,
            color=color,
            yaw=yaw,
        ),
        _box(
            e,
            n,
            length=length + 0.4,
            width=width + 0.4,
            height=0.18,
            role=Role.SOLID,
            surface=Surface.METAL,
            color=_pick(rng, _CONCRETE),
            yaw=yaw,
            base=height,
        ),
    )


def shelter(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, clearance_m: float | None = None
) -> tuple[Part, ...]:
    """A covered bay, carport or tarp shelter: a roof on four posts."""
    length, width = float(rng.uniform(3.0, 6.5)), float(rng.uniform(2.6, 4.5))
    clear = clearance_m if clearance_m is not None else float(rng.uniform(2.1, 2.8))
    surface = [Surface.CORRUGATED, Surface.FABRIC, Surface.WOOD][int(rng.integers(3))]
    roof_color = _pick(rng, _CONTAINER + _OLIVES)
    parts = [
        _box(
            e,
            n,
            length=length,
            width=width,
            height=0.15,
            role=Role.CANOPY,
            surface=surface,
            color=roof_color,
            yaw=yaw,
            base=clear,
        )
    ]
    for sa in (-1, 1):
        for sb in (-1, 1):
            pe, pn = _offset(e, n, yaw, sa * (length / 2 - 0.2), sb * (width / 2 - 0.2))
            parts.append(
                _box(
                    pe,
                    pn,
                    length=0.12,
                    width=0.12,
                    height=clear,
                    role=Role.THIN,
                    surface=Surface.METAL,
                    color=(0.4, 0.4, 0.42),
                    yaw=yaw,
                )
            )
    return tuple(parts)


def stack(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, low: bool = False
) -> tuple[Part, ...]:
    """Stacked pallets, pipes, blocks or rebar; ``low`` ones hide nothing."""
    height = float(rng.uniform(0.3, 0.8) if low else rng.uniform(1.1, 1.9))
    surface = [Surface.WOOD, Surface.METAL, Surface.CONCRETE][int(rng.integers(3))]
    color = _pick(rng, {Surface.WOOD: _WOOD, Surface.CONCRETE: _CONCRETE}.get(surface, _STONE))
    return (
        _box(
            e,
            n,
            length=float(rng.uniform(1.5, 4.5)),
            width=float(rng.uniform(1.0, 2.0)),
            height=height,
            role=Role.SOLID,
            surface=surface,
            color=color,
            yaw=yaw,
        ),
    )


def boulder(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, small: bool = False
) -> tuple[Part, ...]:
    if small:
        size, h = float(rng.uniform(0.3, 0.9)), float(rng.uniform(0.2, 0.6))
    else:
        size, h = float(rng.uniform(1.6, 3.0)), float(rng.uniform(1.2, 1.9))
    return (
        _blob(
            rng,
            e,
            n,
            length=size,
            width=size * float(rng.uniform(0.6, 0.9)),
            height=h * 1.2,
            base=-0.2 * h,
            role=Role.SOLID,
            color=_pick(rng, _STONE),
            yaw=yaw,
            surface=Surface.ROCK,
            lumpiness=0.15,
        ),
    )


def large_crate(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    return (
        _box(
            e,
            n,
            length=float(rng.uniform(1.6, 3.0)),
            width=float(rng.uniform(1.2, 2.0)),
            height=float(rng.uniform(1.2, 1.8)),
            role=Role.SOLID,
            surface=Surface.WOOD,
            color=_pick(rng, _WOOD + _OLIVES),
            yaw=yaw,
        ),
    )


def tree_over(
    rng: np.random.Generator,
    e: float,
    n: float,
    yaw: float,
    kind: OccluderKind,
    *,
    palette: Sequence[RGB] = _GREENS,
    stone: bool = False,
) -> tuple[Part, ...]:
    """Compound occluders: a crown overhanging a wall/hedge/structure, or a vehicle
    parked under a shelter."""
    if kind is OccluderKind.SHELTER_OVER_VEHICLE:
        car = vehicle(rng, e, n, yaw)
        top = max(p.top_up_m for p in car)
        return shelter(rng, e, n, yaw, clearance_m=top + float(rng.uniform(0.25, 0.6))) + car
    if kind is OccluderKind.TREE_OVER_WALL:
        base = wall(rng, e, n, yaw, stone=stone) if rng.random() < 0.7 else hedge(rng, e, n, yaw)
    else:
        pick = int(rng.integers(3))
        base = (
            container(rng, e, n, yaw, long=False),
            stack(rng, e, n, yaw),
            boulder(rng, e, n, yaw),
        )[pick]
    # the trunk stands beside the base; the crown reaches over it
    side = 1.0 if rng.random() < 0.5 else -1.0
    crown = float(rng.uniform(3.5, 6.0))
    half_width = max(p.extents_m()[0] for p in base) / 2.0
    te, tn = _offset(e, n, yaw, float(rng.uniform(-1.0, 1.0)), side * (half_width + 0.5))
    clear = max(max(p.top_up_m for p in base) + 0.3, float(rng.uniform(1.6, 2.4)))
    return base + tree(rng, te, tn, crown_m=crown, clearance_m=clear, palette=palette)


# -- negatives ----------------------------------------------------------------------


def small_bush(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, palette: Sequence[RGB] = _GREENS
) -> tuple[Part, ...]:
    s = float(rng.uniform(0.5, 1.2))
    return (
        _blob(
            rng,
            e,
            n,
            length=s,
            width=s * 0.85,
            height=float(rng.uniform(0.45, 0.9)),
            base=-0.05,
            role=Role.DENSE,
            color=_pick(rng, palette),
            yaw=yaw,
        ),
    )


def low_plant(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, palette: Sequence[RGB] = _GREENS
) -> tuple[Part, ...]:
    s = float(rng.uniform(0.8, 2.2))
    return (
        _blob(
            rng,
            e,
            n,
            length=s,
            width=s * 0.8,
            height=float(rng.uniform(0.15, 0.4)),
            base=-0.03,
            role=Role.FLAT,
            color=_pick(rng, palette),
            yaw=yaw,
            lumpiness=0.3,
        ),
    )


def pole(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    return (
        _cyl(
            e,
            n,
            diameter=float(rng.uniform(0.12, 0.3)),
            height=float(rng.uniform(3.0, 7.5)),
            role=Role.THIN,
            surface=Surface.METAL if rng.random() < 0.5 else Surface.WOOD,
            color=_pick(rng, _STONE + _WOOD),
        ),
    )


def marking(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    if rng.random() < 0.3:  # manhole cover
        return (
            _cyl(
                e,
                n,
                diameter=0.8,
                height=0.02,
                role=Role.FLAT,
                surface=Surface.METAL,
                color=(0.3, 0.3, 0.32),
            ),
        )
    color = _pick(rng, [(0.95, 0.95, 0.92), (0.95, 0.8, 0.15)])
    return (
        _box(
            e,
            n,
            length=float(rng.uniform(2.0, 6.0)),
            width=float(rng.uniform(0.1, 0.3)),
            height=0.02,
            role=Role.FLAT,
            surface=Surface.PAINT,
            color=color,
            yaw=yaw,
        ),
    )


def stump(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    return (
        _cyl(
            e,
            n,
            diameter=float(rng.uniform(0.3, 0.55)),
            height=float(rng.uniform(0.3, 0.8)),
            role=Role.THIN,
            surface=Surface.BARK,
            color=_pick(rng, _BARK),
        ),
    )


def barrier(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A concrete road barrier, 0.8 m high: visible but too low to hide a person."""
    return (
        _box(
            e,
            n,
            length=float(rng.uniform(2.0, 4.0)),
            width=0.6,
            height=0.8,
            role=Role.SOLID,
            surface=Surface.CONCRETE,
            color=_pick(rng, _CONCRETE),
            yaw=yaw,
        ),
    )


def cone(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    return (
        _cyl(
            e,
            n,
            diameter=0.35,
            height=0.7,
            role=Role.THIN,
            surface=Surface.PLASTIC,
            color=(0.95, 0.4, 0.05),
        ),
    )


def sign(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    board = _pick(rng, [(0.95, 0.95, 0.95), (0.95, 0.8, 0.1), (0.2, 0.4, 0.8)])
    return (
        _box(
            e,
            n,
            length=0.08,
            width=0.08,
            height=1.3,
            role=Role.THIN,
            surface=Surface.METAL,
            color=(0.5, 0.5, 0.5),
            yaw=yaw,
        ),
        _box(
            e,
            n,
            length=0.05,
            width=0.9,
            height=0.6,
            role=Role.THIN,
            surface=Surface.PAINT,
            color=board,
            yaw=yaw,
            base=1.3,
        ),
    )


_BUILDERS = {
    OccluderKind.HEDGE: hedge,
    OccluderKind.CONTAINER: container,
    OccluderKind.TRAILER: trailer,
    OccluderKind.VEHICLE: vehicle,
    OccluderKind.EXCAVATOR: excavator,
    OccluderKind.BUILDING: building,
    OccluderKind.SHELTER: shelter,
    OccluderKind.STACK: stack,
    OccluderKind.BOULDER: boulder,
    OccluderKind.CRATE_LARGE: large_crate,
    OccluderKind.POLE: pole,
    OccluderKind.MARKING: marking,
    OccluderKind.STUMP: stump,
    OccluderKind.BARRIER: barrier,
    OccluderKind.CONE: cone,
    OccluderKind.SIGN: sign,
}


def build_occluder(
    kind: OccluderKind,
    rng: np.random.Generator,
    e: float,
    n: float,
    yaw: float,
    *,
    brush: bool = False,
) -> tuple[Part, ...]:
    """Parts of a generated occluder of ``kind`` at ``(e, n)`` heading ``yaw`` degrees.

    ``brush`` picks the dry-chaparral palettes and stone walls of the brush scenario.
    """
    greens = _OLIVES if brush else _GREENS
    if kind is OccluderKind.TREE:
        return tree(rng, e, n, palette=greens)
    if kind is OccluderKind.THICKET:
        return thicket(rng, e, n, palette=_OLIVES if brush else _GREENS + _OLIVES)
    if kind is OccluderKind.WALL:
        return wall(rng, e, n, yaw, stone=brush)
    if kind in (
        OccluderKind.TREE_OVER_WALL,
        OccluderKind.TREE_OVER_STRUCTURE,
        OccluderKind.SHELTER_OVER_VEHICLE,
    ):
        return tree_over(rng, e, n, yaw, kind, palette=greens, stone=brush)
    if kind is OccluderKind.SMALL_BUSH:
        return small_bush(rng, e, n, yaw, palette=greens)
    if kind is OccluderKind.LOW_PLANT:
        return low_plant(rng, e, n, yaw, palette=greens)
    if kind is OccluderKind.ROCK:
        return boulder(rng, e, n, yaw, small=True)
    if kind is OccluderKind.LOW_STACK:
        return stack(rng, e, n, yaw, low=True)
    return _BUILDERS[kind](rng, e, n, yaw)


def structure(
    polygon: Polygon, *, kind: str | None, height_m: float | None, rng: np.random.Generator
) -> tuple[OccluderKind, tuple[Part, ...]]:
    """A site structure drawn in a mission's obstacle layer, built on its footprint.

    ``kind`` is the layer's free-text kind: ``building``, ``tank``, ``crane`` (a
    ballast block under a lattice mast), ``material`` (a stack); anything else becomes
    a plain block. ``height_m`` defaults to 2.5 m.
    """
    h = float(height_m) if height_m else 2.5
    c = polygon.centroid
    k = (kind or "").lower()
    if k == "crane":
        ballast = min(1.5, h)
        mast = 1.6
        parts: list[Part] = [
            Part(
                shape=Shape.PRISM,
                polygon=polygon,
                height_m=ballast,
                role=Role.SOLID,
                surface=Surface.CONCRETE,
                color_rgb=_pick(rng, _CONCRETE),
            )
        ]
        if h > ballast + 1.0:
            yellow = (0.92, 0.72, 0.1)
            parts.append(
                _box(
                    c.x,
                    c.y,
                    length=mast,
                    width=mast,
                    height=h - ballast,
                    base=ballast,
                    role=Role.THIN,
                    surface=Surface.METAL,
                    color=yellow,
                )
            )
            jib = _box(
                c.x,
                c.y,
                length=min(30.0, 3 * h / 4),
                width=1.2,
                height=1.4,
                base=h - 1.4,
                role=Role.THIN,
                surface=Surface.METAL,
                color=yellow,
                yaw=float(rng.uniform(0, 360)),
            )
            parts.append(jib)
        return OccluderKind.CRANE, tuple(parts)
    if k == "tank":
        okind, surface, color = OccluderKind.TANK, Surface.METAL, _pick(rng, _CONCRETE)
    elif k == "building":
        okind, surface, color = (
            OccluderKind.BUILDING,
            Surface.CONCRETE,
            _pick(rng, _CONCRETE + _BRICK),
        )
    elif k in ("material", "stack"):
        okind, surface, color = OccluderKind.STACK, Surface.WOOD, _pick(rng, _WOOD)
    else:
        okind, surface, color = OccluderKind.STRUCTURE, Surface.CONCRETE, _pick(rng, _CONCRETE)
    return okind, (
        Part(
            shape=Shape.PRISM,
            polygon=polygon,
            height_m=h,
            role=Role.SOLID,
            surface=surface,
            color_rgb=color,
        ),
    )


# -- distractors and people ---------------------------------------------------------


def build_distractor(
    kind: DistractorKind, rng: np.random.Generator, e: float, n: float, yaw: float
) -> tuple[Part, ...]:
    if kind is DistractorKind.POST:
        return (
            _box(
                e,
                n,
                length=float(rng.uniform(0.12, 0.22)),
                width=float(rng.uniform(0.12, 0.22)),
                height=float(rng.uniform(1.4, 1.9)),
                role=Role.THIN,
                surface=Surface.WOOD,
                color=_pick(rng, _WOOD + _BARK),
                yaw=yaw,
            ),
        )
    if kind is DistractorKind.BULK_BAG:
        return (
            _box(
                e,
                n,
                length=0.9,
                width=0.9,
                height=float(rng.uniform(0.75, 0.95)),
                role=Role.SOLID,
                surface=Surface.FABRIC,
                color=_pick(rng, [(0.92, 0.92, 0.88), (0.85, 0.85, 0.75), (0.3, 0.35, 0.5)]),
                yaw=yaw,
            ),
        )
    if kind is DistractorKind.CRATE:
        return (
            _box(
                e,
                n,
                length=float(rng.uniform(0.6, 0.9)),
                width=float(rng.uniform(0.5, 0.8)),
                height=float(rng.uniform(0.6, 0.95)),
                role=Role.SOLID,
                surface=Surface.WOOD,
                color=_pick(rng, _WOOD + _OLIVES),
                yaw=yaw,
            ),
        )
    if kind is DistractorKind.BARREL:
        return (
            _cyl(
                e,
                n,
                diameter=0.58,
                height=0.88,
                role=Role.SOLID,
                surface=Surface.PLASTIC,
                color=_pick(
                    rng, [(0.15, 0.3, 0.7), (0.9, 0.45, 0.1), (0.15, 0.15, 0.15), (0.3, 0.4, 0.25)]
                ),
            ),
        )
    return (
        _blob(
            rng,
            e,
            n,
            length=float(rng.uniform(0.6, 0.9)),
            width=0.4,
            height=0.38,
            base=0.0,
            role=Role.SOLID,
            color=_pick(rng, _OLIVES + _TROUSERS),
            yaw=yaw,
            surface=Surface.FABRIC,
            lumpiness=0.08,
        ),
    )


def person(
    rng: np.random.Generator,
    e: float,
    n: float,
    yaw: float,
    *,
    posture: Posture,
    clothing: Clothing,
) -> tuple[Part, ...]:
    """A person built from boxes (legs, torso, arms) and an ellipsoid head."""
    s = float(rng.uniform(0.92, 1.06))
    if clothing is Clothing.CAMOUFLAGE:
        top_s = bottom_s = Surface.CAMO
        top = bottom = (1.0, 1.0, 1.0)
    elif clothing is Clothing.HIVIS:
        top_s, bottom_s = Surface.HIVIS, Surface.FABRIC
        top, bottom = (1.0, 1.0, 1.0), _pick(rng, _TROUSERS)
    else:
        top_s = bottom_s = Surface.FABRIC
        top, bottom = _pick(rng, _SHIRTS), _pick(rng, _TROUSERS)
    skin = _pick(rng, _SKIN)
    head_s, head_c = (
        (Surface.CAMO, (1.0, 1.0, 1.0))
        if clothing is Clothing.CAMOUFLAGE and rng.random() < 0.6
        else (Surface.SKIN, skin)
    )
    parts: list[Part] = []

    def box(
        along: float,
        across: float,
        length: float,
        width: float,
        height: float,
        base: float,
        surface: Surface,
        color: RGB,
    ) -> None:
        pe, pn = _offset(e, n, yaw, along, across)
        parts.append(
            _box(
                pe,
                pn,
                length=length * s,
                width=width * s,
                height=height * s,
                base=base * s,
                role=Role.THIN,
                surface=surface,
                color=color,
                yaw=yaw,
            )
        )

    if posture is Posture.STANDING:
        for side in (-1, 1):
            box(0.0, side * 0.1, 0.18, 0.15, 0.86, 0.0, bottom_s, bottom)
            box(0.0, side * 0.25, 0.12, 0.1, 0.62, 0.82, top_s, top)
        box(0.0, 0.0, 0.24, 0.4, 0.62, 0.84, top_s, top)
        head_base, head_h = 1.48, 0.26
    else:
        for side in (-1, 1):
            box(0.12, side * 0.12, 0.5, 0.16, 0.42, 0.0, bottom_s, bottom)
            box(0.2, side * 0.24, 0.34, 0.1, 0.12, 0.42, top_s, top)
        box(-0.02, 0.0, 0.3, 0.4, 0.46, 0.3, top_s, top)
        head_base, head_h = 0.74, 0.25
    he, hn = _offset(e, n, yaw, 0.02, 0.0)
    parts.append(
        Part(
            shape=Shape.ELLIPSOID,
            east_m=he,
            north_m=hn,
            base_up_m=head_base * s,
            length_m=0.22 * s,
            width_m=0.19 * s,
            height_m=head_h * s,
            yaw_deg=yaw,
            role=Role.THIN,
            surface=head_s,
            color_rgb=head_c,
        )
    )
    return tuple(parts)
