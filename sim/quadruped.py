"""A simulated quadruped: the ``sim`` backend of the ground agent.

:class:`QuadrupedKinematics` is the pure model (no clock, no I/O): it walks a route in
the site's ENU frame at a constant speed with its heading along the leg, turns in
place at a yaw rate to a viewpoint's heading, holds there, and moves on; an operator
hold freezes it where it stands. :meth:`QuadrupedKinematics.advance` is exact for any
step length — a step that spans several waypoints visits each in order — so a large
time-scale factor changes nothing but the wall-clock time.

:class:`SimQuadruped` wraps it as a :class:`fleet.ground_agent.GroundBackend`: simulated
time runs ``time_scale`` times faster than the injected clock, the route arrives as
WGS84 and is converted with the mission's :class:`~fleet.geo.LocalFrame`, and camera
frames come from an injected :class:`CameraSource` (the simulated world's ground
camera). Without one, a frame request is refused with :class:`NoCameraError` — never a
made-up image.

:class:`SimAgent` (:func:`start_sim_agent`) serves it over real HTTP on loopback from
a background thread, for the mission controller and the tests.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from coglance.errors import SimulationError
from coglance.fleet.geo import LocalFrame, bearing_deg
from coglance.fleet.ground import GroundRoute
from coglance.fleet.ground_agent import (
    BackendStatus,
    CameraFrame,
    CameraIntrinsics,
    NoCameraError,
    create_app,
)
from coglance.fleet.ground_api import RobotState
from coglance.fleet.ground_server import AgentServer, new_token

__all__ = [
    "CameraSource",
    "GroundPose",
    "QuadrupedKinematics",
    "QuadrupedParams",
    "SimAgent",
    "SimQuadruped",
    "SimTarget",
    "start_sim_agent",
]

log = logging.getLogger("coglance.sim.quadruped")


@dataclass(frozen=True, kw_only=True)
class QuadrupedParams:
    """How the simulated robot moves (Spot-like defaults).

    Parameters
    ----------
    speed_m_s
        Walking speed, m/s (Spot walks about 1.0–1.6 m/s).
    yaw_rate_deg_s
        Turn-in-place rate at viewpoints, degrees per second.
    camera_height_m, camera_pitch_deg
        The body camera: height above ground (paper: about 0.5 m) and pitch
        (negative = down; 0 = horizontal).
    walk_runtime_h, stand_runtime_h
        Hours a full battery lasts walking, and standing (turning, holding, idle).
    """

    speed_m_s: float = 1.2
    yaw_rate_deg_s: float = 60.0
    camera_height_m: float = 0.5
    camera_pitch_deg: float = 0.0
    walk_runtime_h: float = 1.5
    stand_runtime_h: float = 3.0

    def __post_init__(self) -> None:
        if not 0.0 < self.speed_m_s <= 5.0:
            raise SimulationError(f"speed_m_s must be in (0, 5], got {self.speed_m_s}")
        if not self.yaw_rate_deg_s > 0.0:
            raise SimulationError(f"yaw_rate_deg_s must be > 0, got {self.yaw_rate_deg_s}")
        if not self.camera_height_m >= 0.0:
            raise SimulationError(f"camera_height_m must be >= 0, got {self.camera_height_m}")
        if not -90.0 <= self.camera_pitch_deg <= 90.0:
            raise SimulationError(
                f"camera_pitch_deg must be in [-90, 90], got {self.camera_pitch_deg}"
            )
        if not (self.walk_runtime_h > 0.0 and self.stand_runtime_h > 0.0):
            raise SimulationError("walk_runtime_h and stand_runtime_h must be > 0")


@dataclass(frozen=True, kw_only=True)
class SimTarget:
    """A waypoint in the site's ENU frame (``heading_deg`` ``None`` = walk through)."""

    e_m: float
    n_m: float
    heading_deg: float | None = None
    hold_s: float = 0.0


