"""Geofence and obstacle files: QGroundControl ``.plan`` and GeoJSON.

Readers go text → plain data → validated objects, and every problem is a
:class:`~coglance.errors.MissionFileError` naming the file, the JSON path of the
offending field and what would be valid.

Coordinate order matters and differs between formats: a ``.plan`` stores
``[lat, lon]``, GeoJSON stores ``[lon, lat]`` (RFC 7946).

GeoJSON fences are a FeatureCollection whose features are

* ``Polygon`` / ``MultiPolygon`` with an optional boolean ``inclusion`` property
  (default ``true``), and
* ``Point`` with a ``radius_m`` property (a circle; ``inclusion`` as above).

GeoJSON obstacles are ``Polygon`` / ``MultiPolygon`` features with optional
``id`` (or ``properties.id``), ``height_m`` and ``kind`` properties.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shapely.geometry import Polygon
from shapely.validation import explain_validity

from coglance.errors import MissionFileError
from coglance.fleet.geo import Circle, Geofence, LocalFrame, Obstacle, Obstacles

__all__ = [
    "geofence_from_geojson",
    "geofence_from_plan",
    "geofence_to_geojson",
    "geofence_to_plan_section",
    "load_geofence",
    "load_obstacles",
    "obstacles_from_geojson",
    "obstacles_to_geojson",
    "plan_document",
    "read_json",
    "save_geofence_plan",
    "save_obstacles",
]

#: The geoFence section version QGroundControl reads (it ignores version 1).
PLAN_GEOFENCE_VERSION = 2
PLAN_SHAPE_VERSION = 1


def read_json(path: Path) -> Any:
    """Read a JSON file, turning I/O and syntax errors into MissionFileError."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise MissionFileError("file not found", path=path) from exc
    except OSError as exc:
        raise MissionFileError(f"cannot read file ({exc.strerror})", path=path) from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(
            f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", path=path
        ) from exc


# ---------------------------------------------------------------------------------
# coordinate checks shared by both formats


def _number(v: Any, *, path: Path, field: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise MissionFileError(f"expected a finite number, found {v!r}", path=path, field=field)
    return float(v)


def _latlon(lat: Any, lon: Any, *, path: Path, field: str) -> tuple[float, float]:
    lat_f = _number(lat, path=path, field=field)
    lon_f = _number(lon, path=path, field=field)
    if not -90.0 <= lat_f <= 90.0:
        raise MissionFileError(
            f"latitude {lat_f} is out of range; latitudes lie in [-90, 90] degrees"
            " (is the coordinate order swapped?)",
            path=path,
            field=field,
        )
    if not -180.0 <= lon_f <= 180.0:
        raise MissionFileError(
            f"longitude {lon_f} is out of range; longitudes lie in [-180, 180] degrees",
            path=path,
            field=field,
        )
    return lat_f, lon_f


def _ring_to_polygon(
    latlons: Sequence[tuple[float, float]], frame: LocalFrame, *, path: Path, field: str
) -> Polygon:
    """Validate a ring given as (lat, lon) and return it as an ENU polygon."""
    pts = list(latlons)
    if len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]
    distinct = {p for p in pts}
    if len(distinct) < 3:
        raise MissionFileError(
            f"a polygon needs at least 3 distinct vertices, found {len(distinct)}",
            path=path,
            field=field,
        )
    geo = Polygon([(lon, lat) for lat, lon in pts])
    if not geo.is_valid:
        reason = explain_validity(geo)
        where = ""
        if "[" in reason:
            lon_s, lat_s = reason[reason.index("[") + 1 : reason.index("]")].split()[:2]
            where = f" near lat {float(lat_s):.6f}, lon {float(lon_s):.6f}"
            reason = reason[: reason.index("[")]
        raise MissionFileError(
            f"polygon is not simple ({reason.strip()}){where}; "
            "a polygon's edges may not cross or touch each other",
            path=path,
            field=field,
        )
    e, n, _ = frame.to_enu([p[0] for p in pts], [p[1] for p in pts])
    return Polygon(list(zip(e.tolist(), n.tolist(), strict=True)))


def _bool(v: Any, *, path: Path, field: str) -> bool:
    if not isinstance(v, bool):
        raise MissionFileError(f"expected true or false, found {v!r}", path=path, field=field)
    return v


