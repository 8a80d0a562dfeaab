"""The drone link: a PX4 autopilot over MAVLink, through MAVSDK 4.x.

:class:`DroneLink` is the small interface the mission controller uses;
:class:`MavsdkDroneLink` implements it on MAVSDK (the ``mavsdk`` 4.x ctypes binding:
``mavsdk.asyncio``, plugins built from the system, no ``mavsdk_server``). The same code
drives a real PX4, PX4 SITL and :mod:`sim.px4`, selected by the connection URL
(``udpin://0.0.0.0:14540``, ``udp://:14540``, ``serial:///dev/ttyUSB0:57600`` …).

What it does beyond forwarding calls, because PX4 needs it:

* **Upload and verify.** A mission is uploaded with ``mission_raw``; a transient
  failure (timeout, protocol error, a busy vehicle) cancels the vehicle's transfer and
  retries; a refusal (``MAV_MISSION_UNSUPPORTED``, ``…_UNSUPPORTED_FRAME``,
  ``…_NO_SPACE`` …) raises :class:`~coglance.errors.UploadRejected` naming the item the
  vehicle refused (the last one it asked for) and the MAVLink result. The list is then
  downloaded and compared (:func:`fleet.mavlink_mission.compare_items`).
* **Accepted is not valid.** PX4 checks a mission *after* acknowledging it and reports
  a failure only as a STATUSTEXT ("Geofence violation for waypoint 3") and an empty
  mission state. After every upload the link waits until ``MISSION_CURRENT`` shows
  the new mission (its ``mission_id`` = the ack's checksum) as valid, in a report sent
  at least :attr:`LinkOptions.settle_s` after the ack, and raises ``UploadRejected``
  naming the item if the vehicle says otherwise. Only then may a start be sent (PX4
  denies a start right after the ack).
* **In-flight replacement** (:meth:`MavsdkDroneLink.replace_in_flight`): PX4 makes the
  item flagged ``current`` in the upload current the moment the upload is accepted
  (with none flagged it would keep its old index, on a leg nobody planned; an upload
  identical to the flying mission changes nothing). The link flags the item to
  continue at; if the vehicle flew on through the old mission while the upload ran,
  it moves the index past the new mission's copies of what was flown with
  ``MISSION_SET_CURRENT`` (``MAV_CMD_DO_SET_MISSION_CURRENT`` is unsupported on PX4
  1.16). Confirmation is what PX4 reports: the first *position* item at or after the
  index (DO items run at once and are never reported current).
* **Progress per mission.** ``MissionProgress.reached_seq`` comes from
  ``MISSION_CURRENT`` moving on within one mission (its ``mission_id``), not from
  ``MISSION_ITEM_REACHED``, which names no mission and which PX4 keeps repeating for
  the old mission after a replacement.
* Every command sent is logged at INFO on ``fleet.drone``; MAVSDK's own log goes to the
  ``mavsdk`` logger.

Telemetry streams are async iterators of frozen dataclasses (:class:`PositionSample`,
:class:`CameraPose`, :class:`MissionProgress` …), defined with the interface in
:mod:`fleet.drone_types` and re-exported here. Errors are the project's own:
:class:`~coglance.errors.LinkError` (:class:`CommandRejected`),
:class:`~coglance.errors.UploadRejected`, :class:`~coglance.errors.LinkTimeout`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import re
import threading
import time
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from coglance.errors import LinkError, LinkTimeout, UploadRejected
from coglance.fleet.drone_types import (
    AttitudeSample,
    BatterySample,
    CameraPose,
    CommandRejected,
    DroneLink,
    FlightMode,
    LandedState,
    LinkOptions,
    MissionProgress,
    MissionStatus,
    PositionSample,
    ReplaceReport,
    StatusText,
    UploadReport,
)
from coglance.fleet.geo import Geofence, LocalFrame
from coglance.fleet.mavlink_mission import (
    AerialMission,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionType,
    compare_items,
    fence_items,
    renumbered,
    viewpoint_key,
)
from coglance.fleet.mission_transfer import Downloader, Outgoing, TransferOutcome, Uploader

__all__ = [
    "AttitudeSample",
    "BatterySample",
    "CameraPose",
    "CommandRejected",
    "DroneLink",
    "FlightMode",
    "LandedState",
    "LinkOptions",
    "MavsdkDroneLink",
    "MissionProgress",
    "MissionStatus",
    "PositionSample",
    "ReplaceReport",
    "StatusText",
    "UploadReport",
]

log = logging.getLogger(__name__)
mavsdk_log = logging.getLogger("mavsdk")


# ---------------------------------------------------------------------------------
# helpers

# MAV_MISSION_RESULT names (what the vehicle's MISSION_ACK said).
_ACK_NAMES = {
    0: "MAV_MISSION_ACCEPTED",
    1: "MAV_MISSION_ERROR",
    2: "MAV_MISSION_UNSUPPORTED_FRAME",
    3: "MAV_MISSION_UNSUPPORTED",
    4: "MAV_MISSION_NO_SPACE",
    5: "MAV_MISSION_INVALID",
    6: "MAV_MISSION_INVALID_PARAM1",
    7: "MAV_MISSION_INVALID_PARAM2",
    8: "MAV_MISSION_INVALID_PARAM3",
    9: "MAV_MISSION_INVALID_PARAM4",
    10: "MAV_MISSION_INVALID_PARAM5_X",
    11: "MAV_MISSION_INVALID_PARAM6_Y",
    12: "MAV_MISSION_INVALID_PARAM7",
    13: "MAV_MISSION_INVALID_SEQUENCE",
    14: "MAV_MISSION_DENIED",
    15: "MAV_MISSION_OPERATION_CANCELLED",
}
_DEFINITIVE_ACKS = {2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14}
_MAV_RESULT = {
    0: "MAV_RESULT_ACCEPTED",
    1: "MAV_RESULT_TEMPORARILY_REJECTED",
    2: "MAV_RESULT_DENIED",
    3: "MAV_RESULT_UNSUPPORTED",
    4: "MAV_RESULT_FAILED",
    5: "MAV_RESULT_IN_PROGRESS",
    6: "MAV_RESULT_CANCELLED",
}
_SEVERITY = ["emergency", "alert", "critical", "error", "warning", "notice", "info", "debug"]
# PX4's words for a mission that failed its feasibility check.
_REJECTION = re.compile(
    r"Geofence violation for waypoint|Mission rejected|Geofence requires|No valid mission"
)
_ITEM_NUMBER = re.compile(r"(?:waypoint|item)\s+(\d+)")
_MISSION_MSGS = ("MISSION_CURRENT", "MISSION_ITEM_REACHED", "STATUSTEXT")
_REQUEST_MSGS = ("MISSION_REQUEST_INT", "MISSION_REQUEST")
_TRANSFER_MSGS = ("MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT", *_REQUEST_MSGS)


def _finite(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


@dataclass
class _MissionCurrent:
    seq: int
    total: int
    state: int
    mission_id: int
    time_s: float


@dataclass
class _Track:
    """One mission's progress as ``MISSION_CURRENT`` shows it."""

    current: int
    done: int = -1  # the last index passed (-1: none)
    jump: bool = False  # the next change of index is one we commanded