@dataclass(frozen=True, kw_only=True)
class GroundPose:
    """Where the robot's camera is: what a :class:`CameraSource` renders from.

    ``e_m``/``n_m`` in the site's ENU frame (metres), ``heading_deg`` clockwise from
    north, camera ``camera_height_m`` above the ground and pitched ``camera_pitch_deg``
    (negative = down), at simulated time ``time_s``.
    """

    e_m: float
    n_m: float
    heading_deg: float
    camera_height_m: float
    camera_pitch_deg: float
    time_s: float


class CameraSource(Protocol):
    """Renders the robot's camera: pose in, RGB ``uint8`` array ``(H, W, 3)`` out."""

    def __call__(self, pose: GroundPose) -> np.ndarray: ...


def _turn_deg(from_deg: float, to_deg: float) -> float:
    """Signed shortest turn from one heading to another, degrees in ``(-180, 180]``."""
    d = (to_deg - from_deg) % 360.0
    return d - 360.0 if d > 180.0 else d


class QuadrupedKinematics:
    """The pure walking model (see the module docstring).

    Parameters
    ----------
    params
        Speeds, camera, battery.
    e_m, n_m, heading_deg
        Start pose in ENU metres and compass degrees.
    battery_pct
        Start charge, percent.
    """

    def __init__(
        self,
        params: QuadrupedParams,
        *,
        e_m: float = 0.0,
        n_m: float = 0.0,
        heading_deg: float = 0.0,
        battery_pct: float = 100.0,
    ) -> None:
        self.params = params
        self.e_m = float(e_m)
        self.n_m = float(n_m)
        self.heading_deg = float(heading_deg) % 360.0
        self.battery_pct = float(battery_pct)
        self.time_s = 0.0
        self.last_error: str | None = None
        self.targets: tuple[SimTarget, ...] = ()
        self.index: int | None = None
        self.held = False
        self._phase = RobotState.WALKING
        self._dwell_left_s = 0.0
        self._fault = False

    # -- commands ---------------------------------------------------------------------
    def follow(self, targets: Sequence[SimTarget], start_index: int = 0) -> None:
        """Replace the route; the next goal is ``targets[start_index]`` (no stop)."""
        targets = tuple(targets)
        if not targets:
            raise SimulationError("a route needs at least one waypoint")
        if not 0 <= start_index <= len(targets):
            raise SimulationError(f"start_index must be in [0, {len(targets)}], got {start_index}")
        self.targets = targets
        self.index = start_index
        self._phase = RobotState.WALKING
        self._dwell_left_s = 0.0

    def hold(self) -> None:
        self.held = True

    def resume(self) -> None:
        self.held = False

    # -- state ------------------------------------------------------------------------
    @property
    def state(self) -> RobotState:
        if self._fault:
            return RobotState.FAULT
        if self.held:
            return RobotState.HELD
        if self.index is None:
            return RobotState.IDLE
        if self.index >= len(self.targets):
            return RobotState.COMPLETED
        return self._phase

    @property
    def speed_m_s(self) -> float:
        return self.params.speed_m_s if self.state is RobotState.WALKING else 0.0

    # -- time -------------------------------------------------------------------------
    def advance(self, dt_s: float) -> list[int]:
        """Move ``dt_s`` simulated seconds on.

        Returns
        -------
        list of int
            Indices of the waypoints completed during the step, in order.
        """
        if not dt_s >= 0.0 or not math.isfinite(dt_s):
            raise SimulationError(f"dt_s must be a finite number >= 0, got {dt_s}")
        done: list[int] = []
        left = dt_s
        # Every pass either uses up time or completes a phase of a waypoint, so the
        # number of passes is bounded by 3 per waypoint plus the passes that use time.
        for _ in range(4 * len(self.targets) + 8):
            if left <= 0.0:
                break
            state = self.state
            if state not in (RobotState.WALKING, RobotState.TURNING, RobotState.DWELLING):
                self._spend(left, walking=False)
                left = 0.0
                break
            assert self.index is not None
            target = self.targets[self.index]
            # Never run past the moment the battery empties: the robot sits down there.
            avail = min(left, self._battery_time_s(walking=state is RobotState.WALKING))
            if state is RobotState.WALKING:
                rest = self._walk(target, avail, done)
            elif state is RobotState.TURNING:
                rest = self._turn(target, avail, done)
            else:
                used = min(avail, self._dwell_left_s)
                self._spend(used, walking=False)
                self._dwell_left_s -= used
                rest = avail - used
                if self._dwell_left_s <= 0.0:
                    self._complete(done)
            left -= avail - rest
            if self._fault:
                self._spend(left, walking=False)
                left = 0.0
        return done

    def _walk(self, target: SimTarget, left: float, done: list[int]) -> float:
        de, dn = target.e_m - self.e_m, target.n_m - self.n_m
        dist = math.hypot(de, dn)
        if dist > 0.0:
            self.heading_deg = bearing_deg((self.e_m, self.n_m), (target.e_m, target.n_m))
            need = dist / self.params.speed_m_s
            if left < need:
                f = left / need
                self.e_m += de * f
                self.n_m += dn * f
                self._spend(left, walking=True)
                return 0.0
            self.e_m, self.n_m = target.e_m, target.n_m
            self._spend(need, walking=True)
            left -= need
        if target.heading_deg is not None:
            self._phase = RobotState.TURNING
        else:
            self._arrived(target, done)
        return left

    def _turn(self, target: SimTarget, left: float, done: list[int]) -> float:
        assert target.heading_deg is not None
        turn = _turn_deg(self.heading_deg, target.heading_deg)
        need = abs(turn) / self.params.yaw_rate_deg_s
        if left < need:
            self.heading_deg = (
                self.heading_deg + math.copysign(left, turn) * self.params.yaw_rate_deg_s
            ) % 360.0
            self._spend(left, walking=False)
            return 0.0
        self.heading_deg = target.heading_deg % 360.0
        self._spend(need, walking=False)
        self._arrived(target, done)
        return left - need

    def _arrived(self, target: SimTarget, done: list[int]) -> None:
        """In place (and turned): hold if the waypoint asks for it, else complete it."""
        if target.hold_s > 0.0:
            self._dwell_left_s = target.hold_s
            self._phase = RobotState.DWELLING
        else:
            self._complete(done)

    def _complete(self, done: list[int]) -> None:
        assert self.index is not None
        done.append(self.index)
        self.index += 1
        self._phase = RobotState.WALKING
        self._dwell_left_s = 0.0

    def _battery_time_s(self, *, walking: bool) -> float:
        runtime_h = self.params.walk_runtime_h if walking else self.params.stand_runtime_h
        return self.battery_pct / 100.0 * runtime_h * 3600.0

    def _spend(self, dt_s: float, *, walking: bool) -> None:
        self.time_s += dt_s
        runtime_h = self.params.walk_runtime_h if walking else self.params.stand_runtime_h
        self.battery_pct = max(0.0, self.battery_pct - 100.0 * dt_s / (runtime_h * 3600.0))
        if self.battery_pct <= 1e-9 and not self._fault:
            self.battery_pct = 0.0
            self._fault = True
            self.last_error = f"battery depleted at t={self.time_s:.0f} s; the robot sat down"