def _build_fence(
    inc: list[Polygon],
    exc: list[Polygon],
    inc_c: list[Circle],
    exc_c: list[Circle],
    *,
    path: Path,
) -> Geofence:
    if not inc and not inc_c:
        raise MissionFileError(
            "the geofence has no inclusion polygon or circle; at least one is required "
            "(robots may only fly/walk inside an inclusion area)",
            path=path,
        )
    fence = Geofence(
        inclusion_polygons=tuple(inc),
        inclusion_circles=tuple(inc_c),
        exclusion_polygons=tuple(exc),
        exclusion_circles=tuple(exc_c),
    )
    if fence.region.is_empty or fence.area_m2 <= 0:
        raise MissionFileError(
            "the inclusion shapes do not overlap (or exclusions cover them): no allowed area "
            "is left; PX4 requires a position to be inside every inclusion shape",
            path=path,
        )
    return fence


# ---------------------------------------------------------------------------------
# QGroundControl .plan


def geofence_from_plan(doc: Any, frame: LocalFrame, *, path: Path) -> Geofence:
    """The ``geoFence`` section of a parsed ``.plan`` document as a :class:`Geofence`."""
    if not isinstance(doc, dict):
        raise MissionFileError("a .plan file must hold a JSON object", path=path)
    if doc.get("fileType") != "Plan":
        raise MissionFileError(
            f'fileType is {doc.get("fileType")!r}; a QGroundControl plan has "fileType": "Plan"',
            path=path,
            field="fileType",
        )
    gf = doc.get("geoFence")
    if not isinstance(gf, dict):
        raise MissionFileError(
            "missing geoFence section (an object with version, polygons, circles)",
            path=path,
            field="geoFence",
        )
    version = gf.get("version")
    if version != PLAN_GEOFENCE_VERSION:
        raise MissionFileError(
            f"geoFence version {version!r} is not supported; QGroundControl writes and reads "
            f"version {PLAN_GEOFENCE_VERSION} (it ignores version 1 fences)",
            path=path,
            field="geoFence.version",
        )
    polygons = gf.get("polygons", [])
    circles = gf.get("circles", [])
    if not isinstance(polygons, list):
        raise MissionFileError("expected a list", path=path, field="geoFence.polygons")
    if not isinstance(circles, list):
        raise MissionFileError("expected a list", path=path, field="geoFence.circles")
    inc: list[Polygon] = []
    exc: list[Polygon] = []
    for i, item in enumerate(polygons):
        f = f"geoFence.polygons[{i}]"
        if not isinstance(item, dict):
            raise MissionFileError("expected an object", path=path, field=f)
        if item.get("version", PLAN_SHAPE_VERSION) != PLAN_SHAPE_VERSION:
            raise MissionFileError(
                f"polygon version {item.get('version')!r} is not supported (expected 1)",
                path=path,
                field=f"{f}.version",
            )
        inclusion = _bool(item.get("inclusion", True), path=path, field=f"{f}.inclusion")
        verts = item.get("polygon")
        if not isinstance(verts, list):
            raise MissionFileError(
                "expected a list of [lat, lon] vertices", path=path, field=f"{f}.polygon"
            )
        ring = []
        for j, v in enumerate(verts):
            if not isinstance(v, list) or len(v) < 2:
                raise MissionFileError(
                    f"expected [lat, lon], found {v!r}", path=path, field=f"{f}.polygon[{j}]"
                )
            ring.append(_latlon(v[0], v[1], path=path, field=f"{f}.polygon[{j}]"))
        poly = _ring_to_polygon(ring, frame, path=path, field=f"{f}.polygon")
        (inc if inclusion else exc).append(poly)
    inc_c: list[Circle] = []
    exc_c: list[Circle] = []
    for i, item in enumerate(circles):
        f = f"geoFence.circles[{i}]"
        if not isinstance(item, dict) or not isinstance(item.get("circle"), dict):
            raise MissionFileError(
                'expected {"inclusion": bool, "circle": {"center": [lat, lon], "radius": m}}',
                path=path,
                field=f,
            )
        inclusion = _bool(item.get("inclusion", True), path=path, field=f"{f}.inclusion")
        c = item["circle"]
        center = c.get("center")
        if not isinstance(center, list) or len(center) < 2:
            raise MissionFileError(
                f"expected [lat, lon], found {center!r}", path=path, field=f"{f}.circle.center"
            )
        lat, lon = _latlon(center[0], center[1], path=path, field=f"{f}.circle.center")
        radius = _number(c.get("radius"), path=path, field=f"{f}.circle.radius")
        if radius <= 0:
            raise MissionFileError(
                f"radius must be > 0 m, found {radius}", path=path, field=f"{f}.circle.radius"
            )
        e, n = frame.to_en(lat, lon)
        (inc_c if inclusion else exc_c).append(Circle(center_e_m=e, center_n_m=n, radius_m=radius))
    return _build_fence(inc, exc, inc_c, exc_c, path=path)