@dataclass
class _Watch:
    """State the MAVLink watchers keep (updated on the event loop)."""

    current: _MissionCurrent | None = None
    tracks: dict[int, _Track] = field(default_factory=dict)  # mission_id -> progress
    currents: list[tuple[int, int, float]] = field(default_factory=list)  # seq, id, t
    reached: list[tuple[int, float]] = field(default_factory=list)
    acks: list[tuple[int, int, int, float]] = field(default_factory=list)  # type, mtype, id, t
    requests: list[tuple[int, int, float]] = field(default_factory=list)  # seq, mtype, t
    texts: list[StatusText] = field(default_factory=list)
    chunks: dict[int, list[str]] = field(default_factory=dict)


class MavsdkDroneLink:
    """:class:`DroneLink` on MAVSDK 4.x; see the module docstring.

    Parameters
    ----------
    robot_id
        Name used in log lines and error messages.
    frame
        The site frame for ENU positions (``None``: WGS84 only).
    options
        Timeouts, retries, camera pitch.
    """

    def __init__(
        self,
        robot_id: str = "uav",
        *,
        frame: LocalFrame | None = None,
        options: LinkOptions | None = None,
    ) -> None:
        self.robot_id = robot_id
        self.frame = frame
        self.options = options or LinkOptions()
        self._sdk: Any = None
        self._system: Any = None
        self._mission_raw: Any = None
        self._action: Any = None
        self._telemetry: Any = None
        self._direct: Any = None
        self._tasks: list[asyncio.Task[None]] = []
        self._watch = _Watch()
        self._mission: AerialMission | None = None
        self._progress_queues: list[asyncio.Queue[MissionProgress]] = []
        self._text_queues: list[asyncio.Queue[StatusText]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._active: Uploader | Downloader | None = None
        self._transfer_lock = threading.Lock()
        self._transfer_subs: list[Any] = []
        self._sysid = 1
        self._fence: Geofence | None = None  # the fence on the vehicle, once verified

    # ---------------------------------------------------------------------------------
    # connection

    async def connect(self, url: str, *, timeout_s: float = 10.0) -> None:
        """Open ``url`` and wait for an autopilot (``LinkTimeout`` after ``timeout_s``)."""
        import mavsdk
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mission_raw import MissionRaw

        if self._sdk is not None:
            raise LinkError(f"{self.robot_id}: already connected; close() first")
        _forward_mavsdk_log(mavsdk)
        self._loop = asyncio.get_running_loop()
        log.info("%s: connecting to %s", self.robot_id, url)
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            await sdk.add_any_connection(url)
        except MavsdkConnectionError as exc:
            sdk.destroy()
            raise LinkError(
                f"{self.robot_id}: cannot open link {url!r} ({exc}); use udp://, udpin://, "
                "udpout://, tcp:// or serial:// with a free port / existing device"
            ) from exc
        system = await sdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            sdk.destroy()
            raise LinkTimeout(
                f"{self.robot_id}: no autopilot heartbeat on {url!r} within {timeout_s:g} s"
            )
        self._sdk, self._system = sdk, system
        self._sysid = int(await system.get_system_id())  # PX4 SITL instance N is N + 1
        self._mission_raw = MissionRaw(system._system)
        self._action = Action(system._system)
        self._telemetry = TelemetryAsync(system)
        self._direct = MavlinkDirectAsync(system)
        for name in _MISSION_MSGS:
            self._tasks.append(asyncio.create_task(self._watch_messages(name)))
        for name in _TRANSFER_MSGS:
            handle = self._direct._plugin.subscribe_message(name, self._on_transfer_message)
            self._transfer_subs.append(handle)
        log.info("%s: autopilot found on %s", self.robot_id, url)

    async def close(self) -> None:
        """Stop the watchers and release MAVSDK (idempotent)."""
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()
        if self._direct is not None:
            for handle in self._transfer_subs:
                self._direct._plugin.unsubscribe_message(handle)
        self._transfer_subs.clear()
        if self._sdk is not None:
            log.info("%s: closing link", self.robot_id)
            self._sdk.destroy()
        self._sdk = self._system = None
        self._mission_raw = self._action = self._telemetry = self._direct = None

    async def __aenter__(self) -> MavsdkDroneLink:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _need(self) -> None:
        if self._sdk is None:
            raise LinkError(f"{self.robot_id}: not connected; call connect() first")

    async def wait_healthy(self, *, timeout_s: float = 30.0) -> None:
        """Wait for a global position, a home position and an armable vehicle."""
        self._need()
        log.info("%s: waiting for a healthy autopilot (GPS, home, pre-arm checks)", self.robot_id)

        async def healthy() -> None:
            async for h in self._telemetry.subscribe_health():
                if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
                    return

        try:
            await asyncio.wait_for(healthy(), timeout_s)
        except TimeoutError as exc:
            raise LinkTimeout(
                f"{self.robot_id}: autopilot not healthy (global position, home, pre-arm) "
                f"within {timeout_s:g} s"
            ) from exc

    # ---------------------------------------------------------------------------------
    # MAVLink watchers (mavlink_direct sees every message MAVSDK receives)

    async def _watch_messages(self, name: str) -> None:
        async for msg in self._direct.subscribe_message(name):
            try:
                fields = json.loads(msg.fields_json)
            except ValueError:  # pragma: no cover - libmav writes valid JSON for these
                continue
            self._on_message(name, fields, time.monotonic())

    def _on_message(self, name: str, f: dict[str, Any], now: float) -> None:
        w = self._watch
        if name == "MISSION_CURRENT":
            w.current = c = _MissionCurrent(
                seq=int(f.get("seq", 0)),
                total=int(f.get("total", 65535)),
                state=int(f.get("mission_state", 0)),
                mission_id=int(f.get("mission_id", 0)),
                time_s=now,
            )
            _advance(w.tracks, c)
            w.currents.append((w.current.seq, w.current.mission_id, now))
            if len(w.currents) > 2000:
                del w.currents[:1000]
            self._publish_progress()
        elif name == "MISSION_ITEM_REACHED":
            seq = int(f.get("seq", -1))
            if not w.reached or w.reached[-1][0] != seq:
                w.reached.append((seq, now))
                self._publish_progress()
        elif name == "MISSION_ACK":
            w.acks.append(
                (
                    int(f.get("type", 0)),
                    int(f.get("mission_type", 0)),
                    int(f.get("opaque_id", 0)),
                    now,
                )
            )
        elif name in _REQUEST_MSGS:
            w.requests.append((int(f.get("seq", 0)), int(f.get("mission_type", 0)), now))
            if len(w.requests) > 20000:
                del w.requests[:10000]
        elif name == "STATUSTEXT":
            text = f.get("text", "")
            text = text if isinstance(text, str) else str(text)
            chunk_id = int(f.get("id", 0))
            if chunk_id:  # MAVLink 2 long text: 50-byte chunks sharing an id
                parts = w.chunks.setdefault(chunk_id, [])
                parts.append(text)
                if len(text.encode()) >= 50:
                    return
                text = "".join(w.chunks.pop(chunk_id))
            sev = int(f.get("severity", 6))
            st = StatusText(
                severity=_SEVERITY[sev] if 0 <= sev < len(_SEVERITY) else str(sev),
                text=text.rstrip(),  # PX4 ends texts it also sends as events with a tab
                time_s=now,
            )
            w.texts.append(st)
            log.info("%s: vehicle says: %s", self.robot_id, st.text)
            for q in self._text_queues:
                q.put_nowait(st)

    def _on_transfer_message(self, msg: Any, _user_data: Any = None) -> None:
        """Mission-protocol messages, on MAVSDK's thread: a running transfer answers at
        once (no hop through the event loop), then the loop records them."""
        try:
            name = msg.message_name
            fields = json.loads(msg.fields_json)
        except (AttributeError, ValueError):  # pragma: no cover - malformed
            return
        now = time.monotonic()
        with self._transfer_lock:
            active = self._active
            if active is not None:
                for out in active.on_message(name, fields, now):
                    self._send_direct(out)
        loop = self._loop
        if loop is not None and name in ("MISSION_ACK", *_REQUEST_MSGS):
            with contextlib.suppress(RuntimeError):  # loop closed
                loop.call_soon_threadsafe(self._on_message, name, fields, now)

    def _progress(self) -> MissionProgress | None:
        c = self._watch.current
        if c is None:
            return None
        track = self._watch.tracks.get(c.mission_id)
        reached = track.done if track is not None and track.done >= 0 else None
        task = vp = None
        m = self._mission
        if m is not None and 0 <= c.seq < len(m):
            task, vp = m.served_by(c.seq)
        return MissionProgress(
            current_seq=c.seq,
            total=None if c.total == 65535 else c.total,
            status=MissionStatus(c.state) if 0 <= c.state <= 5 else MissionStatus.UNKNOWN,
            mission_id=c.mission_id,
            reached_seq=reached,
            task_id=task,
            viewpoint_index=vp,
        )

    def _publish_progress(self) -> None:
        p = self._progress()
        if p is None:
            return
        for q in self._progress_queues:
            q.put_nowait(p)

    # ---------------------------------------------------------------------------------
    # calling MAVSDK's callback API from asyncio

    async def _call(
        self, fn: Callable[..., Any], *args: Any, timeout_s: float, what: str
    ) -> tuple[Any, ...]:
        """Run a MAVSDK ``*_async(…, callback)`` call; returns the callback's values."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[tuple[Any, ...]] = loop.create_future()

        def settle(vals: tuple[Any, ...]) -> None:
            if not fut.done():
                fut.set_result(vals)

        def callback(*res: Any) -> None:
            with contextlib.suppress(RuntimeError):  # loop closed: nobody is waiting
                loop.call_soon_threadsafe(settle, res[:-1])

        fn(*args, callback)
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except TimeoutError as exc:
            raise LinkTimeout(
                f"{self.robot_id}: no answer to {what} within {timeout_s:g} s"
            ) from exc

    async def _action_call(self, name: str, what: str) -> None:
        self._need()
        from mavsdk.plugins.action import ActionResult

        log.info("%s: -> %s", self.robot_id, what)
        (result,) = await self._call(
            getattr(self._action, f"{name}_async"),
            timeout_s=self.options.command_timeout_s,
            what=what,
        )
        if result == ActionResult.TIMEOUT:
            raise LinkTimeout(f"{self.robot_id}: {what}: the vehicle did not acknowledge (TIMEOUT)")
        if result != ActionResult.SUCCESS:
            raise CommandRejected(
                f"{self.robot_id}: {what} refused by the vehicle ({result.name})"
                + self._last_text_hint(),
                command=what,
                result=result.name,
            )

    async def _command_long(self, command: int, params: Sequence[float], what: str) -> None:
        """Send COMMAND_LONG through mavlink_direct and check its COMMAND_ACK."""
        self._need()
        from mavsdk.plugins.mavlink_direct import MavlinkDirectResult, MavlinkMessage

        fields: dict[str, Any] = {
            "target_system": self._sysid,
            "target_component": 1,
            "command": command,
        }
        for i, v in enumerate(list(params) + [0.0] * (7 - len(params)), start=1):
            fields[f"param{i}"] = float(v) if math.isfinite(v) else None  # null = NaN
        msg = MavlinkMessage(
            message_name="COMMAND_LONG",
            target_system_id=self._sysid,
            target_component_id=1,
            fields_json=json.dumps(fields),
        )
        log.info("%s: -> %s", self.robot_id, what)
        result, ack = await self._call(
            self._direct._plugin.send_command_async,
            msg,
            timeout_s=self.options.command_timeout_s,
            what=what,
        )
        if result != MavlinkDirectResult.SUCCESS:
            if result == MavlinkDirectResult.TIMEOUT:
                raise LinkTimeout(f"{self.robot_id}: {what}: no COMMAND_ACK (TIMEOUT)")
            raise LinkError(f"{self.robot_id}: {what}: sending failed ({result.name})")
        code = int(json.loads(ack.fields_json).get("result", 4))
        if code != 0:
            name = _MAV_RESULT.get(code, str(code))
            raise CommandRejected(
                f"{self.robot_id}: {what} refused by the vehicle ({name}){self._last_text_hint()}",
                command=what,
                result=name,
            )

    def _last_text_hint(self) -> str:
        texts = [t for t in self._watch.texts if time.monotonic() - t.time_s < 2.0]
        return f"; vehicle says: {texts[-1].text!r}" if texts else ""

    # ---------------------------------------------------------------------------------
    # commands

    async def arm(self) -> None:
        await self._action_call("arm", "arm (MAV_CMD_COMPONENT_ARM_DISARM 1)")

    async def disarm(self) -> None:
        await self._action_call("disarm", "disarm (MAV_CMD_COMPONENT_ARM_DISARM 0)")

    async def takeoff(self, alt_rel_m: float) -> None:
        """Take off to ``alt_rel_m`` above home (``MAV_CMD_NAV_TAKEOFF``, param7 AMSL)."""
        if not alt_rel_m > 0:
            raise LinkError(f"{self.robot_id}: takeoff altitude must be > 0 m, got {alt_rel_m}")
        home = await self._home()
        amsl = home.absolute_altitude_m + alt_rel_m
        nan = math.nan
        await self._command_long(
            MavCmd.NAV_TAKEOFF,
            [nan, 0.0, 0.0, nan, nan, nan, amsl],
            f"takeoff to {alt_rel_m:.1f} m above home (MAV_CMD_NAV_TAKEOFF, {amsl:.1f} m AMSL)",
        )

    async def _home(self) -> Any:
        self._need()
        cached = self._telemetry._plugin.home()  # MAVSDK's last HOME_POSITION, if any
        if math.isfinite(cached.absolute_altitude_m) and math.isfinite(cached.latitude_deg):
            return cached

        async def first() -> Any:
            async for h in self._telemetry.subscribe_home():
                if math.isfinite(h.absolute_altitude_m):
                    return h
            return None  # pragma: no cover

        try:
            return await asyncio.wait_for(first(), self.options.command_timeout_s)
        except TimeoutError as exc:
            raise LinkTimeout(f"{self.robot_id}: no home position from the vehicle") from exc

    async def start_mission(self, first_index: int = 0) -> None:
        """``MAV_CMD_MISSION_START`` from ``first_index`` (arms and takes off if needed)."""
        n = len(self._mission) if self._mission is not None else None
        if first_index < 0 or (n is not None and first_index >= n):
            raise LinkError(
                f"{self.robot_id}: start index {first_index} outside the mission (0…{n})"
            )
        await self._command_long(
            300,
            [float(first_index), 0.0],
            f"start mission at item {first_index} (MAV_CMD_MISSION_START)",
        )

    async def hold(self) -> None:
        await self._action_call("hold", "hold (DO_SET_MODE AUTO.LOITER)")

    async def resume(self) -> None:
        """Continue the mission from the current item (DO_SET_MODE AUTO.MISSION)."""
        self._need()
        from mavsdk.plugins.mission_raw import MissionRawResult

        what = "resume mission (DO_SET_MODE AUTO.MISSION)"
        log.info("%s: -> %s", self.robot_id, what)
        (result,) = await self._call(
            self._mission_raw.start_mission_async,
            timeout_s=self.options.command_timeout_s,
            what=what,
        )
        if result != MissionRawResult.SUCCESS:
            raise CommandRejected(
                f"{self.robot_id}: {what} refused ({result.name}){self._last_text_hint()}",
                command=what,
                result=result.name,
            )

    async def return_to_launch(self) -> None:
        await self._action_call("return_to_launch", "return to launch (DO_SET_MODE AUTO.RTL)")

    async def land(self) -> None:
        await self._action_call("land", "land here (MAV_CMD_NAV_LAND)")

    async def set_current(self, index: int) -> None:
        """Make ``index`` the current item with ``MISSION_SET_CURRENT`` (the message:
        PX4 1.16 refuses ``MAV_CMD_DO_SET_MISSION_CURRENT``), confirmed on
        ``MISSION_CURRENT``."""
        self._need()
        n = len(self._mission) if self._mission is not None else None
        if index < 0 or (n is not None and index >= n):
            raise LinkError(f"{self.robot_id}: item {index} is outside the mission (0…{n})")
        fields = {"target_system": self._sysid, "target_component": 1, "seq": index}
        log.info("%s: -> set current item %d (MISSION_SET_CURRENT)", self.robot_id, index)
        # PX4 runs DO items at once and reports the position item after them
        want = self._mission.first_flown(index) if self._mission is not None else index
        c = self._watch.current
        track = None if c is None else self._watch.tracks.get(c.mission_id)
        t0 = time.monotonic()
        for _ in range(self.options.upload_attempts):
            sent = time.monotonic()
            if track is not None:
                track.jump = track.current != want
            self._send_direct(Outgoing("MISSION_SET_CURRENT", fields))
            with contextlib.suppress(LinkError):
                await self._wait_current(want, since=sent, timeout_s=0.5)
                return
        await self._wait_current(want, since=t0)

    async def _wait_current(
        self,
        index: int,
        *,
        since: float,
        mission_id: int | None = None,
        timeout_s: float | None = None,
    ) -> None:
        timeout = self.options.valid_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for seq, mid, t in reversed(self._watch.currents):
                if t < since:
                    break
                if seq == index and (mission_id is None or mid == mission_id):
                    return
            await asyncio.sleep(0.01)
        c = self._watch.current
        got = "nothing" if c is None else f"item {c.seq}"
        raise LinkError(
            f"{self.robot_id}: the vehicle reports {got} as current, not item {index}, "
            f"{timeout:g} s after setting it"
        )

    # ---------------------------------------------------------------------------------
    # uploads

    @staticmethod
    def _to_mavsdk(items: Sequence[MissionItem]) -> list[Any]:
        from mavsdk.plugins.mission_raw import MissionItem as RawItem

        return [
            RawItem(
                it.seq,
                it.frame,
                it.command,
                int(it.current),
                int(it.autocontinue),
                *it.wire_params,
                it.x,
                it.y,
                it.z,
                it.mission_type,
            )
            for it in items
        ]

    @staticmethod
    def _from_mavsdk(raw: Sequence[Any]) -> list[MissionItem]:
        return [MissionItem.from_wire(r) for r in raw]

    def _send_direct(self, out: Outgoing) -> None:
        """Send one message through mavlink_direct (queued by MAVSDK, does not block)."""
        from mavsdk.plugins.mavlink_direct import MavlinkDirectError, MavlinkMessage

        direct = self._direct
        if direct is None:
            return  # closing: a late callback has nothing to answer
        msg = MavlinkMessage(
            message_name=out.name,
            target_system_id=out.fields.get("target_system", self._sysid),
            target_component_id=out.fields.get("target_component", 1),
            fields_json=json.dumps(out.fields),
        )
        try:
            direct._plugin.send_message(msg)
        except MavlinkDirectError as exc:
            raise LinkError(f"{self.robot_id}: cannot send {out.name} ({exc.result.name})") from exc

    async def _cancel_transfer(self, mission_type: int) -> None:
        """MISSION_ACK(OPERATION_CANCELLED): ends the vehicle's half-done transfer."""
        log.info("%s: -> cancel mission transfer (MISSION_ACK OPERATION_CANCELLED)", self.robot_id)
        fields = {
            "target_system": self._sysid,
            "target_component": 1,
            "type": 15,
            "mission_type": mission_type,
        }
        self._send_direct(Outgoing("MISSION_ACK", {**fields, "opaque_id": 0}))

    async def _drive(self, machine: Uploader | Downloader) -> None:
        """Run a transfer state machine: messages come from the watchers, ticks from here."""
        if self._active is not None:
            raise LinkError(f"{self.robot_id}: another mission transfer is running")
        with self._transfer_lock:
            self._active = machine
            for out in machine.start(time.monotonic()):
                self._send_direct(out)
        try:
            deadline = time.monotonic() + self.options.transfer_timeout_s
            while not machine.done and time.monotonic() < deadline:
                await asyncio.sleep(0.002)
                with self._transfer_lock:
                    for out in machine.on_tick(time.monotonic()):
                        self._send_direct(out)
        finally:
            with self._transfer_lock:
                self._active = None

    async def _transfer(
        self, items: Sequence[MissionItem], mission_type: int, what: str
    ) -> tuple[int, int, float]:
        """Upload with retries; returns ``(checksum, attempts, ack time)``."""
        last = "no answer"
        for attempt in range(1, self.options.upload_attempts + 1):
            t0 = time.monotonic()
            log.info(
                "%s: -> upload %s (%d items, attempt %d)", self.robot_id, what, len(items), attempt
            )
            if self.options.transfer == "mission_raw":
                outcome, code, opaque, requested = await self._upload_mission_raw(
                    items, mission_type, what, t0
                )
            else:
                up = Uploader(items=items, mission_type=mission_type, target=(self._sysid, 1))
                await self._drive(up)
                outcome, code, opaque = up.outcome, up.result, up.opaque_id
                requested = [] if up.last_requested is None else [up.last_requested]
            if outcome is TransferOutcome.ACCEPTED:
                return opaque, attempt, time.monotonic()
            if outcome is TransferOutcome.REFUSED:
                raise self._rejection(items, requested, _ACK_NAMES.get(code or 1, str(code)), what)
            last = "MAV_MISSION_ERROR" if code == 1 else "no progress (timeout)"
            log.warning("%s: upload %s failed (%s); retrying", self.robot_id, what, last)
            await self._cancel_transfer(mission_type)
            await asyncio.sleep(min(0.05 * attempt, 0.3))
        raise LinkTimeout(
            f"{self.robot_id}: upload {what} failed {self.options.upload_attempts} times "
            f"(last: {last})"
        )

    async def _upload_mission_raw(
        self, items: Sequence[MissionItem], mission_type: int, what: str, t0: float
    ) -> tuple[TransferOutcome, int | None, int, list[int]]:
        """One upload through MAVSDK's ``mission_raw`` (kept for comparison)."""
        from mavsdk.plugins.mission_raw import MissionRawResult

        fn = {
            MissionType.MISSION: self._mission_raw.upload_mission_async,
            MissionType.FENCE: self._mission_raw.upload_geofence_async,
            MissionType.RALLY: self._mission_raw.upload_rally_points_async,
        }[MissionType(mission_type)]
        try:
            (result,) = await self._call(
                fn,
                self._to_mavsdk(items),
                timeout_s=self.options.transfer_timeout_s,
                what=f"upload {what}",
            )
        except LinkTimeout:
            result = MissionRawResult.TIMEOUT
        success = result == MissionRawResult.SUCCESS
        acks = await self._acks_since(t0, mission_type, success=success)
        requested = [r[0] for r in self._watch.requests if r[2] >= t0 and r[1] == mission_type]
        if success:
            ok = [a for a in acks if a[0] == 0]
            return TransferOutcome.ACCEPTED, 0, (ok[-1][2] if ok else 0), requested
        refused = [a for a in acks if a[0] in _DEFINITIVE_ACKS]
        if refused:
            return TransferOutcome.REFUSED, refused[-1][0], 0, requested
        if result == MissionRawResult.TOO_MANY_MISSION_ITEMS:
            return TransferOutcome.REFUSED, 4, 0, requested
        if result == MissionRawResult.UNSUPPORTED:
            return TransferOutcome.REFUSED, 3, 0, requested
        return (
            TransferOutcome.STALLED,
            1 if result == MissionRawResult.PROTOCOL_ERROR else None,
            0,
            [],
        )

    async def _acks_since(
        self, t0: float, mission_type: int, *, success: bool
    ) -> list[tuple[int, int, int, float]]:
        """The vehicle's MISSION_ACKs since ``t0``: the watcher may lag MAVSDK's result
        callback, so wait briefly for the ack that explains the result."""
        deadline = time.monotonic() + (0.5 if success else 0.2)
        while True:
            acks = [a for a in self._watch.acks if a[3] >= t0 and a[1] == mission_type]
            if success and any(a[0] == 0 for a in acks):
                return acks
            if not success and any(a[0] in _DEFINITIVE_ACKS for a in acks):
                return acks
            if time.monotonic() > deadline:
                return acks
            await asyncio.sleep(0.005)

    def _rejection(
        self, items: Sequence[MissionItem], requested: list[int], result: str, what: str
    ) -> UploadRejected:
        if result == "MAV_MISSION_NO_SPACE":
            return UploadRejected(
                f"{self.robot_id}: vehicle refused the {what} ({result}): {len(items)} items are "
                "more than it can store",
                result=result,
            )
        idx = requested[-1] if requested else None
        if idx is not None and 0 <= idx < len(items):
            it = items[idx]
            why = {
                "MAV_MISSION_UNSUPPORTED": f"command {it.command_name} is not supported",
                "MAV_MISSION_UNSUPPORTED_FRAME": f"frame {it.frame} is not supported",
            }.get(result, "refused")
            return UploadRejected(
                f"{self.robot_id}: vehicle refused the {what} at {it.describe()}: {why} "
                f"({result}); the previous list stays on the vehicle",
                result=result,
                item_index=idx,
            )
        return UploadRejected(
            f"{self.robot_id}: vehicle refused the {what} ({result})", result=result
        )

    async def _download(self, mission_type: int, what: str) -> list[MissionItem]:
        last = "no answer"
        for attempt in range(1, self.options.upload_attempts + 1):
            log.info(
                "%s: -> download %s for verification (attempt %d)", self.robot_id, what, attempt
            )
            if self.options.transfer == "mission_raw":
                got = await self._download_mission_raw(mission_type, what)
                if got is not None:
                    return got
            else:
                down = Downloader(mission_type=mission_type, target=(self._sysid, 1))
                await self._drive(down)
                if down.outcome is TransferOutcome.ACCEPTED:
                    return list(down.items)
            last = "no progress (timeout)"
            await self._cancel_transfer(mission_type)
            await asyncio.sleep(min(0.05 * attempt, 0.3))
        raise LinkTimeout(f"{self.robot_id}: download {what} failed (last: {last})")

    async def _download_mission_raw(self, mission_type: int, what: str) -> list[MissionItem] | None:
        from mavsdk.plugins.mission_raw import MissionRawResult

        fn = (
            self._mission_raw.download_mission_async
            if mission_type == MissionType.MISSION
            else self._mission_raw.download_geofence_async
        )
        try:
            result, raw = await self._call(
                fn, timeout_s=self.options.transfer_timeout_s, what=f"download {what}"
            )
        except LinkTimeout:
            return None
        return self._from_mavsdk(raw) if result == MissionRawResult.SUCCESS else None

    async def download_mission(self) -> list[MissionItem]:
        """The mission list as the vehicle stores it (no provenance)."""
        self._need()
        return await self._download(MissionType.MISSION, "mission")

    async def _verify(self, items: Sequence[MissionItem], mission_type: int, what: str) -> None:
        got = await self._download(mission_type, what)
        diffs = compare_items(items, got)
        if diffs:
            raise UploadRejected(
                f"{self.robot_id}: the vehicle stores a different {what} than was sent: "
                + "; ".join(diffs[:3])
                + (f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""),
                result="MISMATCH",
                item_index=_first_index(diffs, items),
            )

    async def upload_mission(self, mission: AerialMission) -> UploadReport:
        """Upload, verify by download, and wait until the vehicle reports it valid.

        Raises
        ------
        UploadRejected
            The vehicle refused an item (named), stored something else, or reported
            the mission invalid after its feasibility check (item named when PX4 says).
        LinkTimeout
            Transfers kept failing, or no validity report arrived in time.
        """
        self._need()
        t0 = time.monotonic()
        items = mission.items
        if not items:
            await self._clear()
            self._mission = mission
            return UploadReport(
                mission_id=0, items=0, attempts=1, upload_s=0.0, verify_s=0.0, valid_s=0.0
            )
        t_start = time.monotonic()
        mission_id, attempts, t_ack = await self._transfer(items, MissionType.MISSION, "mission")
        t1 = time.monotonic()
        await self._verify(items, MissionType.MISSION, "mission")
        t2 = time.monotonic()
        self._mission = mission
        await self._wait_valid(mission, mission_id, t_ack, texts_since=t_start)
        t3 = time.monotonic()
        log.info(
            "%s: mission of %d items uploaded (%.2f s), verified (%.2f s), valid (%.2f s)",
            self.robot_id, len(items), t1 - t0, t2 - t1, t3 - t2,
        )  # fmt: skip
        return UploadReport(
            mission_id=mission_id,
            items=len(items),
            attempts=attempts,
            upload_s=t1 - t0,
            verify_s=t2 - t1,
            valid_s=t3 - t2,
        )

    async def _clear(self) -> None:
        from mavsdk.plugins.mission_raw import MissionRawResult

        log.info("%s: -> clear mission (MISSION_CLEAR_ALL)", self.robot_id)
        (result,) = await self._call(
            self._mission_raw.clear_mission_async,
            timeout_s=self.options.transfer_timeout_s,
            what="clear",
        )
        if result != MissionRawResult.SUCCESS:
            raise LinkError(f"{self.robot_id}: clearing the mission failed ({result.name})")

    async def _wait_valid(
        self, mission: AerialMission, mission_id: int, t_ack: float, *, texts_since: float
    ) -> None:
        """Wait for ``MISSION_CURRENT`` to show the new mission valid (see the module doc).

        A rejection text counts from the upload's start (``texts_since``), not from the
        ack: the STATUSTEXT stream and the transfer's own ack reach us on different
        paths, and the text can be seen first."""
        opts = self.options
        deadline = time.monotonic() + opts.valid_timeout_s
        invalid_since: float | None = None
        while time.monotonic() < deadline:
            texts = [
                t
                for t in self._watch.texts
                if t.time_s >= texts_since and _REJECTION.search(t.text)
            ]
            if texts:
                raise self._feasibility_error(mission, texts[-1].text)
            c = self._watch.current
            if c is not None and c.time_s >= t_ack + opts.settle_s:
                same = (mission_id == 0 or c.mission_id == mission_id) and c.total == len(mission)
                if same and c.state in (2, 3, 4, 5):
                    return
                if same and c.state == MissionStatus.NO_MISSION:
                    invalid_since = invalid_since or time.monotonic()
                    if time.monotonic() - invalid_since > 1.5:  # give its STATUSTEXT time
                        raise UploadRejected(
                            f"{self.robot_id}: the vehicle accepted the mission but reports it "
                            "invalid (MISSION_CURRENT mission_state NO_MISSION) and gave no reason",
                            result="NO_VALID_MISSION",
                        )
            await asyncio.sleep(0.02)
        raise LinkTimeout(
            f"{self.robot_id}: the vehicle did not report the new mission (id {mission_id:#x}) as "
            f"valid within {opts.valid_timeout_s:g} s"
        )

    def _feasibility_error(self, mission: AerialMission, text: str) -> UploadRejected:
        m = _ITEM_NUMBER.search(text)
        idx = int(m.group(1)) - 1 if m else None  # PX4 counts items from 1
        if idx is None and "Takeoff" in text:
            idx = next((it.seq for it in mission.items if it.command == MavCmd.NAV_TAKEOFF), None)
        where = ""
        if idx is not None and 0 <= idx < len(mission):
            where = f" at {mission.items[idx].describe()}"
        return UploadRejected(
            f"{self.robot_id}: the vehicle rejected the mission after accepting it{where}: "
            f"{text!r}",
            result=text,
            item_index=idx,
        )

    async def upload_geofence(self, fence: Geofence, frame: LocalFrame) -> None:
        """Upload ``fence`` as MAVLink fence items and verify it by download.

        The vehicle's home must be inside (PX4 drops a fence that does not contain it).
        """
        self._need()
        home = await self._home()
        e, n = frame.to_en(home.latitude_deg, home.longitude_deg)
        if not fence.contains((e, n)):
            raise UploadRejected(
                f"{self.robot_id}: the vehicle's home ({e:.1f} E, {n:.1f} N) is outside the "
                "geofence; PX4 would drop the fence",
                result="HOME_OUTSIDE_FENCE",
            )
        items = fence_items(fence, frame)
        await self._transfer(items, MissionType.FENCE, "geofence")
        await self._verify(items, MissionType.FENCE, "geofence")
        self._fence = fence if frame == self.frame else None

    async def replace_in_flight(self, mission: AerialMission, next_index: int) -> ReplaceReport:
        """Replace the flying mission and continue at ``next_index`` (see the module doc).

        ``next_index`` is flagged ``current`` in the upload, so PX4 flies to it the
        moment it accepts the list. Items of the old mission the vehicle passed while
        the upload ran are not flown again: when the item the vehicle was flying to at
        that moment (a sweep viewpoint) is in the new mission further on, the link
        moves the index there. Then upload verification and the validity check run as
        for :meth:`upload_mission`.

        Raises
        ------
        UploadRejected, LinkTimeout
            As :meth:`upload_mission`; the old mission stays on a refused upload.
        LinkError
            ``next_index`` is outside the mission, or the vehicle never reported the new
            mission at the index it was sent to.
        """
        self._need()
        if not 0 <= next_index < len(mission):
            raise LinkError(
                f"{self.robot_id}: next item {next_index} is outside the new mission "
                f"(0…{len(mission) - 1})"
            )
        old = self._mission
        flagged = replace(mission, items=renumbered(mission.items, current=next_index))
        t0 = time.monotonic()
        t_start = time.monotonic()
        mission_id, attempts, t_ack = await self._transfer(
            flagged.items, MissionType.MISSION, "mission"
        )
        t1 = time.monotonic()
        old_track = self._old_track(mission_id)
        self._mission = flagged
        passed: set[tuple[str, int, int]] = set()
        if old is not None and old_track is not None:
            for it in old.items[: old_track.done + 1]:
                if (key := viewpoint_key(it)) is not None:
                    passed.add(key)
        # the furthest place past what was flown that the vehicle reaches on a straight
        # leg inside the fence (a leg nobody planned must not cut an exclusion zone)
        starts = _resume_points(flagged, next_index, passed)
        start = next((i for i in reversed(starts) if self._leg_ok(flagged, i)), next_index)
        log.debug(
            "%s: old mission progress %s, %d viewpoints passed, continuing at %d of %s",
            self.robot_id, old_track, len(passed), start, starts,
        )  # fmt: skip
        want = flagged.first_flown(start)
        first = await self._first_report(mission_id, since=t_ack)
        corrected = start != next_index
        if corrected:
            log.info(
                "%s: the vehicle flew %d viewpoint(s) of the new mission while the upload "
                "ran; continuing at item %d",
                self.robot_id, len(passed), want,
            )  # fmt: skip
            await self.set_current(start)
        elif first != want:
            await self.set_current(want)  # an identical mission: PX4 kept its index
        t2 = time.monotonic()
        await self._verify(flagged.items, MissionType.MISSION, "mission")
        t3 = time.monotonic()
        await self._wait_valid(flagged, mission_id, t_ack, texts_since=t_start)
        t4 = time.monotonic()
        log.info(
            "%s: mission of %d items replaced in flight (%.2f s), continuing at item %d, "
            "verified (%.2f s), valid (%.2f s)",
            self.robot_id, len(flagged), t1 - t0, want, t3 - t2, t4 - t3,
        )  # fmt: skip
        upload = UploadReport(
            mission_id=mission_id,
            items=len(flagged),
            attempts=attempts,
            upload_s=t1 - t0,
            verify_s=t3 - t2,
            valid_s=t4 - t3,
        )
        return ReplaceReport(
            upload=upload,
            intended_index=next_index,
            continued_index=want,
            first_reported_index=first,
            corrected=corrected,
        )

    def _leg_ok(self, mission: AerialMission, index: int) -> bool:
        """Whether the straight leg from the vehicle to the item it flies for ``index``
        stays inside the fence (``True`` when the fence or the position is unknown)."""
        if self._fence is None or self.frame is None or self._telemetry is None:
            return True
        p = self._telemetry._plugin.position()  # MAVSDK's last position
        lat, lon = _finite(p.latitude_deg), _finite(p.longitude_deg)
        if lat is None or lon is None:
            return True
        it = mission[mission.first_flown(index)]
        if it.frame == MavFrame.MISSION:
            return True  # no position (RTL …)
        here = self.frame.to_en(lat, lon)
        there = self.frame.to_en(it.lat_deg, it.lon_deg)
        return self._fence.contains_segment(here, there)

    def _old_track(self, new_id: int) -> _Track | None:
        """The progress of the mission flown before ``new_id`` (the latest other one)."""
        for _seq, mid, _t in reversed(self._watch.currents):
            if mid != new_id:
                return self._watch.tracks.get(mid)
        return None

    async def _first_report(self, mission_id: int, *, since: float) -> int:
        """The first index the vehicle reports for mission ``mission_id``."""
        deadline = time.monotonic() + self.options.valid_timeout_s
        while time.monotonic() < deadline:
            for seq, mid, t in self._watch.currents:
                if t >= since - 0.5 and mid == mission_id:
                    return seq
            await asyncio.sleep(0.005)
        raise LinkTimeout(
            f"{self.robot_id}: no MISSION_CURRENT for the new mission (id {mission_id:#x}) "
            f"within {self.options.valid_timeout_s:g} s of its upload"
        )

    async def set_param(self, name: str, value: int | float) -> None:
        """Set an autopilot parameter (PX4's ``GF_ACTION``, ``RTL_RETURN_ALT`` …): an
        ``int`` as an integer parameter, a ``float`` as a float one (PX4 refuses the
        wrong type)."""
        self._need()
        from mavsdk.asyncio.plugins.param import ParamAsync, ParamError

        log.info("%s: -> set parameter %s = %s", self.robot_id, name, value)
        param = ParamAsync(self._system)
        try:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise LinkError(f"{self.robot_id}: parameter {name}: {value!r} is not a number")
            setter = param.set_param_int if isinstance(value, int) else param.set_param_float
            await asyncio.wait_for(setter(name, value), self.options.command_timeout_s)
        except TimeoutError as exc:
            raise LinkTimeout(f"{self.robot_id}: no answer setting parameter {name}") from exc
        except ParamError as exc:
            raise CommandRejected(
                f"{self.robot_id}: the vehicle refused parameter {name} = {value} ({exc})",
                command=f"set {name}",
                result=str(exc).split(":")[0],
            ) from exc

    async def clock_rate(self, *, sample_s: float = 2.0) -> float:
        """How many times faster than real time the vehicle's clock runs (1 on a real
        vehicle; a SITL's speed factor, or less when it cannot keep up): its boot time
        (:meth:`vehicle_times`) over ``sample_s`` of wall time."""
        self._need()
        samples: list[tuple[float, float]] = []

        async def collect() -> None:
            async for sample in self.vehicle_times():
                samples.append(sample)

        task = asyncio.create_task(collect())
        try:
            await asyncio.sleep(sample_s)
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        if len(samples) < 2 or samples[-1][0] - samples[0][0] < sample_s / 4:
            raise LinkTimeout(
                f"{self.robot_id}: too few ATTITUDE messages in {sample_s:g} s to time the "
                "vehicle's clock"
            )
        (w0, b0), (w1, b1) = samples[0], samples[-1]
        return (b1 - b0) / (w1 - w0)

    async def vehicle_times(self) -> AsyncIterator[tuple[float, float]]:
        """``(wall s, vehicle s)`` as each ``ATTITUDE`` arrives: this machine's
        ``time.monotonic()`` and the vehicle's time since boot (``time_boot_ms``)."""
        self._need()
        async for msg in self._direct.subscribe_message("ATTITUDE"):
            with contextlib.suppress(ValueError, TypeError, KeyError):
                boot = float(json.loads(msg.fields_json)["time_boot_ms"]) / 1000.0
                yield time.monotonic(), boot

    # ---------------------------------------------------------------------------------
    # telemetry streams

    def _position(self, p: Any) -> PositionSample | None:
        lat, lon = _finite(p.latitude_deg), _finite(p.longitude_deg)
        if lat is None or lon is None:
            return None
        amsl = _finite(p.absolute_altitude_m) or 0.0
        rel = _finite(p.relative_altitude_m) or 0.0
        e = n = u = None
        if self.frame is not None:
            ee, nn, uu = self.frame.to_enu(lat, lon, amsl)
            e, n, u = float(ee), float(nn), float(uu)
        return PositionSample(
            lat_deg=lat, lon_deg=lon, alt_amsl_m=amsl, alt_rel_m=rel, e_m=e, n_m=n, u_m=u
        )

    async def positions(self) -> AsyncIterator[PositionSample]:
        self._need()
        async for p in self._telemetry.subscribe_position():
            s = self._position(p)
            if s is not None:
                yield s

    async def attitudes(self) -> AsyncIterator[AttitudeSample]:
        self._need()
        async for a in self._telemetry.subscribe_attitude_euler():
            yield AttitudeSample(
                roll_deg=a.roll_deg, pitch_deg=a.pitch_deg, yaw_deg=a.yaw_deg % 360.0
            )

    async def camera_poses(self) -> AsyncIterator[CameraPose]:
        """Camera position and direction: body yaw, the configured gimbal pitch."""
        self._need()
        latest: list[PositionSample] = []

        async def follow() -> None:
            async for s in self.positions():
                latest[:] = [s]

        task = asyncio.create_task(follow())
        try:
            async for a in self.attitudes():
                if latest:
                    yield CameraPose(
                        position=latest[0],
                        yaw_deg=a.yaw_deg,
                        pitch_deg=self.options.camera_pitch_deg,
                    )
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def flight_modes(self) -> AsyncIterator[FlightMode]:
        self._need()
        async for m in self._telemetry.subscribe_flight_mode():
            try:
                yield FlightMode(m.name.lower())
            except ValueError:
                yield FlightMode.UNKNOWN

    async def armed(self) -> AsyncIterator[bool]:
        self._need()
        async for a in self._telemetry.subscribe_armed():
            yield bool(a)

    async def landed_states(self) -> AsyncIterator[LandedState]:
        self._need()
        async for s in self._telemetry.subscribe_landed_state():
            try:
                yield LandedState(s.name.lower())
            except ValueError:  # pragma: no cover
                yield LandedState.UNKNOWN

    async def battery(self) -> AsyncIterator[BatterySample]:
        self._need()
        async for b in self._telemetry.subscribe_battery():
            rem = _finite(b.remaining_percent)
            yield BatterySample(
                voltage_v=_finite(b.voltage_v),
                remaining=None if rem is None else max(0.0, min(1.0, rem / 100.0)),
                current_a=_finite(b.current_battery_a),
            )

    async def mission_progress(self) -> AsyncIterator[MissionProgress]:
        """Progress on every ``MISSION_CURRENT`` and each newly reached item."""
        self._need()
        q: asyncio.Queue[MissionProgress] = asyncio.Queue()
        self._progress_queues.append(q)
        try:
            first = self._progress()
            if first is not None:
                yield first
            while True:
                yield await q.get()
        finally:
            self._progress_queues.remove(q)

    def reached_items(self) -> list[int]:
        """Every item reported reached since connecting, in order (repeats folded)."""
        return [s for s, _ in self._watch.reached]

    async def status_texts(self) -> AsyncIterator[StatusText]:
        self._need()
        q: asyncio.Queue[StatusText] = asyncio.Queue()
        self._text_queues.append(q)
        try:
            while True:
                yield await q.get()
        finally:
            self._text_queues.remove(q)


def _resume_points(
    mission: AerialMission, index: int, passed: set[tuple[str, int, int]]
) -> list[int]:
    """Where a vehicle sent to ``index`` may go on instead so as not to fly a viewpoint
    in ``passed`` again, nearest first: ``index``, then just after each viewpoint of the
    run of passed ones that starts there (the DO items after it still run); the last
    one flies nothing twice."""
    out = [index]
    i = index
    while True:
        j = mission.first_flown(i)
        key = viewpoint_key(mission[j])
        if key is None or key not in passed or j + 1 >= len(mission):
            return out
        i = j + 1
        out.append(i)


def _advance(tracks: dict[int, _Track], c: _MissionCurrent) -> None:
    """Update the progress of ``c``'s mission from one ``MISSION_CURRENT``."""
    t = tracks.get(c.mission_id)
    if t is None:  # a mission's first report: where it starts, nothing passed yet
        if len(tracks) > 64:
            tracks.pop(next(iter(tracks)))
        t = tracks[c.mission_id] = _Track(current=c.seq)
    elif c.seq != t.current:
        if c.seq > t.current and not t.jump:
            t.done = max(t.done, c.seq - 1)  # it moved on by itself
        t.jump = False
        t.current = c.seq
    if c.state == MissionStatus.COMPLETE and c.total != 65535:
        t.done = max(t.done, c.total - 1)


def _first_index(diffs: list[str], items: Sequence[MissionItem]) -> int | None:
    for d in diffs:
        m = re.match(r"item (\d+)", d)
        if m:
            return int(m.group(1))
    return None


_LOG_FORWARDING = False


def _forward_mavsdk_log(mavsdk: Any) -> None:
    """Send MAVSDK's C++ log to the ``mavsdk`` logger instead of stdout (process-wide)."""
    global _LOG_FORWARDING
    if _LOG_FORWARDING:
        return
    levels = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}

    def forward(level: Any, message: str, file: str | None, line: int) -> bool:
        mavsdk_log.log(levels.get(int(level), logging.INFO), "%s", message)
        return True

    mavsdk.log_subscribe(forward)
    _LOG_FORWARDING = True