class SimQuadruped:
    """The simulated quadruped as a ground-agent backend.

    Parameters
    ----------
    frame
        The mission's local frame (WGS84 ↔ ENU), also the camera source's frame.
    start_en, start_heading_deg
        Start pose, ENU metres and compass degrees.
    params
        :class:`QuadrupedParams`.
    time_scale
        Simulated seconds per second of ``clock`` (tests use 20–100).
    camera
        Renders frames; ``None`` = no camera (frame requests are refused).
    intrinsics
        The camera's intrinsics, reported with each frame when given.
    clock
        Monotonic seconds (injected for tests).
    tick_s
        How often the background task advances the model (wall seconds); every request
        also advances it to "now", so status is exact between ticks.
    battery_pct
        Start charge.
    """

    name = "sim"

    def __init__(
        self,
        *,
        frame: LocalFrame,
        start_en: tuple[float, float] = (0.0, 0.0),
        start_heading_deg: float = 0.0,
        params: QuadrupedParams | None = None,
        time_scale: float = 1.0,
        camera: CameraSource | None = None,
        intrinsics: CameraIntrinsics | None = None,
        clock: Callable[[], float] = time.monotonic,
        tick_s: float = 0.05,
        battery_pct: float = 100.0,
    ) -> None:
        if not (math.isfinite(time_scale) and time_scale > 0.0):
            raise SimulationError(f"time_scale must be > 0, got {time_scale}")
        if not tick_s > 0.0:
            raise SimulationError(f"tick_s must be > 0, got {tick_s}")
        self.frame = frame
        self.params = params or QuadrupedParams()
        self.time_scale = float(time_scale)
        self.camera = camera
        self.intrinsics = intrinsics
        self._clock = clock
        self._tick_s = tick_s
        self._lock = threading.Lock()
        self.kinematics = QuadrupedKinematics(
            self.params,
            e_m=start_en[0],
            n_m=start_en[1],
            heading_deg=start_heading_deg,
            battery_pct=battery_pct,
        )
        self._last = clock()
        self._task: asyncio.Task[None] | None = None
        #: ``(simulated time, waypoint index)`` of every waypoint completed, per route
        #: revision installed (``(route_id, revision)`` → list).
        self.completed: dict[tuple[str, int], list[tuple[float, int]]] = {}
        self._route_key: tuple[str, int] | None = None

    # -- lifecycle --------------------------------------------------------------------
    async def start(self) -> None:
        self.sync()
        self._task = asyncio.create_task(self._ticker())

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None

    async def _ticker(self) -> None:
        while True:
            await asyncio.sleep(self._tick_s)
            self.sync()

    def sync(self) -> None:
        """Advance the model to the clock's now."""
        with self._lock:
            now = self._clock()
            dt = max(0.0, now - self._last) * self.time_scale
            self._last = now
            done = self.kinematics.advance(dt)
            if done and self._route_key is not None:
                log_list = self.completed.setdefault(self._route_key, [])
                t = self.kinematics.time_s
                log_list.extend((t, i) for i in done)
                for i in done:
                    log.info("route %s rev %d: waypoint %d reached", *self._route_key, i)

    # -- GroundBackend ------------------------------------------------------------------
    async def follow(self, route: GroundRoute, *, start_index: int) -> None:
        lat = [w.lat_deg for w in route.waypoints]
        lon = [w.lon_deg for w in route.waypoints]
        e, n, _ = self.frame.to_enu(lat, lon)
        targets = [
            SimTarget(e_m=float(ei), n_m=float(ni), heading_deg=w.heading_deg, hold_s=w.hold_s)
            for ei, ni, w in zip(np.atleast_1d(e), np.atleast_1d(n), route.waypoints, strict=True)
        ]
        self.sync()
        with self._lock:
            self.kinematics.follow(targets, start_index)
            self._route_key = (route.route_id, route.revision)
            self.completed.setdefault(self._route_key, [])

    async def hold(self) -> None:
        self.sync()
        with self._lock:
            self.kinematics.hold()

    async def resume(self) -> None:
        self.sync()
        with self._lock:
            self.kinematics.resume()

    def status(self) -> BackendStatus:
        self.sync()
        with self._lock:
            k = self.kinematics
            lat, lon, _ = self.frame.to_wgs84(k.e_m, k.n_m, 0.0)
            return BackendStatus(
                state=k.state,
                lat_deg=float(lat),
                lon_deg=float(lon),
                heading_deg=k.heading_deg,
                speed_m_s=k.speed_m_s,
                waypoint_index=k.index,
                battery_pct=round(k.battery_pct, 3),
                last_error=k.last_error,
                time_s=k.time_s,
            )

    def pose(self) -> GroundPose:
        """The camera pose now."""
        self.sync()
        with self._lock:
            k = self.kinematics
            return GroundPose(
                e_m=k.e_m,
                n_m=k.n_m,
                heading_deg=k.heading_deg,
                camera_height_m=self.params.camera_height_m,
                camera_pitch_deg=self.params.camera_pitch_deg,
                time_s=k.time_s,
            )

    async def latest_frame(self) -> CameraFrame:
        if self.camera is None:
            raise NoCameraError(
                "no camera is attached to the simulated quadruped: the sim backend was "
                "started without a camera source (the simulated world supplies one)"
            )
        pose = self.pose()
        image = await asyncio.to_thread(self.camera, pose)
        lat, lon, _ = self.frame.to_wgs84(pose.e_m, pose.n_m, 0.0)
        return CameraFrame(
            image=image,
            lat_deg=float(lat),
            lon_deg=float(lon),
            heading_deg=pose.heading_deg,
            camera_height_m=pose.camera_height_m,
            camera_pitch_deg=pose.camera_pitch_deg,
            time_s=pose.time_s,
            intrinsics=self.intrinsics,
        )