def _ring_latlon(poly: Polygon, frame: LocalFrame) -> list[list[float]]:
    xs, ys = poly.exterior.coords.xy
    lat, lon, _ = frame.to_wgs84(list(xs)[:-1], list(ys)[:-1])
    return [[round(float(a), 10), round(float(b), 10)] for a, b in zip(lat, lon, strict=True)]


def geofence_to_plan_section(fence: Geofence, frame: LocalFrame) -> dict[str, Any]:
    """The ``geoFence`` section of a ``.plan`` for ``fence`` (``[lat, lon]`` order)."""

    def circ(c: Circle, inclusion: bool) -> dict[str, Any]:
        lat, lon, _ = frame.to_wgs84(c.center_e_m, c.center_n_m)
        return {
            "version": PLAN_SHAPE_VERSION,
            "inclusion": inclusion,
            "circle": {"center": [round(lat, 10), round(lon, 10)], "radius": c.radius_m},
        }

    return {
        "version": PLAN_GEOFENCE_VERSION,
        "polygons": [
            {"version": PLAN_SHAPE_VERSION, "inclusion": inc, "polygon": _ring_latlon(p, frame)}
            for inc, polys in ((True, fence.inclusion_polygons), (False, fence.exclusion_polygons))
            for p in polys
        ],
        "circles": [circ(c, True) for c in fence.inclusion_circles]
        + [circ(c, False) for c in fence.exclusion_circles],
    }


def plan_document(
    frame: LocalFrame,
    *,
    fence: Geofence | None = None,
    items: list[dict[str, Any]] | None = None,
    home_alt_amsl_m: float | None = None,
    cruise_speed_m_s: float = 5.0,
    hover_speed_m_s: float = 5.0,
) -> dict[str, Any]:
    """A whole QGroundControl ``.plan`` document (mission items optional).

    ``plannedHomePosition`` is the site origin.
    """
    alt = frame.origin_alt_m if home_alt_amsl_m is None else home_alt_amsl_m
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "Co-GLANCE",
        "mission": {
            "version": 2,
            "firmwareType": 12,
            "vehicleType": 2,
            "globalPlanAltitudeMode": 1,
            "cruiseSpeed": cruise_speed_m_s,
            "hoverSpeed": hover_speed_m_s,
            "items": list(items or []),
            "plannedHomePosition": [frame.origin_lat_deg, frame.origin_lon_deg, alt],
        },
        "geoFence": (
            geofence_to_plan_section(fence, frame)
            if fence is not None
            else {"version": PLAN_GEOFENCE_VERSION, "polygons": [], "circles": []}
        ),
        "rallyPoints": {"version": 2, "points": []},
    }


def save_geofence_plan(fence: Geofence, frame: LocalFrame, path: Path) -> None:
    """Write ``fence`` as a QGroundControl ``.plan`` (empty mission, site origin home)."""
    Path(path).write_text(json.dumps(plan_document(frame, fence=fence), indent=2) + "\n")


# ---------------------------------------------------------------------------------
# GeoJSON


