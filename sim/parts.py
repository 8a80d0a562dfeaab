"""The 3-D building blocks of the simulated world: parts, their roles and their meshes.

Every object in the world (occluder, person, distractor) is a tuple of :class:`Part`:
a box, an elliptic cylinder, an ellipsoid or an extruded polygon, placed in ENU metres.
A part's :class:`Role` says what it does to sight and to walking, and is what the label
rules in :mod:`sim.labels` read; its :class:`Surface` picks the texture family it is
drawn with.

Meshes are built here (pure numpy) in coordinates relative to the part's anchor, with
outward normals, counter-clockwise faces seen from outside (TinyRenderer culls back
faces) and texture coordinates in metres divided by the surface's texture scale.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from coglance.errors import SimulationError

__all__ = ["Mesh", "Part", "Role", "Shape", "Surface"]


class Shape(enum.Enum):
    BOX = "box"
    CYLINDER = "cylinder"  # elliptic cylinder, axis vertical
    ELLIPSOID = "ellipsoid"
    PRISM = "prism"  # a footprint polygon extruded upwards


class Role(enum.Enum):
    """What a part does to sight and to walking.

    ``SOLID``: opaque, standing on the ground (wall, vehicle body, container, rock).
    ``DENSE``: a foliage mass from the ground up (thicket, hedge, bush).
    ``CANOPY``: opaque cover held above the ground (tree crown, roof) that one can
    walk under. ``THIN``: trunks, poles, posts and legs: they block walking but are too
    narrow to hide anything. ``FLAT``: markings and ground cover: they hide nothing and
    are walked over.
    """

    SOLID = "solid"
    DENSE = "dense"
    CANOPY = "canopy"
    THIN = "thin"
    FLAT = "flat"


class Surface(enum.Enum):
    """Texture family a part is drawn with (see :mod:`sim.textures`)."""

    FOLIAGE = "foliage"
    BARK = "bark"
    CONCRETE = "concrete"
    BRICK = "brick"
    CORRUGATED = "corrugated"
    METAL = "metal"
    WOOD = "wood"
    FABRIC = "fabric"
    CAMO = "camo"
    HIVIS = "hivis"
    SKIN = "skin"
    ROCK = "rock"
    PAINT = "paint"
    PLASTIC = "plastic"


#: Metres of surface one texture tile covers, per family.
TEXTURE_SCALE_M: dict[Surface, float] = {
    Surface.FOLIAGE: 1.5,
    Surface.BARK: 1.0,
    Surface.CONCRETE: 2.0,
    Surface.BRICK: 1.2,
    Surface.CORRUGATED: 1.0,
    Surface.METAL: 2.0,
    Surface.WOOD: 1.5,
    Surface.FABRIC: 0.5,
    Surface.CAMO: 0.6,
    Surface.HIVIS: 0.6,
    Surface.SKIN: 0.5,
    Surface.ROCK: 1.0,
    Surface.PAINT: 2.0,
    Surface.PLASTIC: 1.0,
}

# Texture coordinates must stay positive: TinyRenderer wraps them with modf().
_UV_OFFSET = 512.0


@dataclass(frozen=True)
class Mesh:
    """Triangle mesh: ``vertices`` ``(n, 3)``, ``normals`` ``(n, 3)``, ``uvs`` ``(n, 2)``,
    ``indices`` ``(m, 3)`` (counter-clockwise seen from outside)."""

    vertices: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    indices: np.ndarray

    @property
    def n_triangles(self) -> int:
        return len(self.indices)


@dataclass(frozen=True, kw_only=True)
class Part:
    """One primitive in ENU metres.

    Parameters
    ----------
    shape
        The primitive.
    east_m, north_m
        Centre of the footprint (for ``PRISM``: ignored, the polygon places it).
    base_up_m
        Height of the part's bottom above the ground.
    length_m, width_m, height_m
        Full extents: ``length_m`` along the heading ``yaw_deg``, ``width_m`` across it,
        ``height_m`` vertically (for ``PRISM`` only ``height_m`` is used).
    yaw_deg
        Compass heading of the part's length axis (0 = north).
    role, surface
        See :class:`Role` and :class:`Surface`.
    color_rgb
        Base colour in ``[0, 1]``; multiplies the texture.
    polygon
        ``PRISM`` only: the footprint polygon in ENU.
    lumpiness
        ``ELLIPSOID`` only: relative radial noise of the surface (foliage), ``[0, 0.4]``.
    underside
        ``ELLIPSOID`` only: how deep the lower half is relative to the upper, ``(0, 1]``;
        tree crowns have flat-ish undersides (the part still spans ``base_up_m`` to
        ``base_up_m + height_m``).
    seed
        Seeds the lumps, so the same part always gets the same mesh.
    """

    shape: Shape
    role: Role
    surface: Surface
    color_rgb: tuple[float, float, float]
    height_m: float
    east_m: float = 0.0
    north_m: float = 0.0
    base_up_m: float = 0.0
    length_m: float = 0.0
    width_m: float = 0.0
    yaw_deg: float = 0.0
    polygon: Polygon | None = None
    lumpiness: float = 0.0
    underside: float = 1.0
    seed: int = 0
    _footprint: Polygon = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.height_m > 0:
            raise SimulationError(f"part height_m must be > 0, got {self.height_m}")
        if self.shape is Shape.PRISM:
            if self.polygon is None or self.polygon.is_empty or not self.polygon.is_valid:
                raise SimulationError("a PRISM part needs a valid, non-empty footprint polygon")
            fp = orient(self.polygon, 1.0)
            c = fp.centroid
            object.__setattr__(self, "polygon", fp)
            object.__setattr__(self, "east_m", float(c.x))
            object.__setattr__(self, "north_m", float(c.y))
        else:
            if not (self.length_m > 0 and self.width_m > 0):
                raise SimulationError(
                    f"part length_m and width_m must be > 0, got {self.length_m}, {self.width_m}"
                )
            fp = _footprint(self)
        if not 0.0 <= self.lumpiness <= 0.4:
            raise SimulationError(f"part lumpiness must be in [0, 0.4], got {self.lumpiness}")
        if not 0.0 < self.underside <= 1.0:
            raise SimulationError(f"part underside must be in (0, 1], got {self.underside}")
        object.__setattr__(self, "color_rgb", tuple(float(x) for x in self.color_rgb))
        object.__setattr__(self, "_footprint", fp)

    # -- geometry ------------------------------------------------------------------
    @property
    def footprint(self) -> Polygon:
        """The part's outline seen from above, ENU metres."""
        return self._footprint

    @property
    def top_up_m(self) -> float:
        return self.base_up_m + self.height_m

    @property
    def anchor(self) -> np.ndarray:
        """ENU point the mesh coordinates are relative to (footprint centre, base)."""
        return np.array([self.east_m, self.north_m, self.base_up_m])

    def extents_m(self) -> tuple[float, float]:
        """``(shorter, longer)`` horizontal extent of the footprint, metres."""
        if self.shape is not Shape.PRISM:
            a, b = sorted((self.length_m, self.width_m))
            return a, b
        rect = shapely.minimum_rotated_rectangle(self._footprint)
        xy = np.asarray(rect.exterior.coords)[:4]
        sides = sorted(float(np.hypot(*(xy[i + 1] - xy[i]))) for i in range(2))
        return sides[0], sides[1]

    def mesh(self) -> Mesh:
        """The part's triangle mesh relative to :attr:`anchor`."""
        scale = TEXTURE_SCALE_M[self.surface]
        if self.shape is Shape.BOX:
            m = _box_mesh(self.length_m, self.width_m, self.height_m, scale)
        elif self.shape is Shape.CYLINDER:
            m = _cylinder_mesh(self.length_m, self.width_m, self.height_m, scale)
        elif self.shape is Shape.ELLIPSOID:
            m = _ellipsoid_mesh(
                self.length_m,
                self.width_m,
                self.height_m,
                scale,
                self.lumpiness,
                self.seed,
                self.underside,
            )
        else:
            assert self.polygon is not None
            ring = np.asarray(self.polygon.exterior.coords)[:-1] - [self.east_m, self.north_m]
            return _prism_mesh(ring, self.height_m, scale)
        return _rotated(m, self.yaw_deg)

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {
            "shape": self.shape.value,
            "role": self.role.value,
            "surface": self.surface.value,
            "base_up_m": round(self.base_up_m, 3),
            "height_m": round(self.height_m, 3),
        }
        if self.shape is Shape.PRISM:
            out["footprint_enu"] = _ring(self._footprint)
        else:
            out.update(
                east_m=round(self.east_m, 3),
                north_m=round(self.north_m, 3),
                length_m=round(self.length_m, 3),
                width_m=round(self.width_m, 3),
                yaw_deg=round(self.yaw_deg, 2),
            )
        return out


