"""Flight modes and mission execution of the simulated PX4 (commander + navigator).

:class:`Navigator` owns the vehicle's state — armed, landed, flight mode, the stored
mission and its validity, the current item, the region of interest, the geofence — and
advances it in simulated time with a :class:`~sim.px4_dynamics.PointMass`. It behaves
as PX4 does where a mission planner can tell:

* ``AUTO.TAKEOFF`` climbs to the requested altitude (``MIS_TAKEOFF_ALT`` 2.5 m when
  none is given) and switches to ``AUTO.LOITER`` by itself;
* ``AUTO.MISSION`` flies the items from the current one ("Executing Mission" on
  entry): DO items (ROI, speed change) take effect at once, within the cycle that
  reached them; a waypoint is reached inside its acceptance radius (param2, else
  ``NAV_ACC_RAD``) and ``NAV_MC_ALT_RAD``, facing its yaw (the ROI when one is set)
  within ``MIS_YAW_ERR``, after its hold time (param1). At the end: "Mission finished,
  loitering" and ``AUTO.LOITER``;
* **one publication per navigator cycle**, as PX4's ``mission_result``: the vehicle
  reports the last item reached in the cycle and the current item after it, so DO
  items run behind a waypoint are reported reached (the last of them) but never
  current, except a DO item that ends the mission; an index set by
  ``MISSION_SET_CURRENT`` or an upload is reported by the next cycle, so a DO item
  set current is never seen either;
* a new mission list takes the index of the item flagged ``current`` in the upload,
  or, with none flagged, keeps the old index clamped to the new length (PX4's
  ``MissionBase::updateMavlinkMission``); an identical list (same checksum) changes
  nothing (:mod:`sim.px4_mission`); in flight the old ROI is dropped;
* ``AUTO.RTL`` climbs to ``RTL_RETURN_ALT``, returns, lands and disarms; ``AUTO.LAND``
  lands where it is; landing is detected on the ground and followed by a disarm;
* a vehicle armed on the ground without taking off disarms after ``COM_DISARM_PRFLT``;
* leaving the geofence while flying triggers ``GF_ACTION`` (none, warn, hold, return,
  terminate → land, land);
* the battery drains; ``BAT_LOW_THR``/``BAT_CRIT_THR`` warn and return.

The feasibility check (:mod:`sim.px4_feasibility`) runs a moment (simulated) after a new
mission, fence or home; until then the previous verdict stands, as on PX4.

Time here is simulated seconds; the caller scales wall-clock time by the speed-up.
STATUSTEXT wording follows PX4 where it is documented in ``PX4.md``; the geofence and
battery messages are close paraphrases.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from shapely.geometry import Polygon

from coglance.fleet.geo import Circle, Geofence, LocalFrame, bearing_deg
from coglance.sim.px4_dynamics import Battery, Limits, PointMass, wrap180
from coglance.sim.px4_feasibility import check_mission
from coglance.sim.px4_mission import FENCE, MISSION, WireItem
from coglance.sim.px4_wire import Px4Mode, mavlink

__all__ = ["GeofenceAction", "LandedState", "MissionState", "Navigator", "Px4Params"]

SEV_INFO = mavlink.MAV_SEVERITY_INFO
SEV_WARN = mavlink.MAV_SEVERITY_WARNING
SEV_CRIT = mavlink.MAV_SEVERITY_CRITICAL
SEV_EMERG = mavlink.MAV_SEVERITY_EMERGENCY


class GeofenceAction(enum.IntEnum):
    """PX4's ``GF_ACTION``."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RETURN = 3
    TERMINATE = 4
    LAND = 5