class SimAgent:
    """A ground agent with the simulated backend, served on loopback in this process.

    Parameters
    ----------
    frame
        The mission's local frame.
    token
        Shared token; a fresh random one by default (``None`` is not allowed here).
    robot_id
        The robot's id; routes for another id are refused.
    host, port
        Loopback address; port 0 picks a free port (kept across restarts).
    **sim
        The rest of :class:`SimQuadruped`'s parameters (``start_en``,
        ``start_heading_deg``, ``params``, ``time_scale``, ``camera``, ``intrinsics``).

    Use :meth:`start`, then :attr:`base_url` and :attr:`token` for a
    :class:`~fleet.ground_link.GroundLink`; :meth:`stop` shuts down cleanly,
    :meth:`kill` drops the agent like a crash, :meth:`restart` brings up a fresh agent
    (new boot id, no route) on the same port with the robot's body where it was.
    """

    def __init__(
        self,
        *,
        frame: LocalFrame,
        token: str | None = None,
        robot_id: str | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        **sim: Any,
    ) -> None:
        self.frame = frame
        self.token = token or new_token()
        self.robot_id = robot_id
        self._sim = {"frame": frame, **sim}
        self.backend: SimQuadruped | None = None
        self.server = AgentServer(self._make_app, host=host, port=port, token=self.token)

    def _make_app(self) -> Any:
        self.backend = SimQuadruped(**self._sim)
        return create_app(self.backend, token=self.token, robot_id=self.robot_id)

    @property
    def base_url(self) -> str:
        return self.server.base_url

    def start(self, *, timeout_s: float = 10.0) -> SimAgent:
        self.server.start(timeout_s=timeout_s)
        return self

    def stop(self) -> None:
        """Shut down cleanly (a later :meth:`restart` starts where the body stands)."""
        self._remember_body()
        self.server.stop()

    def kill(self) -> None:
        """Drop the agent without a graceful shutdown; the body stays where it is."""
        self._remember_body()
        self.server.kill()

    def restart(self, *, timeout_s: float = 10.0) -> None:
        """A fresh agent process, in effect: same port and body pose, no route."""
        if self.server.running:
            self.kill()
        self.server.restart(timeout_s=timeout_s)

    def _remember_body(self) -> None:
        if self.backend is not None:
            self.backend.sync()
            k = self.backend.kinematics
            self._sim.update(
                start_en=(k.e_m, k.n_m), start_heading_deg=k.heading_deg, battery_pct=k.battery_pct
            )

    def __enter__(self) -> SimAgent:
        if not self.server.running:
            self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()


def start_sim_agent(**kwargs: Any) -> SimAgent:
    """Build a :class:`SimAgent` with ``kwargs`` and start it (returns once it answers)."""
    return SimAgent(**kwargs).start()