def _ring(poly: Polygon) -> list[list[float]]:
    return [[round(x, 3), round(y, 3)] for x, y in np.asarray(poly.exterior.coords)[:-1]]


def _axes(yaw_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (east, north) along and across a compass heading."""
    y = math.radians(yaw_deg)
    along = np.array([math.sin(y), math.cos(y)])
    across = np.array([math.cos(y), -math.sin(y)])
    return along, across


def _footprint(part: Part) -> Polygon:
    along, across = _axes(part.yaw_deg)
    c = np.array([part.east_m, part.north_m])
    a, b = part.length_m / 2.0, part.width_m / 2.0
    if part.shape is Shape.BOX:
        corners = [
            c + sa * a * along + sb * b * across for sa, sb in ((1, 1), (1, -1), (-1, -1), (-1, 1))
        ]
        return orient(Polygon(corners), 1.0)
    n = 16 if max(a, b) > 0.6 else 8
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    pts = c + np.outer(a * np.cos(t), along) + np.outer(b * np.sin(t), across)
    return orient(Polygon(pts), 1.0)


def _rotated(m: Mesh, yaw_deg: float) -> Mesh:
    """Rotate a mesh built along +north (length) / +east (width) to a compass heading."""
    if yaw_deg == 0.0:
        return m
    along, across = _axes(yaw_deg)
    # local x = across (east at yaw 0), local y = along (north at yaw 0)
    rot = np.array([[across[0], along[0], 0.0], [across[1], along[1], 0.0], [0.0, 0.0, 1.0]])
    return Mesh(m.vertices @ rot.T, m.normals @ rot.T, m.uvs, m.indices)


def _box_template() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit box (x, y in [-0.5, 0.5], z in [0, 1]): vertices, normals, per-vertex texture
    axes u and v, faces."""
    faces = [  # normal, u axis, v axis (u × v = normal: counter-clockwise from outside)
        ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
        ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
        ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
        ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
        ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
        ((0, 0, -1), (-1, 0, 0), (0, 1, 0)),
    ]
    verts, norms, us, vs, idx = [], [], [], [], []
    for n, ua, va in faces:
        n_, u_, v_ = (np.array(x, float) for x in (n, ua, va))
        c = 0.5 * n_ + np.array([0.0, 0.0, 0.5])
        base = len(verts)
        for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            verts.append(c + 0.5 * du * u_ + 0.5 * dv * v_)
            norms.append(n_)
            us.append(u_)
            vs.append(v_)
        idx += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return (
        np.array(verts),
        np.array(norms),
        np.array(us),
        np.array(vs),
        np.array(idx, dtype=np.int64),
    )


_BOX_V, _BOX_N, _BOX_U, _BOX_VV, _BOX_F = _box_template()


def _box_mesh(length: float, width: float, height: float, scale: float) -> Mesh:
    """Axis box: x = across (width), y = along (length), z from 0 up."""
    verts = _BOX_V * np.array([width, length, height])
    uvs = np.column_stack(
        [np.einsum("ij,ij->i", verts, _BOX_U), np.einsum("ij,ij->i", verts, _BOX_VV)]
    )
    return Mesh(verts, _BOX_N.copy(), uvs / scale + _UV_OFFSET, _BOX_F.copy())


def _cylinder_mesh(length: float, width: float, height: float, scale: float) -> Mesh:
    n = 12 if max(length, width) > 0.6 else 8
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    x, y = (width / 2.0) * np.cos(t), (length / 2.0) * np.sin(t)
    nx, ny = np.cos(t) / max(width, 1e-6), np.sin(t) / max(length, 1e-6)
    nn = np.hypot(nx, ny)
    nx, ny = nx / nn, ny / nn
    perim = math.pi * (length + width) / 2.0
    verts, norms, uvs, idx = [], [], [], []
    for k in range(n + 1):  # side: duplicate the seam vertex for continuous u
        j = k % n
        for z in (0.0, height):
            verts.append((x[j], y[j], z))
            norms.append((nx[j], ny[j], 0.0))
            uvs.append((k / n * perim / scale + _UV_OFFSET, z / scale + _UV_OFFSET))
    for k in range(n):
        a, b, c, d = 2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3
        idx += [(a, c, d), (a, d, b)]
    top = len(verts)
    verts.append((0.0, 0.0, height))
    norms.append((0.0, 0.0, 1.0))
    uvs.append((_UV_OFFSET, _UV_OFFSET))
    for j in range(n):
        verts.append((x[j], y[j], height))
        norms.append((0.0, 0.0, 1.0))
        uvs.append((x[j] / scale + _UV_OFFSET, y[j] / scale + _UV_OFFSET))
    for j in range(n):
        idx.append((top, top + 1 + j, top + 1 + (j + 1) % n))
    return Mesh(np.array(verts), np.array(norms), np.array(uvs), np.array(idx, dtype=np.int64))


def _icosphere() -> tuple[np.ndarray, np.ndarray]:
    t = (1.0 + 5.0**0.5) / 2.0
    v = [
        (-1, t, 0),
        (1, t, 0),
        (-1, -t, 0),
        (1, -t, 0),
        (0, -1, t),
        (0, 1, t),
        (0, -1, -t),
        (0, 1, -t),
        (t, 0, -1),
        (t, 0, 1),
        (-t, 0, -1),
        (-t, 0, 1),
    ]
    f = [
        (0, 11, 5),
        (0, 5, 1),
        (0, 1, 7),
        (0, 7, 10),
        (0, 10, 11),
        (1, 5, 9),
        (5, 11, 4),
        (11, 10, 2),
        (10, 7, 6),
        (7, 1, 8),
        (3, 9, 4),
        (3, 4, 2),
        (3, 2, 6),
        (3, 6, 8),
        (3, 8, 9),
        (4, 9, 5),
        (2, 4, 11),
        (6, 2, 10),
        (8, 6, 7),
        (9, 8, 1),
    ]
    verts = [np.array(p, float) / np.linalg.norm(p) for p in v]
    cache: dict[tuple[int, int], int] = {}

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in cache:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            cache[key] = len(verts) - 1
        return cache[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    return np.array(verts), np.array(faces, dtype=np.int64)


_ICO_V, _ICO_F = _icosphere()  # 42 vertices, 80 faces


def _ellipsoid_mesh(
    length: float,
    width: float,
    height: float,
    scale: float,
    lumpiness: float,
    seed: int,
    underside: float = 1.0,
) -> Mesh:
    v = _ICO_V.copy()
    if lumpiness > 0:
        rng = np.random.default_rng(seed)
        v = v * (1.0 + lumpiness * rng.uniform(-1.0, 1.0, size=(len(v), 1)))
    # upper half reaches z = 1, lower half z = -underside; then fit [0, height]
    lower = v[:, 2] < 0
    v[lower, 2] *= underside
    z0, z1 = float(v[:, 2].min()), float(v[:, 2].max())
    semi = np.array([width / 2.0, length / 2.0, height / (z1 - z0)])
    verts = v * semi
    verts[:, 2] -= z0 * semi[2]
    # normals from the implicit surface of each half
    n = v / np.where(lower[:, None], semi * [1.0, 1.0, underside], semi)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    uvs = np.column_stack(
        [
            (np.arctan2(v[:, 1], v[:, 0]) / math.pi + 1.0) * (length + width) / scale,
            verts[:, 2] / scale,
        ]
    )
    return Mesh(verts, n, uvs + _UV_OFFSET, _ICO_F.copy())


def _prism_mesh(ring: np.ndarray, height: float, scale: float) -> Mesh:
    """Walls on a counter-clockwise ring plus a triangulated top cap."""
    verts, norms, uvs, idx = [], [], [], []
    n = len(ring)
    run = 0.0
    for i in range(n):
        a, b = ring[i], ring[(i + 1) % n]
        d = b - a
        length = float(np.hypot(*d))
        if length < 1e-9:
            continue
        normal = (d[1] / length, -d[0] / length, 0.0)
        base = len(verts)
        for p, s, z in (
            (a, run, 0.0),
            (b, run + length, 0.0),
            (b, run + length, height),
            (a, run, height),
        ):
            verts.append((p[0], p[1], z))
            norms.append(normal)
            uvs.append((s / scale + _UV_OFFSET, z / scale + _UV_OFFSET))
        idx += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
        run += length
    cap = shapely.constrained_delaunay_triangles(Polygon(ring))
    for tri in cap.geoms:
        pts = np.asarray(tri.exterior.coords)[:3]
        area2 = (pts[1, 0] - pts[0, 0]) * (pts[2, 1] - pts[0, 1]) - (pts[2, 0] - pts[0, 0]) * (
            pts[1, 1] - pts[0, 1]
        )
        if area2 < 0:
            pts = pts[::-1]
        base = len(verts)
        for p in pts:
            verts.append((p[0], p[1], height))
            norms.append((0.0, 0.0, 1.0))
            uvs.append((p[0] / scale + _UV_OFFSET, p[1] / scale + _UV_OFFSET))
        idx.append((base, base + 1, base + 2))
    return Mesh(np.array(verts), np.array(norms), np.array(uvs), np.array(idx, dtype=np.int64))
