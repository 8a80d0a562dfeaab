"""Aerial missions as QGroundControl ``.plan`` files (export and import).

A whole plan (mission + geofence + planned home) is written in the format
QGroundControl 4.x opens (``fileType: "Plan"``, mission ``version`` 2, ``geoFence``
``version`` 2), built on :func:`fleet.geofiles.plan_document`. Mission items are
``SimpleItem`` objects::

    {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": true,
     "doJumpId": 5, "params": [1.0, 1.0, 0.0, 225.0, 47.3976, 8.5455, 10.0],
     "Altitude": 10.0, "AltitudeMode": 1, "AMSLAltAboveTerrain": null}

``params`` are param1-4, then latitude and longitude in plain degrees and the altitude;
``null`` is NaN. QGroundControl writes the non-INT frames in files (3 for
relative altitude, 0 for AMSL); on import they become the INT frames the wire uses
(6, 5), so a round trip of a Co-GLANCE mission preserves every item exactly.

Which task and viewpoint each item serves is kept in a top-level ``"coglance"``
object (QGroundControl ignores keys it does not know). Plans made elsewhere import
with no provenance; ``ComplexItem`` entries (surveys, structure scans) are refused
with the item's index, since only explicit items can be flown exactly.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from coglance.errors import MissionFileError
from coglance.fleet.geo import Geofence, LocalFrame
from coglance.fleet.geofiles import geofence_from_plan, plan_document, read_json
from coglance.fleet.mavlink_mission import (
    LATLON_SCALE,
    AerialMission,
    ItemRole,
    MavCmd,
    MavFrame,
    MissionItem,
)

__all__ = ["load_mission_plan", "mission_from_plan", "mission_to_plan", "save_mission_plan"]

PROVENANCE_KEY = "coglance"
PROVENANCE_VERSION = 1

# File frames (QGroundControl) ↔ wire frames (MISSION_ITEM_INT).
_TO_FILE = {
    MavFrame.GLOBAL_INT: MavFrame.GLOBAL,
    MavFrame.GLOBAL_RELATIVE_ALT_INT: MavFrame.GLOBAL_RELATIVE_ALT,
    MavFrame.GLOBAL_TERRAIN_ALT_INT: MavFrame.GLOBAL_TERRAIN_ALT,
}
_FROM_FILE = {v: k for k, v in _TO_FILE.items()}
# QGroundControl's AltitudeMode per file frame (1 relative, 2 absolute, 4 terrain frame).
_ALT_MODE: dict[int, int] = {
    MavFrame.GLOBAL_RELATIVE_ALT: 1,
    MavFrame.GLOBAL: 2,
    MavFrame.GLOBAL_TERRAIN_ALT: 4,
}

_ROLE_BY_COMMAND: dict[int, ItemRole] = {
    MavCmd.NAV_TAKEOFF: ItemRole.TAKEOFF,
    MavCmd.NAV_WAYPOINT: ItemRole.WAYPOINT,
    MavCmd.DO_SET_ROI_LOCATION: ItemRole.ROI,
    MavCmd.DO_SET_ROI_NONE: ItemRole.ROI_NONE,
    MavCmd.NAV_RETURN_TO_LAUNCH: ItemRole.RETURN,
    MavCmd.NAV_LOITER_UNLIM: ItemRole.LOITER,
    MavCmd.NAV_LAND: ItemRole.LAND,
}


def _simple_item(it: MissionItem) -> dict[str, Any]:
    file_frame = int(_TO_FILE.get(it.frame, it.frame))  # type: ignore[call-overload]
    if it.is_global:
        p5: float | int = it.x / LATLON_SCALE
        p6: float | int = it.y / LATLON_SCALE
    else:
        p5, p6 = it.x, it.y
    out: dict[str, Any] = {
        "type": "SimpleItem",
        "command": it.command,
        "frame": file_frame,
        "autoContinue": it.autocontinue,
        "doJumpId": it.seq + 1,
        "params": [*it.params, p5, p6, it.z],
    }
    if file_frame in _ALT_MODE:
        out.update(Altitude=it.z, AltitudeMode=_ALT_MODE[file_frame], AMSLAltAboveTerrain=None)
    return out


def mission_to_plan(
    mission: AerialMission,
    frame: LocalFrame,
    *,
    fence: Geofence | None = None,
    cruise_speed_m_s: float = 5.0,
    hover_speed_m_s: float = 5.0,
) -> dict[str, Any]:
    """A QGroundControl plan document holding ``mission`` (and ``fence``).

    ``plannedHomePosition`` is the mission's planned home when it has one, else the
    site origin of ``frame``.
    """
    doc = plan_document(
        frame,
        fence=fence,
        items=[_simple_item(it) for it in mission.items],
        home_alt_amsl_m=mission.home_alt_amsl_m,
        cruise_speed_m_s=cruise_speed_m_s,
        hover_speed_m_s=hover_speed_m_s,
    )
    if mission.home_lat_deg is not None and mission.home_lon_deg is not None:
        alt = mission.home_alt_amsl_m if mission.home_alt_amsl_m is not None else frame.origin_alt_m
        doc["mission"]["plannedHomePosition"] = [mission.home_lat_deg, mission.home_lon_deg, alt]
    doc[PROVENANCE_KEY] = {
        "version": PROVENANCE_VERSION,
        "robot_id": mission.robot_id,
        "revision": mission.revision,
        "items": [
            {
                "seq": it.seq,
                "task_id": it.task_id,
                "viewpoint_index": it.viewpoint_index,
                "role": it.role.value,
                "current": it.current,
            }
            for it in mission.items
        ],
    }
    return doc


def save_mission_plan(
    path: Path,
    mission: AerialMission,
    frame: LocalFrame,
    *,
    fence: Geofence | None = None,
    cruise_speed_m_s: float = 5.0,
    hover_speed_m_s: float = 5.0,
) -> None:
    """Write :func:`mission_to_plan` to ``path`` (UTF-8 JSON, indented)."""
    doc = mission_to_plan(
        mission,
        frame,
        fence=fence,
        cruise_speed_m_s=cruise_speed_m_s,
        hover_speed_m_s=hover_speed_m_s,
    )
    Path(path).write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")


# ---------------------------------------------------------------------------------
# import


def _err(msg: str, path: Path, field: str) -> MissionFileError:
    return MissionFileError(msg, path=path, field=field)


def _param(v: Any, *, path: Path, field: str) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _err(f"expected a number or null, found {v!r}", path, field)
    return float(v)


def _int_field(d: dict[str, Any], key: str, *, path: Path, field: str) -> int:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise _err(f"expected an integer, found {v!r}", path, f"{field}.{key}")
    return v


def _provenance(doc: dict[str, Any], n: int, *, path: Path) -> list[dict[str, Any]]:
    prov = doc.get(PROVENANCE_KEY)
    if prov is None:
        return [{} for _ in range(n)]
    if not isinstance(prov, dict) or not isinstance(prov.get("items"), list):
        raise _err("expected an object with an items list", path, PROVENANCE_KEY)
    entries = prov["items"]
    if len(entries) != n:
        raise _err(
            f"describes {len(entries)} items but the mission has {n}; the file was edited "
            f"after export (remove the {PROVENANCE_KEY!r} object to import it bare)",
            path,
            f"{PROVENANCE_KEY}.items",
        )
    out = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise _err("expected an object", path, f"{PROVENANCE_KEY}.items[{i}]")
        out.append(e)
    return out


def mission_from_plan(doc: Any, *, path: Path) -> AerialMission:
    """The mission of a parsed ``.plan`` document (``SimpleItem`` entries only).

    Raises
    ------
    MissionFileError
        Naming the file, the JSON path of the offending field and what is allowed.
    """
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise _err(
            'a QGroundControl plan is a JSON object with "fileType": "Plan"', path, "fileType"
        )
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise _err("missing mission section", path, "mission")
    if mission.get("version") != 2:
        raise _err(
            f"mission version {mission.get('version')!r} is not supported (expected 2)",
            path,
            "mission.version",
        )
    raw = mission.get("items")
    if not isinstance(raw, list):
        raise _err("expected a list of items", path, "mission.items")
    prov = _provenance(doc, len(raw), path=path)
    items: list[MissionItem] = []
    for i, d in enumerate(raw):
        f = f"mission.items[{i}]"
        if not isinstance(d, dict):
            raise _err("expected an object", path, f)
        kind = d.get("type")
        if kind != "SimpleItem":
            detail = f" ({d.get('complexItemType')!r})" if kind == "ComplexItem" else ""
            raise _err(
                f"item type {kind!r}{detail} is not supported; only SimpleItem entries can be "
                "flown exactly (convert surveys to waypoints in QGroundControl first)",
                path,
                f"{f}.type",
            )
        command = _int_field(d, "command", path=path, field=f)
        file_frame = _int_field(d, "frame", path=path, field=f)
        params = d.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise _err("expected 7 params [p1, p2, p3, p4, lat, lon, alt]", path, f"{f}.params")
        p = [_param(v, path=path, field=f"{f}.params[{k}]") for k, v in enumerate(params)]
        auto = d.get("autoContinue", True)
        if not isinstance(auto, bool):
            raise _err(f"expected true or false, found {auto!r}", path, f"{f}.autoContinue")
        wire_frame = int(_FROM_FILE.get(file_frame, file_frame))  # type: ignore[call-overload]
        is_global = wire_frame in (
            MavFrame.GLOBAL_INT,
            MavFrame.GLOBAL_RELATIVE_ALT_INT,
            MavFrame.GLOBAL_TERRAIN_ALT_INT,
        )
        lat, lon, alt = p[4], p[5], p[6]
        if is_global:
            if lat is None or lon is None or not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise _err(
                    f"latitude/longitude {lat!r}, {lon!r} are not a position "
                    "(params[4] is latitude, params[5] longitude, in degrees)",
                    path,
                    f"{f}.params",
                )
            x, y = round(lat * LATLON_SCALE), round(lon * LATLON_SCALE)
        else:
            x, y = round(lat or 0.0), round(lon or 0.0)
        e = prov[i]
        try:
            role = (
                ItemRole(e["role"])
                if "role" in e
                else _ROLE_BY_COMMAND.get(command, ItemRole.OTHER)
            )
        except ValueError as exc:
            raise _err(
                f"unknown role {e['role']!r}", path, f"{PROVENANCE_KEY}.items[{i}].role"
            ) from exc
        items.append(
            MissionItem(
                seq=i,
                frame=wire_frame,
                command=command,
                current=bool(e.get("current", i == 0)),
                autocontinue=auto,
                param1=p[0],
                param2=p[1],
                param3=p[2],
                param4=p[3],
                x=x,
                y=y,
                z=alt if alt is not None else 0.0,
                task_id=e.get("task_id"),
                viewpoint_index=e.get("viewpoint_index"),
                role=role,
            )
        )
    home = mission.get("plannedHomePosition")
    h_lat = h_lon = h_alt = None
    if (
        isinstance(home, list)
        and len(home) >= 3
        and all(isinstance(v, int | float) for v in home[:3])
    ):
        h_lat, h_lon, h_alt = (float(v) for v in home[:3])
    meta = doc.get(PROVENANCE_KEY) or {}
    if items and sum(it.current for it in items) != 1:
        items = [replace(it, current=it.seq == 0) for it in items]
    return AerialMission(
        items=tuple(items),
        robot_id=str(meta.get("robot_id", "uav")),
        revision=int(meta.get("revision", 0)),
        home_lat_deg=h_lat,
        home_lon_deg=h_lon,
        home_alt_amsl_m=h_alt,
    )


def load_mission_plan(
    path: Path, frame: LocalFrame | None = None
) -> tuple[AerialMission, Geofence | None]:
    """Read a ``.plan`` file: its mission and, when ``frame`` is given and the plan has
    fence shapes, its geofence."""
    path = Path(path)
    doc = read_json(path)
    mission = mission_from_plan(doc, path=path)
    fence = None
    gf = doc.get("geoFence") if isinstance(doc, dict) else None
    if frame is not None and isinstance(gf, dict) and (gf.get("polygons") or gf.get("circles")):
        fence = geofence_from_plan(doc, frame, path=path)
    return mission, fence