class LandedState(enum.IntEnum):
    """``MAV_LANDED_STATE``."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MissionState(enum.IntEnum):
    """``MISSION_STATE`` of ``MISSION_CURRENT``."""

    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


@dataclass(frozen=True, kw_only=True)
class Px4Params:
    """The PX4 parameters the simulation honours (PX4 defaults unless noted)."""

    limits: Limits = field(default_factory=Limits)
    nav_acc_rad_m: float = 2.0  # NAV_ACC_RAD (multicopter airframes)
    nav_mc_alt_rad_m: float = 0.8  # NAV_MC_ALT_RAD
    mis_yaw_err_deg: float = 12.0  # MIS_YAW_ERR
    mis_takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    rtl_return_alt_m: float = 30.0  # RTL_RETURN_ALT
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    land_alt1_m: float = 10.0  # MPC_LAND_ALT1: start slowing down
    land_alt2_m: float = 5.0  # MPC_LAND_ALT2: land speed below this
    gf_action: GeofenceAction = GeofenceAction.HOLD  # GF_ACTION
    gf_max_ver_dist_m: float | None = None  # GF_MAX_VER_DIST (0 = off on PX4)
    com_disarm_land_s: float = 2.0  # COM_DISARM_LAND
    com_disarm_prflt_s: float = 10.0  # COM_DISARM_PRFLT
    bat_low_thr: float = 0.15  # BAT_LOW_THR
    bat_crit_thr: float = 0.07  # BAT_CRIT_THR
    #: Vehicle seconds from a new mission to its feasibility verdict: PX4 SITL showed
    #: the new mission valid 0.24 s (wall) after the ack at 5x (1.2 s of vehicle time),
    #: 0.78 s at 1x.
    feasibility_delay_s: float = 1.0


_TAKEOFF_STATES = {Px4Mode.AUTO_TAKEOFF}
_RTL_CLIMB, _RTL_RETURN, _RTL_DESCEND = "climb", "return", "descend"


@dataclass
class Navigator:
    """The simulated vehicle's state and behaviour (see the module docstring).

    Parameters
    ----------
    frame
        The vehicle's local frame: origin = home, ``origin_alt_m`` = home AMSL.
    params
        PX4 parameters.
    statustext
        Called with ``(text, severity)`` for every STATUSTEXT the vehicle sends.
    on_reached
        Called with the seq of each mission item reached.
    on_current
        Called with the new current seq whenever it changes.
    """

    frame: LocalFrame
    params: Px4Params
    statustext: Callable[[str, int], None]
    on_reached: Callable[[int], None]
    on_current: Callable[[int], None]
    camera_pitch_deg: float = -45.0
    gimbal_tracks_roi: bool = False
    t: float = 0.0
    pm: PointMass = field(default_factory=PointMass)
    battery: Battery = field(default_factory=Battery)
    home_valid: bool = False
    armed: bool = False
    landed: bool = True
    mode: Px4Mode = Px4Mode.AUTO_LOITER
    mission: list[WireItem] = field(default_factory=list)
    mission_valid: bool = False
    current_seq: int = 0
    seq_reached: int = -1
    finished: bool = False
    mission_state: MissionState = MissionState.NO_MISSION
    roi: tuple[float, float, float] | None = None
    fence: Geofence | None = None
    fence_items: list[WireItem] = field(default_factory=list)
    #: The current index as last published (what MISSION_CURRENT reports).
    published_seq: int = 0
    # internal
    _hold: tuple[float, float, float] | None = None
    _reposition: tuple[float, float, float] | None = None
    _takeoff_alt: float = 2.5
    _item_started: bool = False
    _item_at_pos_since: float | None = None
    _implicit_takeoff: float | None = None
    _speed: float | None = None
    _rtl_phase: str = _RTL_CLIMB
    _rtl_alt: float = 30.0
    _landing: bool = False
    _landed_at: float | None = None
    _armed_at: float = 0.0
    _took_off: bool = False
    _check_at: float | None = None
    _breached: bool = False
    _bat_warned: int = 0
    _arm_reason: str = ""
    _reached_in_cycle: int | None = None
    _publish_due: bool = False

    # ---------------------------------------------------------------------------------
    # derived state

    @property
    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self._landing or self.mode is Px4Mode.AUTO_LAND:
            return LandedState.LANDING
        if self.mode is Px4Mode.AUTO_TAKEOFF or self._implicit_takeoff is not None:
            return LandedState.TAKEOFF
        return LandedState.IN_AIR

    @property
    def mission_mode_active(self) -> bool:
        return self.mode in (Px4Mode.AUTO_MISSION, Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_LAND)

    def update_mission_state(self) -> MissionState:
        """PX4's ``MavlinkMissionManager::update_mission_state`` (sticky like PX4's)."""
        if not self.mission or not self.mission_valid:
            self.mission_state = MissionState.NO_MISSION
        elif self.finished:
            self.mission_state = MissionState.COMPLETE
        elif self.mission_mode_active:
            self.mission_state = MissionState.ACTIVE
        elif self.seq_reached >= 0:
            self.mission_state = MissionState.PAUSED
        elif self.current_seq < 1 or self.mission_state is MissionState.NO_MISSION:
            self.mission_state = MissionState.NOT_STARTED
        return self.mission_state

    @property
    def camera_pitch(self) -> float:
        """Gimbal pitch, degrees (negative = down)."""
        if self.gimbal_tracks_roi and self.roi is not None:
            d = math.hypot(self.roi[0] - self.pm.e, self.roi[1] - self.pm.n)
            return -math.degrees(math.atan2(self.pm.u - self.roi[2], max(d, 1e-6)))
        return self.camera_pitch_deg

    # ---------------------------------------------------------------------------------
    # commands (return a MAV_RESULT)

    def arm(self, *, reason: str = "") -> int:
        if self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.home_valid:
            self.statustext("Arming denied: Resolve system health failures first", SEV_CRIT)
            return mavlink.MAV_RESULT_DENIED
        if self.battery.remaining < self.params.bat_crit_thr:
            self.statustext("Arming denied: Resolve system health failures first", SEV_CRIT)
            return mavlink.MAV_RESULT_DENIED
        self.armed = True
        self._armed_at = self.t
        self._took_off = False
        if reason:
            self.statustext(reason, SEV_INFO)
        return mavlink.MAV_RESULT_ACCEPTED

    def disarm(self, *, force: bool = False, reason: str = "") -> int:
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self.statustext("Disarming denied: not landed", SEV_CRIT)
            return mavlink.MAV_RESULT_DENIED
        self.armed = False
        self._landing = False
        if reason:
            self.statustext(reason, SEV_INFO)
        return mavlink.MAV_RESULT_ACCEPTED

    def set_mode(self, mode: Px4Mode) -> int:
        if mode is Px4Mode.AUTO_MISSION and not (self.mission and self.mission_valid):
            self.statustext("Switching to Mission is currently not available", SEV_CRIT)
            return mavlink.MAV_RESULT_DENIED
        if (
            mode in (Px4Mode.AUTO_RTL, Px4Mode.AUTO_LAND, Px4Mode.AUTO_TAKEOFF)
            and not self.home_valid
        ):
            return mavlink.MAV_RESULT_DENIED
        self._enter(mode)
        return mavlink.MAV_RESULT_ACCEPTED

    def takeoff(self, alt_amsl_m: float | None) -> int:
        if not self.home_valid:
            return mavlink.MAV_RESULT_DENIED
        if alt_amsl_m is not None and math.isfinite(alt_amsl_m):
            alt = alt_amsl_m - self.frame.origin_alt_m
        else:
            alt = self.params.mis_takeoff_alt_m
        self._takeoff_alt = max(alt, self.params.mis_takeoff_alt_m)
        self._enter(Px4Mode.AUTO_TAKEOFF)
        return mavlink.MAV_RESULT_ACCEPTED

    def mission_start(self, first_item: float) -> int:
        n = len(self.mission)
        if not (self.mission and self.mission_valid):
            self.statustext("Mission start denied! No valid mission", SEV_CRIT)
            return mavlink.MAV_RESULT_DENIED
        if not (math.isfinite(first_item) and -1 <= first_item < n):
            return mavlink.MAV_RESULT_DENIED
        if (
            not self.armed
            and self.arm(reason="Armed by mission start") != mavlink.MAV_RESULT_ACCEPTED
        ):
            self.statustext("Mission start denied", SEV_CRIT)
            return mavlink.MAV_RESULT_DENIED
        if first_item >= 0:
            self.set_current(int(first_item))
        if self.finished:
            self.set_current(0)
        self._enter(Px4Mode.AUTO_MISSION)
        return mavlink.MAV_RESULT_ACCEPTED

    def reposition(self, e: float, n: float, u: float | None) -> int:
        if not self.armed or self.landed:
            return mavlink.MAV_RESULT_DENIED
        self._enter(Px4Mode.AUTO_LOITER)
        self._reposition = (e, n, self.pm.u if u is None else u)
        return mavlink.MAV_RESULT_ACCEPTED

    def set_speed(self, speed_m_s: float) -> int:
        if not speed_m_s > 0:
            return mavlink.MAV_RESULT_DENIED
        self._speed = min(speed_m_s, 20.0)
        return mavlink.MAV_RESULT_ACCEPTED

    # ---------------------------------------------------------------------------------
    # mission host (called by the mission protocol)

    def set_current(self, seq: int) -> None:
        """Set the current item (reported by the next cycle, after its DO items ran)."""
        if not 0 <= seq < max(1, len(self.mission)):
            return
        self.current_seq = seq
        self.finished = False
        self._item_started = False
        self._item_at_pos_since = None

    def list_replaced(self, mission_type: int, items: list[WireItem], current_flag: int) -> None:
        if mission_type == MISSION:
            flying = self.mode is Px4Mode.AUTO_MISSION and not self.landed
            self.mission = list(items)
            self.finished = False
            self._item_started = False
            self._item_at_pos_since = None
            if 0 <= current_flag < len(items):
                self.current_seq = current_flag
            else:  # none flagged: the old index, clamped to the new list
                self.current_seq = max(0, min(self.current_seq, len(items) - 1))
            if flying and items:
                self.roi = None  # PX4 drops the old mission's ROI
            else:
                self.seq_reached = -1
            if not items:
                self.mission_valid = False
                if self.mode is Px4Mode.AUTO_MISSION:
                    self._enter(Px4Mode.AUTO_LOITER)
            self._publish_due = True  # a new mission result goes out next cycle
        elif mission_type == FENCE:
            self.fence_items = list(items)
            self.fence = self._build_fence(items)
        self._check_at = self.t + self.params.feasibility_delay_s

    def _build_fence(self, items: list[WireItem]) -> Geofence | None:
        if not items:
            return None
        inc: list[Polygon] = []
        exc: list[Polygon] = []
        inc_c: list[Circle] = []
        exc_c: list[Circle] = []
        i = 0
        while i < len(items):
            it = items[i]
            if it.command in (5001, 5002):
                k = max(3, int(it.param1 + 0.5))
                verts = items[i : i + k]
                pts = [self.frame.to_en(v.lat_deg, v.lon_deg) for v in verts]
                try:
                    poly = Polygon(pts)
                except ValueError:  # pragma: no cover - malformed polygon
                    poly = None
                if poly is not None and poly.is_valid and not poly.is_empty:
                    (inc if it.command == 5001 else exc).append(poly)
                i += k
                continue
            if it.command in (5003, 5004):
                e, n = self.frame.to_en(it.lat_deg, it.lon_deg)
                c = Circle(center_e_m=e, center_n_m=n, radius_m=max(it.param1, 0.01))
                (inc_c if it.command == 5003 else exc_c).append(c)
            i += 1
        if not inc and not inc_c:
            inc_c.append(Circle(center_e_m=0.0, center_n_m=0.0, radius_m=1e6))  # no inclusion limit
        try:
            fence = Geofence(
                inclusion_polygons=tuple(inc),
                inclusion_circles=tuple(inc_c),
                exclusion_polygons=tuple(exc),
                exclusion_circles=tuple(exc_c),
            )
        except ValueError:
            return None
        if not fence.contains((0.0, 0.0)):
            self.statustext("Geofence invalid, doesn't contain Home position", SEV_CRIT)
            return None
        return fence

    # ---------------------------------------------------------------------------------
    # mode changes

    def _enter(self, mode: Px4Mode) -> None:
        prev = self.mode
        self.mode = mode
        self._reposition = None
        self._landing = mode is Px4Mode.AUTO_LAND
        if mode is Px4Mode.AUTO_LOITER or mode not in (
            Px4Mode.AUTO_MISSION, Px4Mode.AUTO_RTL, Px4Mode.AUTO_LAND, Px4Mode.AUTO_TAKEOFF
        ):  # fmt: skip
            self._hold = self._stopping_point()
        if mode is Px4Mode.AUTO_RTL and prev is not Px4Mode.AUTO_RTL:
            self._rtl_phase = _RTL_CLIMB
            self._rtl_alt = max(self.pm.u, self.params.rtl_return_alt_m)
            if not self.landed:
                self.statustext("Returning to launch", SEV_INFO)
                self.statustext(
                    f"RTL: start return at {self.frame.origin_alt_m + self._rtl_alt:.0f} m "
                    f"({self._rtl_alt:.0f} m above destination)",
                    SEV_INFO,
                )
        if mode is Px4Mode.AUTO_LAND and prev is not Px4Mode.AUTO_LAND and not self.landed:
            self.statustext("Landing at current position", SEV_INFO)
        if mode is Px4Mode.AUTO_MISSION and prev is not Px4Mode.AUTO_MISSION:
            self._item_started = False
            self._item_at_pos_since = None
            self._publish_due = True
            self.statustext("Executing Mission", SEV_INFO)
            if self.landed:
                seq = self.current_seq
                it = self.mission[seq] if seq < len(self.mission) else None
                alt = self._item_pos(it)[2] if it is not None and it.is_global else 0.0
                alt = max(alt, self.params.mis_takeoff_alt_m)
                self.statustext(f"Climb to {alt:.1f} meters above home", SEV_INFO)

    def _stopping_point(self) -> tuple[float, float, float]:
        pm = self.pm
        a = self.params.limits.acc_xy_m_s2
        sp = math.hypot(pm.ve, pm.vn)
        if sp < 1e-6:
            return (pm.e, pm.n, pm.u)
        d = sp * sp / (2 * a)
        return (pm.e + pm.ve / sp * d, pm.n + pm.vn / sp * d, pm.u)

    # ---------------------------------------------------------------------------------
    # simulation step

    def step(self, dt: float) -> None:
        """Advance ``dt`` simulated seconds: one navigator cycle, then its publication."""
        self._step(dt)
        self._publish()

    def _publish(self) -> None:
        """PX4's per-cycle ``mission_result``: the last item reached in the cycle, then
        the current item when it changed."""
        reached, self._reached_in_cycle = self._reached_in_cycle, None
        if reached is not None:
            self.on_reached(reached)
        if self.current_seq != self.published_seq or self._publish_due:
            self._publish_due = False
            self.published_seq = self.current_seq
            self.on_current(self.current_seq)

    def _step(self, dt: float) -> None:
        self.t += dt
        self.battery.step(dt, armed=self.armed)
        if self._check_at is not None and self.t >= self._check_at and self.home_valid:
            self._check_at = None
            self._run_check()
        if not self.armed:
            self.pm.stop()
            self.pm.u = 0.0
            self.landed = True
            return
        if (
            self.landed
            and not self._took_off
            and self.t - self._armed_at > self.params.com_disarm_prflt_s
        ) and not self._wants_to_climb():
            self.disarm(reason="Disarmed by auto preflight disarming")
            return
        target, yaw, descent = self._setpoint()
        self.pm.step(
            dt,
            target,
            self.params.limits,
            yaw_target_deg=yaw,
            speed_xy_m_s=self._speed,
            descent_m_s=descent,
        )
        if self.landed and self.pm.u > 0.3:
            self.landed = False
            self._took_off = True
            self.statustext("Takeoff detected", SEV_INFO)
        self._advance(dt)
        if self.mode is Px4Mode.AUTO_MISSION and not self.finished:
            self._execute_do_items()  # in the cycle that reached the item before them
        self._check_landing()
        self._check_fence()
        self._check_battery()

    def _wants_to_climb(self) -> bool:
        if self.mode is Px4Mode.AUTO_TAKEOFF:
            return True
        return self.mode is Px4Mode.AUTO_MISSION and bool(self.mission) and not self.finished

    def _yaw_to(self, e: float, n: float) -> float | None:
        if math.hypot(e - self.pm.e, n - self.pm.n) < 0.5:
            return None
        return bearing_deg((self.pm.e, self.pm.n), (e, n))

    def _roi_yaw(self) -> float | None:
        if self.roi is None:
            return None
        return self._yaw_to(self.roi[0], self.roi[1])

    def _descent_speed(self) -> float:
        p = self.params
        u = self.pm.u
        if u > p.land_alt1_m:
            return p.limits.descent_m_s
        if u > p.land_alt2_m:
            k = (u - p.land_alt2_m) / (p.land_alt1_m - p.land_alt2_m)
            return p.land_speed_m_s + k * (p.limits.descent_m_s - p.land_speed_m_s)
        return p.land_speed_m_s

    def _setpoint(self) -> tuple[tuple[float, float, float] | None, float | None, float | None]:
        pm = self.pm
        mode = self.mode
        if self.landed and mode in (Px4Mode.AUTO_RTL, Px4Mode.AUTO_LAND):
            return None, None, None  # nothing to return from or land on: stay on the ground
        if self._landing or (mode is Px4Mode.AUTO_RTL and self._rtl_phase == _RTL_DESCEND):
            e, n = (pm.e, pm.n) if self._landing else (0.0, 0.0)
            return (e, n, -1.0), None, self._descent_speed()
        if mode is Px4Mode.AUTO_TAKEOFF:
            return (pm.e, pm.n, self._takeoff_alt), None, None
        if mode is Px4Mode.AUTO_RTL:
            if self._rtl_phase == _RTL_CLIMB:
                return (pm.e, pm.n, self._rtl_alt), None, None
            return (0.0, 0.0, self._rtl_alt), self._yaw_to(0.0, 0.0), None
        if mode is Px4Mode.AUTO_MISSION:
            return self._mission_setpoint()
        if self._reposition is not None:
            r = self._reposition
            return r, self._roi_yaw() or self._yaw_to(r[0], r[1]), None
        return self._hold, self._roi_yaw(), None

    def _item_pos(self, it: WireItem) -> tuple[float, float, float]:
        e, n = self.frame.to_en(it.lat_deg, it.lon_deg)
        alt = it.z if it.relative_alt else it.z - self.frame.origin_alt_m
        return e, n, alt

    def _execute_do_items(self) -> None:
        """DO items at the current index take effect at once; the index moves on to
        the next position item (or the end)."""
        guard = 0
        while self.current_seq < len(self.mission) and guard < 10000:
            guard += 1
            it = self.mission[self.current_seq]
            if it.command == 195:
                self.roi = self._item_pos(it)
            elif it.command in (197,) or (it.command in (80, 201) and int(it.param1) == 0):
                self.roi = None
            elif it.command in (80, 201) and int(it.param1) == 3:
                self.roi = self._item_pos(it)
            elif it.command == 178:
                if it.param2 > 0:
                    self._speed = min(it.param2, 20.0)
            elif it.command in (16, 17, 19, 20, 21, 22, 31, 84, 85, 93):
                break
            if self.finished:
                break
            # any other DO/camera item: nothing to simulate
            self._go_next(report=True)  # PX4 counts a DO item reached once it ran

    def _mission_setpoint(
        self,
    ) -> tuple[tuple[float, float, float] | None, float | None, float | None]:
        self._execute_do_items()
        if self.finished or self.current_seq >= len(self.mission):
            return self._hold, self._roi_yaw(), None
        it = self.mission[self.current_seq]
        pm = self.pm
        if self.landed or self._implicit_takeoff is not None:
            if it.command != 22 and self._implicit_takeoff is None:
                # Starting on the ground with no takeoff item: climb first.
                self._implicit_takeoff = max(self.params.mis_takeoff_alt_m, self._item_pos(it)[2])
            if self._implicit_takeoff is not None:
                if pm.u >= self._implicit_takeoff - self.params.nav_mc_alt_rad_m:
                    self._implicit_takeoff = None
                else:
                    return (pm.e, pm.n, self._implicit_takeoff), None, None
        if it.command == 22:
            _, _, alt = self._item_pos(it)
            return (pm.e, pm.n, alt), None, None
        if it.command == 20:
            return None, None, None
        e, n, alt = self._item_pos(it)
        if it.command == 21:
            if math.hypot(e - pm.e, n - pm.n) <= self.params.nav_acc_rad_m:
                self._landing = True
            return (e, n, pm.u), self._yaw_to(e, n), None
        yaw = self._roi_yaw()
        if yaw is None and it.command in (16, 17, 19):
            if math.isfinite(it.param4) and math.hypot(e - pm.e, n - pm.n) < 2.0:
                yaw = it.param4
            else:
                yaw = self._yaw_to(e, n)
                if yaw is None and math.isfinite(it.param4):
                    yaw = it.param4
        return (e, n, alt), yaw, None

    def _advance(self, dt: float) -> None:
        """Item completion in AUTO.MISSION and the end of AUTO.TAKEOFF/RTL phases."""
        pm = self.pm
        if self.mode is Px4Mode.AUTO_TAKEOFF and not self.landed:
            if abs(pm.u - self._takeoff_alt) <= 0.1:
                self._enter(Px4Mode.AUTO_LOITER)
            return
        if self.mode is Px4Mode.AUTO_RTL and not self._landing:
            if self._rtl_phase == _RTL_CLIMB and pm.u >= self._rtl_alt - 0.1:
                self._rtl_phase = _RTL_RETURN
            elif self._rtl_phase == _RTL_RETURN and math.hypot(pm.e, pm.n) <= 0.1:
                self._rtl_phase = _RTL_DESCEND
                self.statustext("RTL: land at destination", SEV_INFO)
            return
        if self.mode is not Px4Mode.AUTO_MISSION or self.finished:
            return
        if self.current_seq >= len(self.mission) or self._implicit_takeoff is not None:
            return
        it = self.mission[self.current_seq]
        p = self.params
        if it.command == 22:
            _, _, alt = self._item_pos(it)
            if not self.landed and abs(pm.u - alt) <= p.nav_mc_alt_rad_m:
                self._go_next(report=True)
            return
        if it.command == 20:
            self._go_next(report=True)
            self._enter(Px4Mode.AUTO_RTL)
            return
        if it.command == 21 or it.command == 17:
            return  # land completes on touchdown; loiter unlimited never completes
        if it.command not in (16, 19, 31):
            self._go_next(report=True)
            return
        e, n, alt = self._item_pos(it)
        radius = it.param2 if it.command == 16 and it.param2 > 0.001 else p.nav_acc_rad_m
        at_pos = math.hypot(e - pm.e, n - pm.n) <= radius and abs(alt - pm.u) <= p.nav_mc_alt_rad_m
        want_yaw = self._roi_yaw()
        if want_yaw is None and it.command == 16 and math.isfinite(it.param4):
            want_yaw = it.param4
        yaw_ok = want_yaw is None or abs(wrap180(want_yaw - pm.yaw_deg)) <= p.mis_yaw_err_deg
        if not (at_pos and yaw_ok):
            self._item_at_pos_since = None
            return
        if self._item_at_pos_since is None:
            self._item_at_pos_since = self.t
        hold = it.param1 if it.command in (16, 19) and math.isfinite(it.param1) else 0.0
        if self.t - self._item_at_pos_since + 1e-9 >= max(0.0, hold):
            self._go_next(report=True)

    def _go_next(self, *, report: bool) -> None:
        if report:
            self.seq_reached = self.current_seq
            self._reached_in_cycle = self.current_seq
        self._item_at_pos_since = None
        if self.current_seq + 1 >= len(self.mission):
            self.finished = True
            if self.mode is Px4Mode.AUTO_MISSION and self.mission[self.current_seq].command not in (
                20,
                21,
            ):
                self.statustext("Mission finished, loitering", SEV_INFO)
                self._enter(Px4Mode.AUTO_LOITER)
            return
        self.current_seq += 1

    def _check_landing(self) -> None:
        landing = self._landing or (
            self.mode is Px4Mode.AUTO_RTL and self._rtl_phase == _RTL_DESCEND
        )
        if not landing:
            self._landed_at = None
            return
        if self.pm.u > 0.0:
            return
        if not self.landed:
            self.landed = True
            self.pm.stop()
            self.statustext("Landing detected", SEV_INFO)
            self._landed_at = self.t
            in_mission = self.mode is Px4Mode.AUTO_MISSION and self.current_seq < len(self.mission)
            if in_mission and self.mission[self.current_seq].command == 21:
                self._go_next(report=True)
        if (
            self._landed_at is not None
            and self.t - self._landed_at >= self.params.com_disarm_land_s
        ):
            self.disarm(reason="Disarmed by landing")

    def _check_fence(self) -> None:
        if self.fence is None or self.landed:
            self._breached = False
            return
        p = self.params
        why = None
        if not self.fence.contains((self.pm.e, self.pm.n)):
            why = "Geofence: approaching or outside geofence"
        elif p.gf_max_ver_dist_m is not None and self.pm.u > p.gf_max_ver_dist_m:
            why = "Geofence: exceeding maximum altitude above Home"
        if why is None:
            self._breached = False
            return
        if self._breached:
            return
        self._breached = True
        action = p.gf_action
        if action is GeofenceAction.NONE:
            return
        # PX4 SITL, GF_ACTION 3 on a breach: the reason, then its failsafe's words
        self.statustext(why, SEV_CRIT)
        if action is GeofenceAction.WARN:
            return
        self.statustext("Failsafe activated", SEV_CRIT)
        if action is GeofenceAction.HOLD:
            self._enter(Px4Mode.AUTO_LOITER)
        elif action is GeofenceAction.RETURN:
            self._enter(Px4Mode.AUTO_RTL)
        elif action in (GeofenceAction.LAND, GeofenceAction.TERMINATE):
            self._enter(Px4Mode.AUTO_LAND)

    def _check_battery(self) -> None:
        r = self.battery.remaining
        p = self.params
        if r < p.bat_crit_thr and self._bat_warned < 2:
            self._bat_warned = 2
            self.statustext("Critical battery", SEV_EMERG)
            if not self.landed and self.mode is not Px4Mode.AUTO_LAND:
                self._enter(Px4Mode.AUTO_RTL)
        elif r < p.bat_low_thr and self._bat_warned < 1:
            self._bat_warned = 1
            self.statustext("Low battery", SEV_WARN)

    def _run_check(self) -> None:
        verdict = check_mission(
            self.mission,
            fence=self.fence,
            frame=self.frame,
            max_alt_m=self.params.gf_max_ver_dist_m,
            landed=self.landed,
            nav_acc_rad_m=self.params.nav_acc_rad_m,
        )
        self.mission_valid = verdict.valid
        if verdict.message:
            self.statustext(verdict.message, SEV_CRIT)
        if not verdict.valid and self.mode is Px4Mode.AUTO_MISSION and not self.landed:
            self._enter(Px4Mode.AUTO_LOITER)

    def home_set(self) -> None:
        """GPS fix: home is the current position; pending checks may run."""
        self.home_valid = True
        if self._check_at is None and (self.mission or self.fence_items):
            self._check_at = self.t