def _features(doc: Any, *, path: Path) -> list[tuple[int, dict[str, Any], dict[str, Any]]]:
    """``(index, feature, properties)`` for each feature, shapes checked."""
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise MissionFileError(
            "expected a GeoJSON FeatureCollection "
            '({"type": "FeatureCollection", "features": [...]})',
            path=path,
            field="type",
        )
    feats = doc.get("features")
    if not isinstance(feats, list):
        raise MissionFileError("expected a list of features", path=path, field="features")
    out = []
    for i, feat in enumerate(feats):
        f = f"features[{i}]"
        if not isinstance(feat, dict) or not isinstance(feat.get("geometry"), dict):
            raise MissionFileError("expected a Feature with a geometry", path=path, field=f)
        props = feat.get("properties") or {}
        if not isinstance(props, dict):
            raise MissionFileError("expected an object", path=path, field=f"{f}.properties")
        out.append((i, feat, props))
    return out


def _geojson_polygons(
    geom: dict[str, Any], frame: LocalFrame, *, path: Path, field: str
) -> list[Polygon]:
    gtype = geom.get("type")
    coords = geom.get("coordinates")
    if gtype == "Polygon":
        polys = [coords]
    elif gtype == "MultiPolygon":
        if not isinstance(coords, list):
            raise MissionFileError("expected coordinates", path=path, field=f"{field}.coordinates")
        polys = coords
    else:
        raise MissionFileError(
            f"geometry type {gtype!r} is not allowed here; use Polygon or MultiPolygon",
            path=path,
            field=f"{field}.type",
        )
    out = []
    for k, rings in enumerate(polys):
        f = f"{field}.coordinates" if gtype == "Polygon" else f"{field}.coordinates[{k}]"
        if not isinstance(rings, list) or not rings:
            raise MissionFileError("expected a list of linear rings", path=path, field=f)
        if len(rings) > 1:
            raise MissionFileError(
                f"polygon has {len(rings) - 1} hole(s); holes are not supported, "
                "describe each hole as its own feature with inclusion=false",
                path=path,
                field=f,
            )
        ring = []
        for j, v in enumerate(rings[0] if isinstance(rings[0], list) else []):
            if not isinstance(v, list) or len(v) < 2:
                raise MissionFileError(
                    f"expected [lon, lat], found {v!r}", path=path, field=f"{f}[0][{j}]"
                )
            ring.append(_latlon(v[1], v[0], path=path, field=f"{f}[0][{j}]"))
        out.append(_ring_to_polygon(ring, frame, path=path, field=f))
    return out


def geofence_from_geojson(doc: Any, frame: LocalFrame, *, path: Path) -> Geofence:
    """A GeoJSON FeatureCollection (see module docstring) as a :class:`Geofence`."""
    inc: list[Polygon] = []
    exc: list[Polygon] = []
    inc_c: list[Circle] = []
    exc_c: list[Circle] = []
    for i, feat, props in _features(doc, path=path):
        f = f"features[{i}]"
        inclusion = _bool(
            props.get("inclusion", True), path=path, field=f"{f}.properties.inclusion"
        )
        geom = feat["geometry"]
        if geom.get("type") == "Point":
            c = geom.get("coordinates")
            if not isinstance(c, list) or len(c) < 2:
                raise MissionFileError(
                    f"expected [lon, lat], found {c!r}",
                    path=path,
                    field=f"{f}.geometry.coordinates",
                )
            lat, lon = _latlon(c[1], c[0], path=path, field=f"{f}.geometry.coordinates")
            if "radius_m" not in props:
                raise MissionFileError(
                    "a Point in a fence is a circle and needs a radius_m property",
                    path=path,
                    field=f"{f}.properties.radius_m",
                )
            r = _number(props["radius_m"], path=path, field=f"{f}.properties.radius_m")
            if r <= 0:
                raise MissionFileError(
                    f"radius_m must be > 0, found {r}", path=path, field=f"{f}.properties.radius_m"
                )
            e, n = frame.to_en(lat, lon)
            (inc_c if inclusion else exc_c).append(Circle(center_e_m=e, center_n_m=n, radius_m=r))
            continue
        polys = _geojson_polygons(geom, frame, path=path, field=f"{f}.geometry")
        (inc if inclusion else exc).extend(polys)
    return _build_fence(inc, exc, inc_c, exc_c, path=path)


def _ring_lonlat(poly: Polygon, frame: LocalFrame) -> list[list[float]]:
    ring = _ring_latlon(poly, frame)
    closed = [[b, a] for a, b in ring]
    return [*closed, closed[0]]


