"""Geographic frames, geofences and obstacles in the site's local frame.

Everything the planners touch lives in a local east-north-up (ENU) frame in metres
around the mission's site origin. :class:`LocalFrame` converts between WGS84 and that
frame with a true topocentric transform (geodetic → ECEF → ENU through PROJ), not a
flat-earth approximation. :class:`Geofence` and :class:`Obstacles` hold shapely
geometry in ENU metres (x = east, y = north).

Fence semantics follow PX4's navigator (``Geofence::isInsidePolygonOrCircle``): a
position is allowed when it is inside *every* inclusion shape, outside *every*
exclusion shape, and within the altitude limits. Points on a boundary count as inside.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import shapely
from pyproj import Transformer
from pyproj.enums import TransformDirection
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import unary_union

from coglance.errors import GeofenceViolation

__all__ = [
    "Circle",
    "Geofence",
    "LocalFrame",
    "Obstacle",
    "Obstacles",
    "bearing_deg",
]

# Circles become polygons only for area-style geometry (segments, distances);
# 64 segments per quarter keeps the chord error below 1e-4 of the radius.
_CIRCLE_QUAD_SEGS = 64


def bearing_deg(from_en: Sequence[float], to_en: Sequence[float]) -> float:
    """Compass bearing from one ENU point to another.

    Parameters
    ----------
    from_en, to_en
        ``(east_m, north_m)`` points.

    Returns
    -------
    float
        Degrees clockwise from north in ``[0, 360)``; the MAVLink/PX4 yaw convention.
    """
    de = float(to_en[0]) - float(from_en[0])
    dn = float(to_en[1]) - float(from_en[1])
    return math.degrees(math.atan2(de, dn)) % 360.0


@dataclass(frozen=True, kw_only=True)
class LocalFrame:
    """WGS84 ↔ local east-north-up metres around a site origin.

    Parameters
    ----------
    origin_lat_deg, origin_lon_deg
        Origin on the WGS84 ellipsoid, degrees.
    origin_alt_m
        Ellipsoidal height of the origin, metres. ENU ``up`` is measured from the
        tangent plane at this height.
    """

    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float = 0.0
    _transformer: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not -90.0 <= self.origin_lat_deg <= 90.0:
            raise ValueError(f"origin_lat_deg must be in [-90, 90], got {self.origin_lat_deg}")
        if not -180.0 <= self.origin_lon_deg <= 180.0:
            raise ValueError(f"origin_lon_deg must be in [-180, 180], got {self.origin_lon_deg}")
        pipeline = (
            "+proj=pipeline "
            "+step +proj=unitconvert +xy_in=deg +xy_out=rad "
            "+step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.origin_lat_deg!r} "
            f"+lon_0={self.origin_lon_deg!r} +h_0={self.origin_alt_m!r}"
        )
        object.__setattr__(self, "_transformer", Transformer.from_pipeline(pipeline))

    def __reduce__(self) -> tuple[Any, ...]:
        # The PROJ transformer is rebuilt on unpickling (worker processes).
        return (_make_frame, (self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m))

    def to_enu(self, lat_deg: Any, lon_deg: Any, alt_m: Any = None) -> tuple[Any, Any, Any]:
        """WGS84 → ENU.

        Parameters
        ----------
        lat_deg, lon_deg
            Scalars or arrays of the same shape, degrees.
        alt_m
            Ellipsoidal height, metres; ``None`` means the origin's height.

        Returns
        -------
        tuple
            ``(east_m, north_m, up_m)``, scalars or arrays like the input.
        """
        if alt_m is None:
            alt_m = self.origin_alt_m
        lat, lon, alt = _broadcast(lat_deg, lon_deg, alt_m)
        e, n, u = self._transformer.transform(lon, lat, alt)
        return e, n, u

    def to_wgs84(self, east_m: Any, north_m: Any, up_m: Any = 0.0) -> tuple[Any, Any, Any]:
        """ENU → WGS84.

        Returns
        -------
        tuple
            ``(lat_deg, lon_deg, alt_m)`` with ``alt_m`` the ellipsoidal height.
        """
        e, n, u = _broadcast(east_m, north_m, up_m)
        lon, lat, alt = self._transformer.transform(e, n, u, direction=TransformDirection.INVERSE)
        return lat, lon, alt

    def to_en(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """WGS84 → ``(east_m, north_m)`` on the origin's height (a ground point)."""
        e, n, _ = self.to_enu(lat_deg, lon_deg)
        return float(e), float(n)


