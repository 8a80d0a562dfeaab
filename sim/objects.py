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

from coglance.sim.parts import Part, Role, Shape, Surface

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


# -- colours (RGB in [0, 1]) ----------------------------------------------------------

# fmt: off
_GREENS = ((0.32, 0.5, 0.22), (0.25, 0.42, 0.2), (0.4, 0.55, 0.25), (0.3, 0.45, 0.3))
_OLIVES = ((0.42, 0.45, 0.26), (0.36, 0.4, 0.24), (0.5, 0.5, 0.3), (0.33, 0.36, 0.22))
_BARK = ((0.4, 0.3, 0.22), (0.35, 0.3, 0.26), (0.5, 0.42, 0.33))
_CONTAINER = ((0.65, 0.15, 0.12), (0.12, 0.3, 0.6), (0.15, 0.45, 0.25),
              (0.85, 0.45, 0.1), (0.6, 0.6, 0.6), (0.75, 0.7, 0.55), (0.45, 0.2, 0.4))
_VEHICLE = ((0.9, 0.9, 0.9), (0.15, 0.15, 0.17), (0.7, 0.1, 0.1), (0.2, 0.3, 0.55),
            (0.55, 0.55, 0.58), (0.9, 0.75, 0.1), (0.3, 0.4, 0.3))
_CONCRETE = ((0.75, 0.74, 0.7), (0.62, 0.6, 0.58), (0.82, 0.8, 0.74))
_BRICK = ((0.62, 0.3, 0.22), (0.7, 0.45, 0.35), (0.55, 0.35, 0.3))
_WOOD = ((0.62, 0.48, 0.3), (0.5, 0.38, 0.25), (0.72, 0.6, 0.42))
_STONE = ((0.6, 0.57, 0.52), (0.5, 0.47, 0.42), (0.68, 0.64, 0.58))
_SHIRTS = ((0.8, 0.2, 0.2), (0.2, 0.35, 0.7), (0.9, 0.9, 0.9), (0.15, 0.15, 0.15),
           (0.3, 0.6, 0.3), (0.85, 0.75, 0.3), (0.5, 0.3, 0.6), (0.6, 0.6, 0.65),
           (0.9, 0.5, 0.2))
_TROUSERS = ((0.2, 0.25, 0.4), (0.12, 0.12, 0.12), (0.55, 0.5, 0.38), (0.35, 0.35, 0.35))
_SKIN = ((0.95, 0.78, 0.65), (0.8, 0.6, 0.45), (0.55, 0.38, 0.28), (0.4, 0.28, 0.2))
# fmt: on


def _pick(rng: np.random.Generator, palette: Sequence[RGB], jitter: float = 0.06) -> RGB:
    c = np.asarray(palette[int(rng.integers(len(palette)))])
    c = np.clip(c * (1.0 + rng.uniform(-jitter, jitter, 3)), 0.02, 1.0)
    return (float(c[0]), float(c[1]), float(c[2]))


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _offset(e: float, n: float, yaw_deg: float, along: float, across: float) -> tuple[float, float]:
    y = math.radians(yaw_deg)
    return (
        e + along * math.sin(y) + across * math.cos(y),
        n + along * math.cos(y) - across * math.sin(y),
    )


Size = tuple[float, float, float]  # length (along the heading), width, height in metres


def _part(
    shape: Shape,
    e: float,
    n: float,
    size: Size,
    role: Role,
    surface: Surface,
    color: RGB,
    yaw: float,
    base: float,
    **extra: float | int,
) -> Part:
    length, width, height = size
    return Part(
        shape=shape,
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
        **extra,
    )  # type: ignore[arg-type]


def _box(
    e: float,
    n: float,
    size: Size,
    role: Role,
    surface: Surface,
    color: RGB,
    yaw: float = 0.0,
    base: float = 0.0,
) -> Part:
    return _part(Shape.BOX, e, n, size, role, surface, color, yaw, base)


def _cyl(
    e: float, n: float, diameter: float, height: float, role: Role, surface: Surface, color: RGB
) -> Part:
    size = (diameter, diameter, height)
    return _part(Shape.CYLINDER, e, n, size, role, surface, color, 0.0, 0.0)


