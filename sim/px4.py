"""A simulated PX4 multicopter on a real MAVLink/UDP link.

:class:`SimulatedPX4` is what a MAVLink client (MAVSDK, QGroundControl, pymavlink) sees
of PX4 SITL for everything Co-GLANCE uses: HEARTBEAT as PX4 sends it (autopilot 12,
quadrotor, PX4's base/custom mode encoding), AUTOPILOT_VERSION with the capability bits
MAVSDK needs, the command protocol with COMMAND_ACK results, PX4's mission protocol
for the mission, fence and rally lists (:mod:`sim.px4_mission`), the feasibility check
after the acknowledgement (:mod:`sim.px4_feasibility`), telemetry at PX4-like rates, and
flight (:mod:`sim.px4_navigator`, :mod:`sim.px4_dynamics`).

Like PX4 SITL's offboard link it binds its own UDP port and *sends* to a fixed
address (``udpout:127.0.0.1:14540`` by default, where MAVSDK listens with
``udpin://0.0.0.0:14540``), and answers whoever talks to it; with ``udpin:HOST:PORT``
it waits for a client to dial in.

**Time.** ``speedup`` K runs the simulated world K times faster than the wall clock:
flight, hold times, battery, the GPS fix and boot delays and the navigator's
feasibility delay are simulated time. The link is not: heartbeats, telemetry rates,
command handling and mission-protocol retries/timeouts stay in wall-clock time,
because the client's timeouts are wall-clock too.

**Hooks for tests and the controller:** :meth:`SimulatedPX4.pose` (true pose, camera
pitch included), :meth:`SimulatedPX4.cut_link`, :meth:`SimulatedPX4.displace` (a gust),
:meth:`SimulatedPX4.inject_breach`, :meth:`SimulatedPX4.set_params`,
:meth:`SimulatedPX4.state`, :attr:`SimulatedPX4.statustexts`.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

from shapely.geometry import Point
from shapely.ops import nearest_points

from coglance.errors import SimulationError
from coglance.fleet.geo import LocalFrame
from coglance.sim.px4_dynamics import Battery
from coglance.sim.px4_mission import FENCE, MISSION, RALLY, MissionManager, ProtocolTiming
from coglance.sim.px4_navigator import (
    GeofenceAction,
    LandedState,
    MissionState,
    Navigator,
    Px4Params,
)
from coglance.sim.px4_wire import CAPABILITIES, MissionCurrent, Px4Mode, mavlink, new_codec

__all__ = [
    "GeofenceAction",
    "Px4Params",
    "SimulatedPX4",
    "VehicleConfig",
    "VehiclePose",
    "VehicleState",
    "parse_mavlink_url",
]

log = logging.getLogger(__name__)

#: Default telemetry rates, Hz (wall clock); SET_MESSAGE_INTERVAL changes them.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "GLOBAL_POSITION_INT": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "ATTITUDE": 10.0,
    "ATTITUDE_QUATERNION": 10.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 0.5,
    "GPS_RAW_INT": 1.0,
    "MISSION_CURRENT": 1.0,
}
_MSG_IDS = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in DEFAULT_RATES_HZ}
_NAME_BY_ID = {v: k for k, v in _MSG_IDS.items()}
_MAX_RATE_HZ = 50.0
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)
_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
_FORCE_MAGIC = 21196.0


def parse_mavlink_url(url: str) -> tuple[str, str, int]:
    """``udpout:HOST:PORT`` / ``udpin:HOST:PORT`` (``//`` optional) → (mode, host, port).

    Raises
    ------
    SimulationError
        For any other form, naming what is allowed.
    """
    text = url.strip()
    for mode in ("udpout", "udpin"):
        for sep in ("://", ":"):
            prefix = mode + sep
            if text.startswith(prefix):
                rest = text[len(prefix) :]
                host, _, port = rest.rpartition(":")
                try:
                    p = int(port)
                except ValueError:
                    break
                if not 0 <= p <= 65535:
                    break
                return mode, host or "0.0.0.0", p
    raise SimulationError(
        f"mavlink address {url!r} is not supported; use udpout:HOST:PORT (send to a client, "
        "like PX4 SITL) or udpin:HOST:PORT (wait for a client to dial in)"
    )


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    """How to start a :class:`SimulatedPX4`.

    Parameters
    ----------
    home_lat_deg, home_lon_deg, home_alt_amsl_m
        Where the vehicle boots (and its home), WGS84 degrees / metres.
    mavlink
        ``udpout:HOST:PORT`` (default, PX4 SITL's offboard link to 14540) or
        ``udpin:HOST:PORT``.
    bind_port
        Own UDP port for ``udpout`` (0 = any free port; PX4 SITL uses 14580).
    bind_host
        Address to bind for ``udpout``.
    speedup
        Simulated seconds per wall-clock second (≥ 0.1).
    params
        PX4 parameters (speeds, acceptance radii, RTL altitude, ``GF_ACTION`` …).
    boot_delay_s, gps_fix_delay_s
        Simulated seconds from start to the first HEARTBEAT and to the GPS fix/home
        (PX4 SITL: ~1.6 s and ~3 s).
    camera_pitch_deg
        Gimbal pitch, degrees, negative down.
    gimbal_tracks_roi
        Point the gimbal at the ROI when one is set (else a fixed pitch).
    rates_hz
        Telemetry rates overriding :data:`DEFAULT_RATES_HZ`.
    timing
        Mission-protocol retry and timeout (wall clock).
    battery_capacity_mah
        Battery capacity (15 A while armed).
    """

    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_amsl_m: float = 488.0
    mavlink: str = "udpout:127.0.0.1:14540"
    bind_port: int = 0
    bind_host: str = "127.0.0.1"
    speedup: float = 1.0
    params: Px4Params = field(default_factory=Px4Params)
    boot_delay_s: float = 1.6
    gps_fix_delay_s: float = 3.0
    camera_pitch_deg: float = -45.0
    gimbal_tracks_roi: bool = False
    rates_hz: dict[str, float] = field(default_factory=dict)
    timing: ProtocolTiming = field(default_factory=ProtocolTiming)
    battery_capacity_mah: float = 5000.0
    system_id: int = 1
    component_id: int = 1

    def __post_init__(self) -> None:
        if not -90 <= self.home_lat_deg <= 90 or not -180 <= self.home_lon_deg <= 180:
            raise SimulationError(
                f"home {self.home_lat_deg}, {self.home_lon_deg} is not a WGS84 position"
            )
        if not self.speedup >= 0.1:
            raise SimulationError(f"speedup must be >= 0.1, got {self.speedup}")
        if not -90.0 <= self.camera_pitch_deg <= 0.0:
            raise SimulationError(
                "camera_pitch_deg must be in [-90, 0] (negative = down), "
                f"got {self.camera_pitch_deg}"
            )
        parse_mavlink_url(self.mavlink)
        unknown = set(self.rates_hz) - set(DEFAULT_RATES_HZ)
        if unknown:
            raise SimulationError(
                f"no telemetry stream named {sorted(unknown)}; known: {sorted(DEFAULT_RATES_HZ)}"
            )


@dataclass(frozen=True, kw_only=True)
class VehiclePose:
    """The vehicle's true pose (for rendering simulated camera frames).

    ``e_m``/``n_m``/``u_m`` are ENU metres in the vehicle's own frame (home at the
    origin); use :meth:`SimulatedPX4.pose_in` for another frame. Yaw is the compass
    heading of the body and of the camera (the gimbal yaws with the body); camera pitch
    is negative downward.
    """

    time_s: float
    e_m: float
    n_m: float
    u_m: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float
    ve_m_s: float
    vn_m_s: float
    vu_m_s: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    camera_pitch_deg: float

    @property
    def camera_yaw_deg(self) -> float:
        return self.yaw_deg


@dataclass(frozen=True, kw_only=True)
class VehicleState:
    """A snapshot of what the vehicle believes (for tests and diagnostics)."""

    booted: bool
    home_valid: bool
    armed: bool
    mode: Px4Mode
    landed_state: LandedState
    mission_count: int
    mission_valid: bool
    mission_state: MissionState
    current_seq: int
    seq_reached: int
    fence_active: bool
    roi: tuple[float, float, float] | None
    battery_remaining: float
    link_cut: bool
    peer: tuple[str, int] | None


def _euler_to_quat(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


class SimulatedPX4:
    """A PX4-compatible simulated vehicle; see the module docstring.

    Use as a context manager, or :meth:`start` / :meth:`stop`::

        with SimulatedPX4(VehicleConfig(mavlink=f"udpout:127.0.0.1:{port}", speedup=20)) as v:
            ...  # MAVSDK: udpin://127.0.0.1:<port>
    """

    def __init__(self, config: VehicleConfig | None = None) -> None:
        self.config = cfg = config or VehicleConfig()
        self._mode, host, port = parse_mavlink_url(cfg.mavlink)
        self._target = (host, port) if self._mode == "udpout" else None
        self._bind = (cfg.bind_host, cfg.bind_port) if self._mode == "udpout" else (host, port)
        self.frame = LocalFrame(
            origin_lat_deg=cfg.home_lat_deg,
            origin_lon_deg=cfg.home_lon_deg,
            origin_alt_m=cfg.home_alt_amsl_m,
        )
        self._lock = threading.RLock()
        self._codec = new_codec(cfg.system_id, cfg.component_id)
        self.statustexts: list[tuple[float, int, str]] = []
        self.nav = Navigator(
            frame=self.frame,
            params=cfg.params,
            statustext=self._statustext,
            on_reached=self._on_reached,
            on_current=self._on_current,
            camera_pitch_deg=cfg.camera_pitch_deg,
            gimbal_tracks_roi=cfg.gimbal_tracks_roi,
            battery=Battery(capacity_mah=cfg.battery_capacity_mah),
        )
        self.missions = MissionManager(
            host=self.nav,
            send=self._send,
            system_id=cfg.system_id,
            component_id=cfg.component_id,
            timing=cfg.timing,
        )
        self._rates = {**DEFAULT_RATES_HZ, **cfg.rates_hz}
        self._next_due: dict[str, float] = {}
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._peer: tuple[str, int] | None = self._target
        self._cut = False
        self._booted = False
        self._t0_wall = 0.0
        self._reached_repeats = 0
        self._text_id = 0
        self.received: dict[str, int] = {}

    # ---------------------------------------------------------------------------------
    # lifecycle

    @classmethod
    def on_loopback(cls, **config: Any) -> tuple[SimulatedPX4, str]:
        """Start a vehicle that sends to a free loopback port, as SITL sends to 14540.

        ``config`` are :class:`VehicleConfig` fields (home, speed-up, params …).
        Returns the started vehicle and the URL a client opens to hear it
        (``udpin://127.0.0.1:<port>``); stop it with :meth:`stop`.
        """
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = int(probe.getsockname()[1])
        vehicle = cls(VehicleConfig(mavlink=f"udpout:127.0.0.1:{port}", **config)).start()
        return vehicle, f"udpin://127.0.0.1:{port}"

    def start(self) -> SimulatedPX4:
        """Bind the socket and start the vehicle thread (idempotent)."""
        if self._thread is not None:
            return self
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(self._bind)
        except OSError as exc:
            sock.close()
            raise SimulationError(
                f"cannot bind UDP {self._bind[0]}:{self._bind[1]} for the simulated PX4 "
                f"({exc.strerror}); choose another port"
            ) from exc
        sock.settimeout(0.005)
        self._sock = sock
        self._stop.clear()
        self._t0_wall = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="sim-px4", daemon=True)
        self._thread.start()
        log.info(
            "simulated PX4 on udp %s:%d (%s %s), home %.7f, %.7f, %.1f m, speed-up %g",
            *self.address,
            self._mode,
            f"{self._target[0]}:{self._target[1]}" if self._target else "any client",
            self.config.home_lat_deg,
            self.config.home_lon_deg,
            self.config.home_alt_amsl_m,
            self.config.speedup,
        )
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and close the socket (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():  # pragma: no cover - defensive
                raise SimulationError("the simulated PX4 thread did not stop")
        self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> SimulatedPX4:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` the vehicle's socket is bound to."""
        if self._sock is None:
            raise SimulationError("the simulated PX4 is not started")
        return self._sock.getsockname()[:2]

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ---------------------------------------------------------------------------------
    # hooks

    def pose(self) -> VehiclePose:
        """The true pose now."""
        with self._lock:
            pm = self.nav.pm
            lat, lon, alt = self.frame.to_wgs84(pm.e, pm.n, pm.u)
            roll, pitch = pm.tilt_deg()
            return VehiclePose(
                time_s=self.nav.t,
                e_m=pm.e, n_m=pm.n, u_m=pm.u,
                lat_deg=float(lat), lon_deg=float(lon), alt_amsl_m=float(alt), alt_rel_m=pm.u,
                ve_m_s=pm.ve, vn_m_s=pm.vn, vu_m_s=pm.vu,
                roll_deg=roll, pitch_deg=pitch, yaw_deg=pm.yaw_deg,
                camera_pitch_deg=self.nav.camera_pitch,
            )  # fmt: skip

    def pose_in(self, frame: LocalFrame) -> tuple[float, float, float]:
        """The true position as ENU metres in another frame (e.g. the site's)."""
        p = self.pose()
        e, n, u = frame.to_enu(p.lat_deg, p.lon_deg, p.alt_amsl_m)
        return float(e), float(n), float(u)

    def set_camera_pitch(self, pitch_deg: float) -> None:
        if not -90.0 <= pitch_deg <= 0.0:
            raise SimulationError(f"camera pitch must be in [-90, 0] degrees, got {pitch_deg}")
        with self._lock:
            self.nav.camera_pitch_deg = pitch_deg

    def cut_link(self, cut: bool = True) -> None:
        """Drop everything sent and received while ``cut`` (a radio link loss)."""
        with self._lock:
            self._cut = cut
        log.info("simulated PX4: link %s", "cut" if cut else "restored")

    def displace(self, de_m: float, dn_m: float, du_m: float = 0.0) -> None:
        """Push the vehicle (a gust): it then flies back to its setpoint."""
        with self._lock:
            pm = self.nav.pm
            pm.e += de_m
            pm.n += dn_m
            pm.u = max(0.0, pm.u + du_m)

    def inject_breach(self, margin_m: float = 3.0) -> None:
        """Push the flying vehicle ``margin_m`` across the nearest fence boundary.

        Raises
        ------
        SimulationError
            If no fence is active or the vehicle is on the ground.
        """
        with self._lock:
            fence = self.nav.fence
            pm = self.nav.pm
            if fence is None:
                raise SimulationError("no geofence is active on the simulated PX4")
            if self.nav.landed:
                raise SimulationError("the simulated PX4 is on the ground; a breach needs flight")
            here = Point(pm.e, pm.n)
            _, b = nearest_points(here, fence.region.boundary)
            de, dn = b.x - pm.e, b.y - pm.n
            d = math.hypot(de, dn)
            if d < 1e-6:  # pragma: no cover - on the boundary already
                de, dn, d = 1.0, 0.0, 1.0
            sign = 1.0 if fence.contains((pm.e, pm.n)) else -1.0
            pm.e = b.x + sign * de / d * margin_m
            pm.n = b.y + sign * dn / d * margin_m

    def set_params(self, **changes: Any) -> None:
        """Change PX4 parameters (fields of :class:`Px4Params`), e.g. ``gf_action=...``."""
        with self._lock:
            try:
                self.nav.params = replace(self.nav.params, **changes)
            except TypeError as exc:
                raise SimulationError(f"unknown PX4 parameter in {sorted(changes)}") from exc

    def state(self) -> VehicleState:
        with self._lock:
            nav = self.nav
            return VehicleState(
                booted=self._booted,
                home_valid=nav.home_valid,
                armed=nav.armed,
                mode=nav.mode,
                landed_state=nav.landed_state,
                mission_count=len(nav.mission),
                mission_valid=nav.mission_valid,
                mission_state=nav.update_mission_state(),
                current_seq=nav.current_seq,
                seq_reached=nav.seq_reached,
                fence_active=nav.fence is not None,
                roi=nav.roi,
                battery_remaining=nav.battery.remaining,
                link_cut=self._cut,
                peer=self._peer,
            )

    def stored_items(self, mission_type: int = MISSION) -> list[Any]:
        """The list the vehicle stores (wire form)."""
        with self._lock:
            return list(self.missions.lists[mission_type])

    @contextmanager
    def paused(self) -> Iterator[None]:
        """Hold the vehicle's lock (its thread waits) for consistent multi-step reads."""
        with self._lock:
            yield

    # ---------------------------------------------------------------------------------
    # the loop

    def _run(self) -> None:
        last = time.monotonic()
        sock = self._sock
        assert sock is not None
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65535)
            except TimeoutError:
                data, addr = b"", None
            except OSError:  # pragma: no cover - socket closed under us
                break
            now = time.monotonic()
            with self._lock:
                if data and self._booted and not self._cut:
                    self._peer = addr
                    self._receive(data, now)
                dt = now - last
                if dt >= 0.01:
                    last = now
                    self._simulate(dt * self.config.speedup, now)
                if self._booted:
                    self.missions.tick(now)
                    self._telemetry(now)
                busy, self.missions.busy_s = self.missions.busy_s, 0.0
            # Storing and sending items holds up the vehicle's MAVLink thread; a lockstep
            # PX4 SITL pays more for it the faster than real time it runs (ProtocolTiming),
            # measured up to 5x (what SIH sustains here), not extrapolated beyond
            if busy > 0 and self.config.speedup > 1.0:
                time.sleep(busy * (min(self.config.speedup, 5.0) - 1.0))

    def _simulate(self, dt_sim: float, now: float) -> None:
        nav = self.nav
        cfg = self.config
        steps = max(1, math.ceil(dt_sim / 0.05))
        h = dt_sim / steps
        for _ in range(steps):
            nav.step(h)
        if not self._booted and nav.t >= cfg.boot_delay_s:
            self._booted = True
        if self._booted and not nav.home_valid and nav.t >= cfg.gps_fix_delay_s:
            nav.home_set()

    # ---------------------------------------------------------------------------------
    # sending

    def _send(self, msg: Any) -> None:
        if self._cut or self._peer is None or self._sock is None:
            return
        with contextlib.suppress(OSError):  # the peer's port may be gone
            self._sock.sendto(msg.pack(self._codec), self._peer)

    def _statustext(self, text: str, severity: int) -> None:
        self.statustexts.append((time.monotonic(), severity, text))
        if len(self.statustexts) > 2000:
            del self.statustexts[:1000]
        log.info("simulated PX4 says: %s", text)
        if not self._booted:
            return
        raw = text.encode()
        if len(raw) <= 50:
            self._send(self._codec.statustext_encode(severity, raw))
            return
        # Longer texts go out in 50-byte chunks sharing an id (MAVLink 2 STATUSTEXT).
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for k, chunk in enumerate(chunks):
            self._send(self._codec.statustext_encode(severity, chunk, self._text_id, k))

    def _on_reached(self, seq: int) -> None:
        self._reached_repeats = 0
        self._send(self._codec.mission_item_reached_encode(seq))

    def _on_current(self, seq: int) -> None:
        self._send_mission_current()

    def _send_mission_current(self) -> None:
        nav = self.nav
        m = self.missions
        state = nav.update_mission_state()
        total = len(nav.mission) if nav.mission else 65535
        mode = 1 if nav.mission_mode_active else 2
        seq = max(0, nav.published_seq)
        self._send(
            MissionCurrent(seq, total, int(state), mode, mission_id=m.crcs[MISSION],
                           fence_id=m.crcs[FENCE], rally_points_id=m.crcs[RALLY])
        )  # fmt: skip

    def _time_boot_ms(self) -> int:
        return int(self.nav.t * 1000) & 0xFFFFFFFF

    def _telemetry(self, now: float) -> None:
        for name, hz in self._rates.items():
            if hz <= 0:
                continue
            due = self._next_due.get(name, 0.0)
            if now < due:
                continue
            self._next_due[name] = max(due + 1.0 / hz, now) if due else now + 1.0 / hz
            self._send_stream(name)

    def _send_stream(self, name: str) -> None:
        c = self._codec
        nav = self.nav
        pm = nav.pm
        fix = nav.home_valid
        if name == "HEARTBEAT":
            status = mavlink.MAV_STATE_ACTIVE if nav.armed else mavlink.MAV_STATE_STANDBY
            self._send(
                c.heartbeat_encode(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                    nav.mode.base_mode(armed=nav.armed), nav.mode.custom_mode, status, 3,
                )
            )  # fmt: skip
        elif name == "SYS_STATUS":
            health = _SENSORS if fix else _SENSORS & ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
            if fix and nav.battery.remaining > nav.params.bat_crit_thr:
                health |= _PREARM
            b = nav.battery
            self._send(
                c.sys_status_encode(
                    _SENSORS | _PREARM, _SENSORS, health, 200, int(b.voltage_v * 1000),
                    int(b.current_a * 100), int(b.remaining * 100), 0, 0, 0, 0, 0, 0,
                )
            )  # fmt: skip
        elif name == "BATTERY_STATUS":
            b = nav.battery
            volts = [int(b.voltage_v * 1000)] + [65535] * 9
            charge = (
                mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
                if b.remaining < nav.params.bat_crit_thr
                else mavlink.MAV_BATTERY_CHARGE_STATE_LOW
                if b.remaining < nav.params.bat_low_thr
                else mavlink.MAV_BATTERY_CHARGE_STATE_OK
            )
            self._send(
                c.battery_status_encode(
                    0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767,
                    volts, int(b.current_a * 100), int(b.consumed_mah), -1, int(b.remaining * 100),
                    0, charge, [0, 0, 0, 0], 0, 0,
                )
            )  # fmt: skip
        elif name == "EXTENDED_SYS_STATE":
            self._send(c.extended_sys_state_encode(0, int(nav.landed_state)))
        elif name == "MISSION_CURRENT":
            self._send_mission_current()
            # The last item reached is repeated (up to 10 times) whatever came since, a
            # new mission in flight or a MISSION_SET_CURRENT included, as PX4 SITL does.
            if nav.seq_reached >= 0 and self._reached_repeats < 10 and nav.mission:
                self._reached_repeats += 1
                self._send(c.mission_item_reached_encode(nav.seq_reached))
        elif name == "GPS_RAW_INT":
            lat, lon, alt = self.frame.to_wgs84(pm.e, pm.n, pm.u)
            self._send(
                c.gps_raw_int_encode(
                    int(nav.t * 1e6), 3 if fix else 1, round(lat * 1e7) if fix else 0,
                    round(lon * 1e7) if fix else 0, int(alt * 1000) if fix else 0,
                    70 if fix else 65535, 100 if fix else 65535,
                    int(math.hypot(pm.ve, pm.vn) * 100), int(pm.yaw_deg * 100) % 36000,
                    10 if fix else 0,
                )
            )  # fmt: skip
        elif not fix:
            return  # no position before the GPS fix (PX4 reports NaN / sends nothing)
        elif name == "GLOBAL_POSITION_INT":
            lat, lon, alt = self.frame.to_wgs84(pm.e, pm.n, pm.u)
            self._send(
                c.global_position_int_encode(
                    self._time_boot_ms(), round(lat * 1e7), round(lon * 1e7),
                    int(alt * 1000), int(pm.u * 1000), int(pm.vn * 100), int(pm.ve * 100),
                    int(-pm.vu * 100), int(pm.yaw_deg * 100) % 36000,
                )
            )  # fmt: skip
        elif name == "LOCAL_POSITION_NED":
            self._send(
                c.local_position_ned_encode(
                    self._time_boot_ms(), pm.n, pm.e, -pm.u, pm.vn, pm.ve, -pm.vu
                )
            )
        elif name in ("ATTITUDE", "ATTITUDE_QUATERNION"):
            roll, pitch = (math.radians(a) for a in pm.tilt_deg())
            yaw = math.radians((pm.yaw_deg + 180.0) % 360.0 - 180.0)
            if name == "ATTITUDE":
                self._send(c.attitude_encode(self._time_boot_ms(), roll, pitch, yaw, 0, 0, 0))
            else:
                q = _euler_to_quat(roll, pitch, yaw)
                self._send(
                    c.attitude_quaternion_encode(self._time_boot_ms(), *q, 0, 0, 0, [0, 0, 0, 0])
                )
        elif name == "HOME_POSITION":
            self._send(self._home_position())

    def _home_position(self) -> Any:
        cfg = self.config
        return self._codec.home_position_encode(
            round(cfg.home_lat_deg * 1e7), round(cfg.home_lon_deg * 1e7),
            int(cfg.home_alt_amsl_m * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int(self.nav.t * 1e6),
        )  # fmt: skip

    def _autopilot_version(self) -> Any:
        return self._codec.autopilot_version_encode(
            CAPABILITIES, (1 << 24) | (16 << 16) | (0 << 8) | 0, 0, 0, 0,
            [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0011, 0x00C0FFEE, [0] * 18,
        )  # fmt: skip

    # ---------------------------------------------------------------------------------
    # receiving

    def _receive(self, data: bytes, now: float) -> None:
        try:
            msgs = self._codec.parse_buffer(data) or []
        except mavlink.MAVError:  # pragma: no cover - garbage on the port
            return
        for msg in msgs:
            kind = msg.get_type()
            self.received[kind] = self.received.get(kind, 0) + 1
            if kind.startswith("MISSION_"):
                self.missions.handle(msg, now)
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                self._command(msg)
            elif kind == "TIMESYNC" and msg.tc1 == 0:
                self._send(self._codec.timesync_encode(int(time.monotonic() * 1e9), msg.ts1))
            elif kind == "PING" and msg.target_system == 0:
                self._send(
                    self._codec.ping_encode(
                        msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                    )
                )

    def _command(self, msg: Any) -> None:
        cfg = self.config
        if msg.target_system not in (0, cfg.system_id) or msg.target_component not in (
            0,
            cfg.component_id,
        ):
            return
        if msg.get_type() == "COMMAND_INT":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
            is_int = True
        else:
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            is_int = False
        result = self._execute(msg.command, p, is_int=is_int)
        self._send(
            self._codec.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _execute(self, cmd: int, p: list[float], *, is_int: bool) -> int:
        nav = self.nav
        m = mavlink
        if cmd == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                return nav.arm()
            return nav.disarm(force=abs(p[1] - _FORCE_MAGIC) < 0.5)
        if cmd == m.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return m.MAV_RESULT_UNSUPPORTED
            mode = Px4Mode.from_numbers(int(p[1]), int(p[2]))
            if mode is None:
                return m.MAV_RESULT_UNSUPPORTED
            return nav.set_mode(mode)
        if cmd == m.MAV_CMD_NAV_TAKEOFF:
            return nav.takeoff(p[6] if math.isfinite(p[6]) else None)
        if cmd == m.MAV_CMD_MISSION_START:
            return nav.mission_start(p[0])
        if cmd == m.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return nav.set_mode(Px4Mode.AUTO_RTL)
        if cmd == m.MAV_CMD_NAV_LAND:
            return nav.set_mode(Px4Mode.AUTO_LAND)
        if cmd == m.MAV_CMD_DO_CHANGE_SPEED:
            return nav.set_speed(p[1])
        if cmd == m.MAV_CMD_DO_REPOSITION:
            lat = p[4] * 1e-7 if is_int else p[4]
            lon = p[5] * 1e-7 if is_int else p[5]
            if not (math.isfinite(lat) and math.isfinite(lon)):
                return m.MAV_RESULT_DENIED
            e, n = self.frame.to_en(lat, lon)
            u = p[6] - self.config.home_alt_amsl_m if math.isfinite(p[6]) else None
            return nav.reposition(e, n, u)
        if cmd == m.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]))
        if cmd == m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send(self._autopilot_version())
            return m.MAV_RESULT_ACCEPTED
        if cmd == m.MAV_CMD_GET_HOME_POSITION:
            return self._request_message(m.MAVLINK_MSG_ID_HOME_POSITION)
        if cmd == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _NAME_BY_ID.get(int(p[0]))
            if name is None:
                return m.MAV_RESULT_UNSUPPORTED
            interval_us = p[1]
            if interval_us < 0:
                self._rates[name] = 0.0
            elif interval_us == 0:
                self._rates[name] = DEFAULT_RATES_HZ[name]
            else:
                self._rates[name] = min(_MAX_RATE_HZ, 1e6 / interval_us)
            self._next_due.pop(name, None)
            return m.MAV_RESULT_ACCEPTED
        # DO_SET_MISSION_CURRENT (use MISSION_SET_CURRENT), CONDITION_YAW and anything
        # else: not supported, as on PX4 1.16.
        return m.MAV_RESULT_UNSUPPORTED

    def _request_message(self, msg_id: int) -> int:
        m = mavlink
        if msg_id == m.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send(self._autopilot_version())
            return m.MAV_RESULT_ACCEPTED
        if msg_id == m.MAVLINK_MSG_ID_HOME_POSITION:
            if not self.nav.home_valid:
                return m.MAV_RESULT_TEMPORARILY_REJECTED
            self._send(self._home_position())
            return m.MAV_RESULT_ACCEPTED
        name = _NAME_BY_ID.get(msg_id)
        if name is None:
            return m.MAV_RESULT_UNSUPPORTED
        self._send_stream(name)
        return m.MAV_RESULT_ACCEPTED