def _broadcast(a: Any, b: Any, c: Any) -> tuple[Any, Any, Any]:
    """Scalars stay scalars; otherwise all three become arrays of one shape."""
    if not (np.ndim(a) or np.ndim(b) or np.ndim(c)):
        return float(a), float(b), float(c)
    x, y, z = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float), np.asarray(c, float))
    return x.copy(), y.copy(), z.copy()


def _make_frame(lat: float, lon: float, alt: float) -> LocalFrame:
    return LocalFrame(origin_lat_deg=lat, origin_lon_deg=lon, origin_alt_m=alt)


@dataclass(frozen=True, kw_only=True)
class Circle:
    """A circle in the local frame (ENU metres)."""

    center_e_m: float
    center_n_m: float
    radius_m: float

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise ValueError(f"circle radius_m must be > 0, got {self.radius_m}")

    def as_polygon(self) -> Polygon:
        return Point(self.center_e_m, self.center_n_m).buffer(
            self.radius_m, quad_segs=_CIRCLE_QUAD_SEGS
        )

    def contains_xy(self, e: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Boolean mask of points inside or on the circle."""
        return (e - self.center_e_m) ** 2 + (n - self.center_n_m) ** 2 <= self.radius_m**2


def _polygons(items: Iterable[Polygon]) -> tuple[Polygon, ...]:
    out = tuple(items)
    for p in out:
        if not isinstance(p, Polygon) or p.is_empty:
            raise ValueError(f"fence shapes must be non-empty shapely Polygons, got {p!r}")
    return out


@dataclass(frozen=True, kw_only=True)
class Geofence:
    """Where the robots may be, in the local frame.

    Parameters
    ----------
    inclusion_polygons, inclusion_circles
        A position must be inside every one of these (at least one shape required).
    exclusion_polygons, exclusion_circles
        A position must be outside every one of these.
    min_alt_m, max_alt_m
        Altitude limits relative to the site origin (home), metres; ``None`` = none.
    """

    inclusion_polygons: tuple[Polygon, ...] = ()
    inclusion_circles: tuple[Circle, ...] = ()
    exclusion_polygons: tuple[Polygon, ...] = ()
    exclusion_circles: tuple[Circle, ...] = ()
    min_alt_m: float | None = None
    max_alt_m: float | None = None
    _region: BaseGeometry = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("inclusion_polygons", "exclusion_polygons"):
            object.__setattr__(self, name, _polygons(getattr(self, name)))
        for name in ("inclusion_circles", "exclusion_circles"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if not self.inclusion_polygons and not self.inclusion_circles:
            raise ValueError("a geofence needs at least one inclusion polygon or circle")
        if (
            self.min_alt_m is not None
            and self.max_alt_m is not None
            and not self.min_alt_m < self.max_alt_m
        ):
            raise ValueError(
                f"min_alt_m ({self.min_alt_m}) must be below max_alt_m ({self.max_alt_m})"
            )
        inclusions = [*self.inclusion_polygons, *(c.as_polygon() for c in self.inclusion_circles)]
        region: BaseGeometry = inclusions[0]
        for shape in inclusions[1:]:
            region = region.intersection(shape)
        exclusions = [*self.exclusion_polygons, *(c.as_polygon() for c in self.exclusion_circles)]
        if exclusions:
            region = region.difference(unary_union(exclusions))
        shapely.prepare(region)
        object.__setattr__(self, "_region", region)

    # -- geometry -------------------------------------------------------------------
    @property
    def region(self) -> BaseGeometry:
        """The allowed horizontal region (circles as fine polygons)."""
        return self._region

    @property
    def area_m2(self) -> float:
        return float(self._region.area)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(min_e, min_n, max_e, max_n)`` of the allowed region."""
        return tuple(float(v) for v in self._region.bounds)  # type: ignore[return-value]

    def alt_ok(self, alt_m: float | None) -> bool:
        """Whether an altitude (relative to home) is within the limits."""
        if alt_m is None:
            return True
        if self.min_alt_m is not None and alt_m < self.min_alt_m:
            return False
        return not (self.max_alt_m is not None and alt_m > self.max_alt_m)

    def contains_points(self, en: Any, alt_m: Any = None) -> np.ndarray:
        """Vectorised :meth:`contains`.

        Parameters
        ----------
        en
            Array of shape ``(n, 2)``: east, north in metres.
        alt_m
            ``None``, a scalar, or shape ``(n,)`` altitudes relative to home.

        Returns
        -------
        numpy.ndarray
            Boolean array of shape ``(n,)``.
        """
        pts = np.asarray(en, dtype=float).reshape(-1, 2)
        e, n = pts[:, 0], pts[:, 1]
        ok = np.ones(len(pts), dtype=bool)
        for poly in self.inclusion_polygons:
            ok &= shapely.intersects_xy(poly, e, n)
        for circ in self.inclusion_circles:
            ok &= circ.contains_xy(e, n)
        for poly in self.exclusion_polygons:
            ok &= ~shapely.contains_xy(poly, e, n)
        for circ in self.exclusion_circles:
            inside = (e - circ.center_e_m) ** 2 + (n - circ.center_n_m) ** 2 < circ.radius_m**2
            ok &= ~inside
        if alt_m is not None:
            alt = np.broadcast_to(np.asarray(alt_m, dtype=float), ok.shape)
            if self.min_alt_m is not None:
                ok &= alt >= self.min_alt_m
            if self.max_alt_m is not None:
                ok &= alt <= self.max_alt_m
        return ok

    def contains(self, point: Sequence[float], alt_m: float | None = None) -> bool:
        """Whether one ``(east_m, north_m)`` position (and altitude) is allowed."""
        return bool(self.contains_points([point[:2]], None if alt_m is None else [alt_m])[0])

    def contains_segment(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """Whether the straight segment from ``a`` to ``b`` stays in the allowed region.

        Altitudes, if given as a third coordinate, are checked at both ends (a
        straight climb stays between them).
        """
        for p in (a, b):
            if len(p) > 2 and not self.alt_ok(float(p[2])):
                return False
        if tuple(a[:2]) == tuple(b[:2]):
            return self.contains(a[:2])
        return bool(self._region.covers(LineString([a[:2], b[:2]])))

    def distance_to_boundary(self, point: Sequence[float]) -> float:
        """Signed horizontal distance to the nearest fence boundary, metres.

        Positive inside the allowed region, negative outside.
        """
        p = Point(point[0], point[1])
        d = float(self._region.boundary.distance(p))
        return d if self.contains(point[:2]) else -d

    def distances_to_boundary(self, en: Any) -> np.ndarray:
        """Vectorised :meth:`distance_to_boundary` for ``(n, 2)`` points."""
        pts = np.asarray(en, dtype=float).reshape(-1, 2)
        d = shapely.distance(self._region.boundary, shapely.points(pts))
        return np.where(self.contains_points(pts), d, -d)

    def shrunk(self, margin_m: float, *, alt_margin_m: float = 0.0) -> Geofence:
        """A fence tighter by ``margin_m`` on every horizontal boundary.

        Inclusion shapes move inward, exclusion shapes grow outward; altitude limits
        move inward by ``alt_margin_m``.

        Raises
        ------
        GeofenceViolation
            If nothing of the fence is left.
        """
        if margin_m < 0 or alt_margin_m < 0:
            raise ValueError("margins must be >= 0")
        inc: list[Polygon] = []
        for i, poly in enumerate(self.inclusion_polygons):
            g = poly.buffer(-margin_m, join_style="mitre")
            if g.is_empty:
                raise GeofenceViolation(
                    f"inclusion polygon {i} vanishes when shrunk by {margin_m} m; "
                    "use a smaller margin"
                )
            if g.geom_type == "MultiPolygon":
                g = max(g.geoms, key=lambda q: q.area)
            inc.append(g)
        inc_c = []
        for i, c in enumerate(self.inclusion_circles):
            if c.radius_m <= margin_m:
                raise GeofenceViolation(
                    f"inclusion circle {i} (radius {c.radius_m} m) vanishes when shrunk by "
                    f"{margin_m} m; use a smaller margin"
                )
            inc_c.append(replace(c, radius_m=c.radius_m - margin_m))
        exc = [p.buffer(margin_m, join_style="mitre") for p in self.exclusion_polygons]
        exc_c = [replace(c, radius_m=c.radius_m + margin_m) for c in self.exclusion_circles]
        lo = None if self.min_alt_m is None else self.min_alt_m + alt_margin_m
        hi = None if self.max_alt_m is None else self.max_alt_m - alt_margin_m
        if lo is not None and hi is not None and lo >= hi:
            raise GeofenceViolation(
                f"altitude band vanishes when shrunk by {alt_margin_m} m; use a smaller margin"
            )
        fence = Geofence(
            inclusion_polygons=tuple(inc),
            inclusion_circles=tuple(inc_c),
            exclusion_polygons=tuple(exc),
            exclusion_circles=tuple(exc_c),
            min_alt_m=lo,
            max_alt_m=hi,
        )
        if fence.region.is_empty:
            raise GeofenceViolation(
                f"the geofence has no allowed area left when shrunk by {margin_m} m"
            )
        return fence

    def require(self, point: Sequence[float], alt_m: float | None = None, *, what: str) -> None:
        """Raise :class:`GeofenceViolation` naming ``what`` if the point is not allowed."""
        if not self.contains(point, alt_m):
            d = self.distance_to_boundary(point)
            alt = "" if alt_m is None else f" at altitude {alt_m:.1f} m"
            where = f"({point[0]:.1f} E, {point[1]:.1f} N){alt}"
            if d < 0:
                why = f"{-d:.1f} m outside the fence"
            else:
                why = f"outside the altitude band [{self.min_alt_m}, {self.max_alt_m}] m"
            raise GeofenceViolation(f"{what} at {where} is {why}")


@dataclass(frozen=True, kw_only=True)
class Obstacle:
    """Something the ground robot cannot walk through.

    Parameters
    ----------
    obstacle_id
        Stable identifier (from the obstacle layer).
    polygon
        Footprint in ENU metres.
    height_m
        Height above ground if known, else ``None``.
    kind
        Free-text class from the layer (``"container"``, ``"wall"`` …), or ``None``.
    """

    obstacle_id: str
    polygon: Polygon
    height_m: float | None = None
    kind: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.polygon, Polygon) or self.polygon.is_empty:
            raise ValueError(f"obstacle {self.obstacle_id!r}: polygon must be a non-empty Polygon")
        if self.height_m is not None and not self.height_m >= 0:
            raise ValueError(f"obstacle {self.obstacle_id!r}: height_m must be >= 0")


@dataclass(frozen=True, kw_only=True)
class Obstacles:
    """The obstacle layer: a collection of :class:`Obstacle` in ENU metres."""

    items: tuple[Obstacle, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "items", tuple(self.items))
        ids = [o.obstacle_id for o in self.items]
        dup = {i for i in ids if ids.count(i) > 1}
        if dup:
            raise ValueError(f"duplicate obstacle ids: {sorted(dup)}")

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self.items)

    def union(self) -> BaseGeometry:
        """All footprints merged into one geometry (empty when there are none)."""
        return unary_union([o.polygon for o in self.items])

    def buffered(self, radius_m: float) -> Obstacles:
        """Every footprint grown by a robot radius (configuration-space obstacles)."""
        if radius_m < 0:
            raise ValueError("radius_m must be >= 0")
        if radius_m == 0:
            return self
        return Obstacles(
            items=tuple(
                replace(o, polygon=_largest(o.polygon.buffer(radius_m, quad_segs=4)))
                for o in self.items
            )
        )

    def blocked_points(self, en: Any) -> np.ndarray:
        """Boolean ``(n,)``: which ``(n, 2)`` points lie inside or on an obstacle."""
        pts = np.asarray(en, dtype=float).reshape(-1, 2)
        if not self.items:
            return np.zeros(len(pts), dtype=bool)
        u = self.union()
        return shapely.intersects_xy(u, pts[:, 0], pts[:, 1])

    def segment_blocked(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """Whether the straight segment crosses the interior of any obstacle."""
        if not self.items:
            return False
        seg = LineString([a[:2], b[:2]]) if tuple(a[:2]) != tuple(b[:2]) else Point(a[:2])
        return any(o.polygon.intersects(seg) and not o.polygon.touches(seg) for o in self.items)


def _largest(g: BaseGeometry) -> Polygon:
    if g.geom_type == "Polygon":
        return g  # type: ignore[return-value]
    return max(g.geoms, key=lambda q: q.area)  # type: ignore[attr-defined]