def geofence_to_geojson(fence: Geofence, frame: LocalFrame) -> dict[str, Any]:
    """A GeoJSON FeatureCollection for ``fence`` (``[lon, lat]`` order)."""
    feats: list[dict[str, Any]] = []
    for inclusion, polys in ((True, fence.inclusion_polygons), (False, fence.exclusion_polygons)):
        for p in polys:
            feats.append(
                {
                    "type": "Feature",
                    "properties": {"inclusion": inclusion},
                    "geometry": {"type": "Polygon", "coordinates": [_ring_lonlat(p, frame)]},
                }
            )
    for inclusion, circles in ((True, fence.inclusion_circles), (False, fence.exclusion_circles)):
        for c in circles:
            lat, lon, _ = frame.to_wgs84(c.center_e_m, c.center_n_m)
            feats.append(
                {
                    "type": "Feature",
                    "properties": {"inclusion": inclusion, "radius_m": c.radius_m},
                    "geometry": {"type": "Point", "coordinates": [round(lon, 10), round(lat, 10)]},
                }
            )
    return {"type": "FeatureCollection", "features": feats}


def load_geofence(path: Path, frame: LocalFrame) -> Geofence:
    """Load a fence from a ``.plan`` or ``.geojson``/``.json`` file (by suffix)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".plan", ".geojson", ".json"):
        raise MissionFileError(
            f"unknown geofence format {suffix!r}; use a QGroundControl .plan or a .geojson file",
            path=path,
        )
    doc = read_json(path)
    if suffix == ".plan":
        return geofence_from_plan(doc, frame, path=path)
    return geofence_from_geojson(doc, frame, path=path)


def obstacles_from_geojson(doc: Any, frame: LocalFrame, *, path: Path) -> Obstacles:
    """Obstacle features (see module docstring) as :class:`Obstacles`."""
    items: list[Obstacle] = []
    seen: set[str] = set()
    for i, feat, props in _features(doc, path=path):
        f = f"features[{i}]"
        base_id = str(feat.get("id", props.get("id", f"obstacle-{i}")))
        height = props.get("height_m")
        if height is not None:
            height = _number(height, path=path, field=f"{f}.properties.height_m")
            if height < 0:
                raise MissionFileError(
                    f"height_m must be >= 0, found {height}",
                    path=path,
                    field=f"{f}.properties.height_m",
                )
        kind = props.get("kind")
        if kind is not None and not isinstance(kind, str):
            raise MissionFileError(
                f"kind must be a string, found {kind!r}", path=path, field=f"{f}.properties.kind"
            )
        polys = _geojson_polygons(feat["geometry"], frame, path=path, field=f"{f}.geometry")
        for k, poly in enumerate(polys):
            oid = base_id if len(polys) == 1 else f"{base_id}.{k}"
            if oid in seen:
                raise MissionFileError(
                    f"duplicate obstacle id {oid!r}; ids must be unique", path=path, field=f"{f}.id"
                )
            seen.add(oid)
            items.append(Obstacle(obstacle_id=oid, polygon=poly, height_m=height, kind=kind))
    return Obstacles(items=tuple(items))


def load_obstacles(path: Path, frame: LocalFrame) -> Obstacles:
    """Load an obstacle layer from a GeoJSON file."""
    return obstacles_from_geojson(read_json(Path(path)), frame, path=Path(path))


def obstacles_to_geojson(obstacles: Obstacles, frame: LocalFrame) -> dict[str, Any]:
    """The obstacle layer as a GeoJSON FeatureCollection (``[lon, lat]``)."""
    feats = []
    for o in obstacles:
        props: dict[str, Any] = {"id": o.obstacle_id}
        if o.height_m is not None:
            props["height_m"] = o.height_m
        if o.kind is not None:
            props["kind"] = o.kind
        feats.append(
            {
                "type": "Feature",
                "id": o.obstacle_id,
                "properties": props,
                "geometry": {"type": "Polygon", "coordinates": [_ring_lonlat(o.polygon, frame)]},
            }
        )
    return {"type": "FeatureCollection", "features": feats}


def save_obstacles(obstacles: Obstacles, frame: LocalFrame, path: Path) -> None:
    """Write the obstacle layer as GeoJSON."""
    Path(path).write_text(json.dumps(obstacles_to_geojson(obstacles, frame), indent=2) + "\n")