def _blob(
    rng: np.random.Generator,
    e: float,
    n: float,
    size: Size,
    role: Role,
    color: RGB,
    *,
    yaw: float,
    base: float,
    surface: Surface = Surface.FOLIAGE,
    lump: float = 0.22,
    underside: float = 1.0,
) -> Part:
    seed = int(rng.integers(2**31 - 1))
    return _part(
        Shape.ELLIPSOID,
        e,
        n,
        size,
        role,
        surface,
        color,
        yaw,
        base,
        lumpiness=lump,
        underside=underside,
        seed=seed,
    )


_S, _DN, _CN, _TH, _FL = Role.SOLID, Role.DENSE, Role.CANOPY, Role.THIN, Role.FLAT
_DARK: RGB = (0.08, 0.08, 0.08)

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
    """A trunk and a crown (one to three lobes, flat-ish underneath) one can walk under."""
    crown = crown_m if crown_m is not None else _u(rng, 3.0, 6.5)
    clear = clearance_m if clearance_m is not None else _u(rng, 1.5, 2.8)
    depth = _u(rng, 0.55, 0.9) * crown
    trunk_d = float(np.clip(crown * 0.06, 0.18, 0.45))
    flat = _u(rng, 0.15, 0.35)  # crowns are flatter underneath than on top
    color = _pick(rng, palette)
    yaw = _u(rng, 0, 180)
    trunk = _cyl(e, n, trunk_d, clear + depth * 0.5, _TH, Surface.BARK, _pick(rng, _BARK))
    size = (crown, crown * _u(rng, 0.8, 1.0), depth)
    parts = [trunk, _blob(rng, e, n, size, _CN, color, yaw=yaw, base=clear, underside=flat)]
    for _ in range(int(rng.integers(0, 3))):
        ang = rng.uniform(0, 2 * math.pi)
        r = crown * _u(rng, 0.15, 0.3)
        s = crown * _u(rng, 0.5, 0.7)
        base = clear + depth * _u(rng, 0.1, 0.3)
        lobe = (s, s * 0.9, depth * 0.7)
        parts.append(
            _blob(
                rng,
                e + r * math.cos(ang),
                n + r * math.sin(ang),
                lobe,
                _CN,
                color,
                yaw=_u(rng, 0, 180),
                base=base,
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
    size = size_m if size_m is not None else _u(rng, 2.6, 5.5)
    height = _u(rng, 1.5, 2.6)
    color = _pick(rng, palette)
    main = (size, size * _u(rng, 0.65, 0.9), height * 1.25)
    parts = [
        _blob(rng, e, n, main, _DN, color, yaw=_u(rng, 0, 180), base=-0.25 * height, lump=0.25)
    ]
    for _ in range(int(rng.integers(1, 4))):
        ang = rng.uniform(0, 2 * math.pi)
        r = size * _u(rng, 0.25, 0.4)
        s = size * _u(rng, 0.45, 0.65)
        h = height * _u(rng, 0.6, 0.95)
        parts.append(
            _blob(
                rng,
                e + r * math.cos(ang),
                n + r * math.sin(ang),
                (s, s * 0.85, h * 1.25),
                _DN,
                _pick(rng, [color], 0.08),
                yaw=_u(rng, 0, 180),
                base=-0.25 * h,
                lump=0.25,
            )
        )
    return tuple(parts)


def hedge(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    size = (_u(rng, 3.0, 9.0), _u(rng, 0.7, 1.1), _u(rng, 1.4, 2.2) * 1.15)
    return (
        _blob(rng, e, n, size, _DN, _pick(rng, _GREENS + _OLIVES), yaw=yaw, base=-0.15, lump=0.12),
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
    """A free-standing wall or site hoarding (dry-stone in the brush)."""
    length = length_m if length_m is not None else _u(rng, 3.0, 9.0)
    if stone:
        surface, color = Surface.ROCK, _pick(rng, _STONE)
        height, thick = _u(rng, 1.1, 1.6), _u(rng, 0.4, 0.6)
    else:
        surfaces = (Surface.CONCRETE, Surface.BRICK, Surface.WOOD, Surface.CORRUGATED)
        surface = surfaces[int(rng.integers(4))]
        palette = {Surface.CONCRETE: _CONCRETE, Surface.BRICK: _BRICK, Surface.WOOD: _WOOD}
        color = _pick(rng, palette.get(surface, _CONTAINER))
        height, thick = _u(rng, 1.6, 2.6), _u(rng, 0.15, 0.3)
    return (_box(e, n, (length, thick, height), _S, surface, color, yaw),)


def container(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, long: bool | None = None
) -> tuple[Part, ...]:
    """An ISO shipping container, 20 ft (6.06 m) or 40 ft (12.19 m)."""
    is_long = bool(rng.random() < 0.35) if long is None else long
    size = (12.19 if is_long else 6.06, 2.44, 2.59)
    return (_box(e, n, size, _S, Surface.CORRUGATED, _pick(rng, _CONTAINER), yaw),)


def trailer(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A box trailer or site welfare unit on a chassis."""
    length = _u(rng, 5.0, 8.5)
    body = _pick(rng, _VEHICLE + _CONTAINER)
    return (
        _box(e, n, (length * 0.95, 2.1, 0.55), _S, Surface.METAL, (0.12, 0.12, 0.12), yaw, 0.3),
        _box(e, n, (length, 2.45, 2.3), _S, Surface.METAL, body, yaw, 0.85),
    )


def vehicle(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A pickup truck or a van: body, cab and dark wheels."""
    color = _pick(rng, _VEHICLE)
    metal = Surface.METAL
    if rng.random() < 0.5:  # pickup: bed and cab
        length, width = 5.4, 1.9
        ce, cn = _offset(e, n, yaw, 0.6, 0.0)
        parts = [
            _box(e, n, (length, width, 0.75), _S, metal, color, yaw, 0.45),
            _box(ce, cn, (2.2, width * 0.96, 0.75), _S, metal, color, yaw, 1.2),
        ]
    else:  # van
        length, width = 5.2, 2.0
        parts = [_box(e, n, (length, width, 1.9), _S, metal, color, yaw, 0.4)]
    for sa in (-1, 1):
        for sb in (-1, 1):
            we, wn = _offset(e, n, yaw, sa * length * 0.32, sb * width * 0.42)
            parts.append(_box(we, wn, (0.7, 0.25, 0.7), _S, Surface.PLASTIC, _DARK, yaw))
    return tuple(parts)


def excavator(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """Tracks, upper body, cab and a boom."""
    yellow = _pick(rng, [(0.9, 0.7, 0.1), (0.9, 0.55, 0.1)])
    metal = Surface.METAL
    parts = []
    for s in (-1, 1):
        te, tn = _offset(e, n, yaw, 0.0, s * 1.1)
        parts.append(_box(te, tn, (3.8, 0.6, 0.85), _S, metal, (0.12, 0.12, 0.12), yaw))
    ce, cn = _offset(e, n, yaw, 0.5, -0.6)
    ae, an = _offset(e, n, yaw, 2.6, 0.3)
    parts += [
        _box(e, n, (3.0, 2.5, 1.1), _S, metal, yellow, yaw, 0.85),
        _box(ce, cn, (1.6, 1.0, 1.2), _S, metal, yellow, yaw, 1.95),
        _box(ae, an, (3.0, 0.4, 0.45), _TH, metal, yellow, yaw, 1.8),
    ]
    return tuple(parts)


def building(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A portable site office or shed with a slightly overhanging roof."""
    length, width, height = _u(rng, 4.0, 9.0), _u(rng, 2.8, 4.5), _u(rng, 2.5, 3.2)
    surface = (Surface.CORRUGATED, Surface.WOOD, Surface.CONCRETE)[int(rng.integers(3))]
    color = _pick(rng, {Surface.WOOD: _WOOD, Surface.CONCRETE: _CONCRETE}.get(surface, _CONTAINER))
    roof = (length + 0.4, width + 0.4, 0.18)
    return (
        _box(e, n, (length, width, height), _S, surface, color, yaw),
        _box(e, n, roof, _S, Surface.METAL, _pick(rng, _CONCRETE), yaw, height),
    )


def shelter(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, clearance_m: float | None = None
) -> tuple[Part, ...]:
    """A covered bay, carport or tarp shelter: a roof on four posts."""
    length, width = _u(rng, 3.0, 6.5), _u(rng, 2.6, 4.5)
    clear = clearance_m if clearance_m is not None else _u(rng, 2.1, 2.8)
    surface = (Surface.CORRUGATED, Surface.FABRIC, Surface.WOOD)[int(rng.integers(3))]
    roof = _pick(rng, _CONTAINER + _OLIVES)
    parts = [_box(e, n, (length, width, 0.15), _CN, surface, roof, yaw, clear)]
    for sa in (-1, 1):
        for sb in (-1, 1):
            pe, pn = _offset(e, n, yaw, sa * (length / 2 - 0.2), sb * (width / 2 - 0.2))
            parts.append(
                _box(pe, pn, (0.12, 0.12, clear), _TH, Surface.METAL, (0.4, 0.4, 0.42), yaw)
            )
    return tuple(parts)


def stack(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, low: bool = False
) -> tuple[Part, ...]:
    """Stacked pallets, pipes, blocks or rebar; ``low`` ones hide nothing."""
    height = _u(rng, 0.3, 0.8) if low else _u(rng, 1.1, 1.9)
    surface = (Surface.WOOD, Surface.METAL, Surface.CONCRETE)[int(rng.integers(3))]
    color = _pick(rng, {Surface.WOOD: _WOOD, Surface.CONCRETE: _CONCRETE}.get(surface, _STONE))
    return (_box(e, n, (_u(rng, 1.5, 4.5), _u(rng, 1.0, 2.0), height), _S, surface, color, yaw),)


def boulder(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, small: bool = False
) -> tuple[Part, ...]:
    """A boulder (hides a crouching person) or, ``small``, a rock (hides nothing)."""
    if small:
        size, h = _u(rng, 0.3, 0.9), _u(rng, 0.2, 0.6)
    else:
        size, h = _u(rng, 1.6, 3.0), _u(rng, 1.2, 1.9)
    dims = (size, size * _u(rng, 0.6, 0.9), h * 1.2)
    return (
        _blob(
            rng,
            e,
            n,
            dims,
            _S,
            _pick(rng, _STONE),
            yaw=yaw,
            base=-0.2 * h,
            surface=Surface.ROCK,
            lump=0.15,
        ),
    )


def large_crate(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    size = (_u(rng, 1.6, 3.0), _u(rng, 1.2, 2.0), _u(rng, 1.2, 1.8))
    return (_box(e, n, size, _S, Surface.WOOD, _pick(rng, _WOOD + _OLIVES), yaw),)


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
        return shelter(rng, e, n, yaw, clearance_m=top + _u(rng, 0.25, 0.6)) + car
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
    crown = _u(rng, 3.5, 6.0)
    half_width = max(p.extents_m()[0] for p in base) / 2.0
    te, tn = _offset(e, n, yaw, _u(rng, -1.0, 1.0), side * (half_width + 0.5))
    clear = max(max(p.top_up_m for p in base) + 0.3, _u(rng, 1.6, 2.4))
    return base + tree(rng, te, tn, crown_m=crown, clearance_m=clear, palette=palette)


# -- negatives ----------------------------------------------------------------------


def small_bush(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, palette: Sequence[RGB] = _GREENS
) -> tuple[Part, ...]:
    s = _u(rng, 0.5, 1.2)
    size = (s, s * 0.85, _u(rng, 0.45, 0.9))
    return (_blob(rng, e, n, size, _DN, _pick(rng, palette), yaw=yaw, base=-0.05),)


def low_plant(
    rng: np.random.Generator, e: float, n: float, yaw: float, *, palette: Sequence[RGB] = _GREENS
) -> tuple[Part, ...]:
    s = _u(rng, 0.8, 2.2)
    size = (s, s * 0.8, _u(rng, 0.15, 0.4))
    return (_blob(rng, e, n, size, _FL, _pick(rng, palette), yaw=yaw, base=-0.03, lump=0.3),)


def pole(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    d, h = _u(rng, 0.12, 0.3), _u(rng, 3.0, 7.5)
    surface = Surface.METAL if rng.random() < 0.5 else Surface.WOOD
    return (_cyl(e, n, d, h, _TH, surface, _pick(rng, _STONE + _WOOD)),)


def marking(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A painted line or a manhole cover, 2 cm high."""
    if rng.random() < 0.3:
        return (_cyl(e, n, 0.8, 0.02, _FL, Surface.METAL, (0.3, 0.3, 0.32)),)
    color = _pick(rng, [(0.95, 0.95, 0.92), (0.95, 0.8, 0.15)])
    return (
        _box(e, n, (_u(rng, 2.0, 6.0), _u(rng, 0.1, 0.3), 0.02), _FL, Surface.PAINT, color, yaw),
    )


def stump(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    d, h = _u(rng, 0.3, 0.55), _u(rng, 0.3, 0.8)
    return (_cyl(e, n, d, h, _TH, Surface.BARK, _pick(rng, _BARK)),)


def barrier(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    """A concrete road barrier, 0.8 m high: visible but too low to hide a person."""
    size = (_u(rng, 2.0, 4.0), 0.6, 0.8)
    return (_box(e, n, size, _S, Surface.CONCRETE, _pick(rng, _CONCRETE), yaw),)


def cone(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    return (_cyl(e, n, 0.35, 0.7, _TH, Surface.PLASTIC, (0.95, 0.4, 0.05)),)


def sign(rng: np.random.Generator, e: float, n: float, yaw: float) -> tuple[Part, ...]:
    board = _pick(rng, [(0.95, 0.95, 0.95), (0.95, 0.8, 0.1), (0.2, 0.4, 0.8)])
    return (
        _box(e, n, (0.08, 0.08, 1.3), _TH, Surface.METAL, (0.5, 0.5, 0.5), yaw),
        _box(e, n, (0.05, 0.9, 0.6), _TH, Surface.PAINT, board, yaw, 1.3),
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
_COMPOUNDS = (
    OccluderKind.TREE_OVER_WALL,
    OccluderKind.TREE_OVER_STRUCTURE,
    OccluderKind.SHELTER_OVER_VEHICLE,
)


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
    if kind in _COMPOUNDS:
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
    ballast block under a lattice mast and jib), ``material`` (a stack); anything else
    becomes a plain block. ``height_m`` defaults to 2.5 m.
    """
    h = float(height_m) if height_m else 2.5
    k = (kind or "").lower()

    def prism(height: float, surface: Surface, color: RGB) -> Part:
        return Part(
            shape=Shape.PRISM,
            polygon=polygon,
            height_m=height,
            role=_S,
            surface=surface,
            color_rgb=color,
        )

    if k == "crane":
        ballast = min(1.5, h)
        parts = [prism(ballast, Surface.CONCRETE, _pick(rng, _CONCRETE))]
        if h > ballast + 1.0:
            c, yellow = polygon.centroid, (0.92, 0.72, 0.1)
            jib = (min(30.0, 3 * h / 4), 1.2, 1.4)
            parts += [
                _box(c.x, c.y, (1.6, 1.6, h - ballast), _TH, Surface.METAL, yellow, 0.0, ballast),
                _box(c.x, c.y, jib, _TH, Surface.METAL, yellow, _u(rng, 0, 360), h - 1.4),
            ]
        return OccluderKind.CRANE, tuple(parts)
    if k == "tank":
        return OccluderKind.TANK, (prism(h, Surface.METAL, _pick(rng, _CONCRETE)),)
    if k == "building":
        return OccluderKind.BUILDING, (prism(h, Surface.CONCRETE, _pick(rng, _CONCRETE + _BRICK)),)
    if k in ("material", "stack"):
        return OccluderKind.STACK, (prism(h, Surface.WOOD, _pick(rng, _WOOD)),)
    return OccluderKind.STRUCTURE, (prism(h, Surface.CONCRETE, _pick(rng, _CONCRETE)),)


# -- distractors and people ---------------------------------------------------------


def build_distractor(
    kind: DistractorKind, rng: np.random.Generator, e: float, n: float, yaw: float
) -> tuple[Part, ...]:
    """A person-sized object: all lower than a crouching person or thinner than one."""
    if kind is DistractorKind.POST:
        size = (_u(rng, 0.12, 0.22), _u(rng, 0.12, 0.22), _u(rng, 1.4, 1.9))
        return (_box(e, n, size, _TH, Surface.WOOD, _pick(rng, _WOOD + _BARK), yaw),)
    if kind is DistractorKind.BULK_BAG:
        color = _pick(rng, [(0.92, 0.92, 0.88), (0.85, 0.85, 0.75), (0.3, 0.35, 0.5)])
        return (_box(e, n, (0.9, 0.9, _u(rng, 0.75, 0.95)), _S, Surface.FABRIC, color, yaw),)
    if kind is DistractorKind.CRATE:
        size = (_u(rng, 0.6, 0.9), _u(rng, 0.5, 0.8), _u(rng, 0.6, 0.95))
        return (_box(e, n, size, _S, Surface.WOOD, _pick(rng, _WOOD + _OLIVES), yaw),)
    if kind is DistractorKind.BARREL:
        colors = [(0.15, 0.3, 0.7), (0.9, 0.45, 0.1), (0.15, 0.15, 0.15), (0.3, 0.4, 0.25)]
        return (_cyl(e, n, 0.58, 0.88, _S, Surface.PLASTIC, _pick(rng, colors)),)
    size = (_u(rng, 0.6, 0.9), 0.4, 0.38)
    return (
        _blob(
            rng,
            e,
            n,
            size,
            _S,
            _pick(rng, _OLIVES + _TROUSERS),
            yaw=yaw,
            base=0.0,
            surface=Surface.FABRIC,
            lump=0.08,
        ),
    )


#: Person boxes, ``(along, across, length, width, height, base, upper body?)`` in metres
#: for a 1.0 scale; legs and arms come in pairs (``across`` mirrored).
_STANDING = (
    (0.0, 0.1, 0.18, 0.15, 0.86, 0.0, False),  # legs
    (0.0, 0.25, 0.12, 0.1, 0.62, 0.82, True),  # arms
)
_STANDING_TORSO = (0.0, 0.0, 0.24, 0.4, 0.62, 0.84, True)
_CROUCHING = (
    (0.12, 0.12, 0.5, 0.16, 0.42, 0.0, False),  # folded legs
    (0.2, 0.24, 0.34, 0.1, 0.12, 0.42, True),  # forearms on the knees
)
_CROUCHING_TORSO = (-0.02, 0.0, 0.3, 0.4, 0.46, 0.3, True)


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
    s = _u(rng, 0.92, 1.06)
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
    hooded = clothing is Clothing.CAMOUFLAGE and rng.random() < 0.6
    head_s, head_c = (Surface.CAMO, (1.0, 1.0, 1.0)) if hooded else (Surface.SKIN, skin)
    standing = posture is Posture.STANDING
    pairs, torso = (_STANDING, _STANDING_TORSO) if standing else (_CROUCHING, _CROUCHING_TORSO)
    boxes = [(a, side * c, ln, w, h, b, up) for a, c, ln, w, h, b, up in pairs for side in (-1, 1)]
    parts = []
    for along, across, length, width, height, base, upper in (*boxes, torso):
        pe, pn = _offset(e, n, yaw, along, across)
        surface, color = (top_s, top) if upper else (bottom_s, bottom)
        parts.append(
            _box(pe, pn, (length * s, width * s, height * s), _TH, surface, color, yaw, base * s)
        )
    head_base, head_h = (1.48, 0.26) if standing else (0.74, 0.25)
    he, hn = _offset(e, n, yaw, 0.02, 0.0)
    head = (0.22 * s, 0.19 * s, head_h * s)
    parts.append(
        _blob(rng, he, hn, head, _TH, head_c, yaw=yaw, base=head_base * s, surface=head_s, lump=0.0)
    )
    return tuple(parts)
