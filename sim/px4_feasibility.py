"""PX4's mission feasibility check, run by the navigator after a mission is accepted.

An upload that the mission protocol acknowledged is not yet a mission PX4 will fly:
the navigator checks it against the geofence and its own rules a moment later and, if
it fails, reports a STATUSTEXT and marks the mission invalid (``MISSION_CURRENT``
mission_state 1); starting it is then denied. Modelled on PX4's
``MissionFeasibilityChecker::checkGeofence`` and ``FeasibilityChecker``
(``src/modules/navigator``), with PX4's messages and 1-based item numbers:

* "Geofence violation for waypoint N": an item the vehicle flies to lies outside the
  fence (inside every inclusion shape, outside every exclusion, under the ceiling);
* "Mission rejected: item N: unsupported cmd: C": a command PX4 does not fly;
* "Mission rejected: Takeoff altitude too low!": takeoff below acceptance radius + 1 m;
* "Mission rejected: takeoff not first waypoint item";
* "Mission rejected: starts with landing" (while landed).
"""

from __future__ import annotations

from dataclasses import dataclass

from coglance.fleet.geo import Geofence, LocalFrame
from coglance.sim.px4_mission import WireItem

__all__ = ["FLIES_TO", "SUPPORTED", "Verdict", "check_mission"]

#: ``MissionBlock::item_contains_position``.
FLIES_TO = frozenset({16, 17, 19, 21, 22, 31, 84, 85, 33, 4501})
#: ``FeasibilityChecker::checkMissionItemValidity`` (commands PX4 executes).
SUPPORTED = frozenset(
    {0, 16, 17, 19, 20, 21, 22, 31, 84, 85, 93, 4501, 42600, 211, 177, 178, 179, 183, 189,
     2003, 203, 2000, 2001, 2500, 2501, 200, 204, 205, 1000, 1001, 201, 195, 196, 197, 206,
     260, 214, 530, 531, 532, 3000}
)  # fmt: skip
#: Commands that do not count as "an item with a position" before a takeoff.
_NO_POSITION = frozenset(
    {0, 93, 177, 178, 179, 183, 189, 2003, 203, 2000, 2001, 2500, 2501, 200, 204, 205, 1000,
     1001, 201, 195, 196, 197, 206, 260, 214, 530, 531, 532, 3000}
)  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class Verdict:
    """Result of :func:`check_mission`: ``message`` is PX4's STATUSTEXT when invalid."""

    valid: bool
    message: str | None = None
    item_index: int | None = None


def check_mission(
    items: list[WireItem],
    *,
    fence: Geofence | None,
    frame: LocalFrame,
    max_alt_m: float | None,
    landed: bool,
    nav_acc_rad_m: float,
) -> Verdict:
    """Check a stored mission as PX4's navigator does.

    Parameters
    ----------
    items
        The mission as stored (wire form).
    fence
        The active fence in the vehicle's local frame (home at the origin), or ``None``.
    frame
        The vehicle's local frame; its origin is home (``origin_alt_m`` = home AMSL).
    max_alt_m
        Fence ceiling above home (PX4's ``GF_MAX_VER_DIST``), or ``None``.
    landed
        Whether the vehicle is on the ground.
    nav_acc_rad_m
        Default acceptance radius (``NAV_ACC_RAD``).
    """
    if not items:
        return Verdict(valid=False)
    if fence is not None:
        for i, it in enumerate(items):
            if it.command not in FLIES_TO or not it.is_global:
                continue
            e, n = frame.to_en(it.lat_deg, it.lon_deg)
            alt = it.z if it.relative_alt else it.z - frame.origin_alt_m
            inside = fence.contains((e, n)) and (max_alt_m is None or alt <= max_alt_m)
            if not inside:
                return Verdict(
                    valid=False, message=f"Geofence violation for waypoint {i + 1}", item_index=i
                )
    found_position = False
    for i, it in enumerate(items):
        if it.command not in SUPPORTED:
            return Verdict(
                valid=False,
                message=f"Mission rejected: item {i + 1}: unsupported cmd: {it.command}",
                item_index=i,
            )
        if i == 0 and it.command == 21 and landed:
            return Verdict(
                valid=False, message="Mission rejected: starts with landing", item_index=0
            )
        if it.command in (22, 84):
            alt = it.z if it.relative_alt else it.z - frame.origin_alt_m
            if alt - 1.0 < nav_acc_rad_m:
                return Verdict(
                    valid=False, message="Mission rejected: Takeoff altitude too low!", item_index=i
                )
            if found_position:
                return Verdict(
                    valid=False,
                    message="Mission rejected: takeoff not first waypoint item",
                    item_index=i,
                )
        if it.command not in _NO_POSITION:
            found_position = True
    return Verdict(valid=True)
