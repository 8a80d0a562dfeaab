"""PX4's MAVLink mission protocol: the vehicle side, as a state machine.

Modelled on PX4's ``MavlinkMissionManager`` (``src/modules/mavlink/mavlink_mission.cpp``)
for the mission, fence and rally lists:

* **Upload** (``MISSION_COUNT`` → requests → ``MISSION_ITEM_INT`` → ``MISSION_ACK``). The
  manager starts after boot in float mode, so the first request of the first upload is
  the legacy ``MISSION_REQUEST``; it switches to ``MISSION_REQUEST_INT`` when it sees a
  ``MISSION_ITEM_INT`` or when the client answers the legacy request with
  ``MISSION_ACK(UNSUPPORTED)`` (what MAVSDK does). A request is repeated every
  :attr:`ProtocolTiming.retry_s` until the item comes; after
  :attr:`ProtocolTiming.timeout_s` without any message the transfer is dropped with
  STATUSTEXT "Operation timeout" and no error ack. Out-of-sequence items are ignored.
  A second ``MISSION_COUNT`` restarts the transfer only while item 0 is still awaited
  (otherwise "Busy" and ``MISSION_ACK(ERROR)``).
* **Refusals**: ``NO_SPACE`` when the count exceeds the list's capacity,
  ``UNSUPPORTED_FRAME`` for frames other than global/mission (local NED, terrain),
  ``UNSUPPORTED`` for commands PX4 does not parse (``CONDITION_YAW``), ``ERROR`` for
  fence/rally items in a mission and for polygons of fewer than 3 vertices. A refused
  upload leaves the stored list untouched.
* **Checksum**: CRC32 (PX4's ``crc32part``, no inversion) over each item's frame,
  command, autocontinue and seven params (x/y as their raw int32 bits), sent in
  ``MISSION_ACK.opaque_id``/``MISSION_COUNT.opaque_id`` and, through the host, in
  ``MISSION_CURRENT.mission_id``. An upload identical to the stored list does not
  count as a new mission.
* **Download** (``MISSION_REQUEST_LIST`` → ``MISSION_COUNT`` → requests → items →
  client ``MISSION_ACK``): items come back as PX4 stores them (:func:`stored_form`).
  A download of count 0 stays open until the client acknowledges it.
* ``MISSION_CLEAR_ALL``, ``MISSION_SET_CURRENT`` (ignored while a transfer runs).

The manager does no I/O: it is fed decoded messages and a monotonic wall clock, and
emits messages through :attr:`send`. Protocol timing is wall-clock time even when the
simulated world runs faster, because the client's own timeouts are.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from coglance.sim.px4_wire import MissionAck, MissionCount, mavlink

__all__ = [
    "MAX_COUNT",
    "MissionHost",
    "MissionManager",
    "ProtocolTiming",
    "WireItem",
    "crc32_items",
    "parse_result",
    "stored_form",
]

MISSION, FENCE, RALLY = 0, 1, 2
ALL_TYPES = 255
#: List capacities (PX4 SITL: 10000 mission items).
MAX_COUNT = {MISSION: 10000, FENCE: 256, RALLY: 32}

_F_GLOBAL, _F_MISSION, _F_REL, _F_GLOBAL_INT, _F_REL_INT = 0, 2, 3, 5, 6

# Commands PX4's parse_mavlink_mission_item accepts, by frame family.
_GLOBAL_CMDS = frozenset(
    {
        16,
        17,
        19,
        21,
        22,
        31,
        80,
        201,
        195,
        84,
        85,
        4501,
        5000,
        5001,
        5002,
        5003,
        5004,
        5100,
        400,
        212,
    }
)
_MISSION_FRAME_CMDS = frozenset(
    {177, 80, 201, 42600, 211, 178, 179, 189, 2003, 203, 204, 205, 1000, 532, 1001, 2000, 2001,
     2500, 2501, 200, 206, 260, 214, 530, 534, 3000, 93, 20, 196, 197, 112, 114, 187, 212, 400}
)  # fmt: skip
_FENCE_CMDS = frozenset({5001, 5002, 5003, 5004})
_FENCE_OR_RALLY = _FENCE_CMDS | {5100}
_ROI_NONE, _ROI_WPNEXT, _ROI_WPINDEX, _ROI_LOCATION = 0, 1, 2, 3


@dataclass(frozen=True)
class WireItem:
    """A mission item as it crosses the wire (``MISSION_ITEM_INT`` fields)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int

    @classmethod
    def from_msg(cls, msg: Any) -> WireItem:
        return cls(
            seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
            autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2,
            param3=msg.param3, param4=msg.param4, x=int(msg.x), y=int(msg.y), z=msg.z,
            mission_type=msg.mission_type,
        )  # fmt: skip

    @property
    def is_global(self) -> bool:
        return self.frame in (_F_GLOBAL, _F_REL, _F_GLOBAL_INT, _F_REL_INT)

    @property
    def relative_alt(self) -> bool:
        return self.frame in (_F_REL, _F_REL_INT)

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _wrap_2pi(rad: float) -> float:
    if not math.isfinite(rad):
        return rad
    return rad % (2 * math.pi)


def parse_result(item: WireItem, *, int_mode: bool) -> int:
    """PX4's verdict on one uploaded item: ``MAV_MISSION_ACCEPTED`` or the error code."""
    global_frames = {_F_GLOBAL, _F_REL} | ({_F_GLOBAL_INT, _F_REL_INT} if int_mode else set())
    if item.frame in global_frames:
        if item.command not in _GLOBAL_CMDS:
            return mavlink.MAV_MISSION_UNSUPPORTED
        if item.command in (80, 201) and int(item.param1) not in (_ROI_LOCATION, _ROI_NONE):
            return mavlink.MAV_MISSION_INVALID_PARAM1
        return mavlink.MAV_MISSION_ACCEPTED
    if item.frame == _F_MISSION:
        if item.command not in _MISSION_FRAME_CMDS:
            return mavlink.MAV_MISSION_UNSUPPORTED
        if item.command in (80, 201) and int(item.param1) not in (
            _ROI_NONE,
            _ROI_WPNEXT,
            _ROI_WPINDEX,
        ):
            return mavlink.MAV_MISSION_INVALID_PARAM1
        return mavlink.MAV_MISSION_ACCEPTED
    return mavlink.MAV_MISSION_UNSUPPORTED_FRAME


def stored_form(item: WireItem, *, int_mode: bool = True) -> WireItem:
    """The item as PX4 returns it on download (``format_mavlink_mission_item``).

    Global items: params PX4 keeps per command, the rest 0; yaw wrapped to [0, 360)
    through single-precision radians; frame reported as the INT (or float) variant of
    relative/absolute. Mission-frame items keep params 1-4 and x/y/z.
    """
    if item.frame == _F_MISSION:
        return WireItem(
            seq=item.seq, frame=_F_MISSION, command=item.command, current=0,
            autocontinue=item.autocontinue, param1=_f32(item.param1), param2=_f32(item.param2),
            param3=_f32(item.param3), param4=_f32(item.param4), x=item.x, y=item.y,
            z=_f32(item.z), mission_type=item.mission_type,
        )  # fmt: skip
    p = [0.0, 0.0, 0.0, 0.0]
    yaw = _f32(math.degrees(_f32(_wrap_2pi(_f32(math.radians(item.param4))))))
    cmd = item.command
    if cmd == 16:
        p = [item.param1, item.param2, 0.0, yaw]
    elif cmd == 17:
        p = [0.0, 0.0, item.param3, yaw]
    elif cmd == 19:
        p = [item.param1, float(item.param2 > 0), item.param3, float(item.param4 > 0)]
    elif cmd == 21:
        p = [0.0, float(int(item.param2)) if math.isfinite(item.param2) else 0.0, 0.0, yaw]
    elif cmd in (22, 84, 85):
        p = [0.0, 0.0, 0.0, yaw]
    elif cmd == 31:
        p = [float(item.param1 > 0), item.param2, 0.0, float(item.param4 > 0)]
    elif cmd in (5001, 5002):
        p = [float(int(item.param1 + 0.5)), 0.0, 0.0, 0.0]
    elif cmd in (5003, 5004):
        p = [item.param1, 0.0, 0.0, 0.0]
    if item.relative_alt:
        frame = _F_REL_INT if int_mode else _F_REL
    else:
        frame = _F_GLOBAL_INT if int_mode else _F_GLOBAL
    return WireItem(
        seq=item.seq, frame=frame, command=cmd, current=0, autocontinue=item.autocontinue,
        param1=_f32(p[0]), param2=_f32(p[1]), param3=_f32(p[2]), param4=_f32(p[3]),
        x=item.x, y=item.y, z=_f32(item.z), mission_type=item.mission_type,
    )  # fmt: skip


def _crc32part(data: bytes, crc: int) -> int:
    """PX4/NuttX ``crc32part``: reflected CRC-32 without pre/post inversion."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


def crc32_items(items: list[WireItem]) -> int:
    """PX4's checksum of a list (``MavlinkMissionManager::crc32_for_mission_item``)."""
    crc = 0
    for it in items:
        crc = crc32_items_step(it, crc)
    return crc


class MissionHost(Protocol):
    """What the mission manager needs from the rest of the vehicle."""

    #: The navigator's current mission item.
    current_seq: int

    def list_replaced(self, mission_type: int, items: list[WireItem], current_flag: int) -> None:
        """A new list was stored (``current_flag``: the item flagged current or -1)."""
        ...

    def set_current(self, seq: int) -> None:
        """``MISSION_SET_CURRENT`` for an index in range."""
        ...

    def statustext(self, text: str, severity: int) -> None: ...


@dataclass(frozen=True)
class ProtocolTiming:
    """Wall-clock timing of the mission protocol (PX4: ~0.3 s retries, ~5 s timeout).

    ``item_store_s`` is what storing one uploaded item costs the vehicle's MAVLink
    thread for each unit of simulation speed-up above 1 (PX4 writes each item to its
    dataman before it reads the next message; a lockstep SITL that shares a small CPU
    with its own physics does so more slowly the faster it runs): on a 2-core machine
    PX4 SITL took 0.13-0.19 s for a 400-item upload at speed factor 1 and 0.34-0.58 s
    at 5, through MAVSDK. ``item_send_s`` is the same for each item sent in a download
    (0.04-0.05 s for 400 items at 1, 0.11-0.24 s at 5).
    """

    retry_s: float = 0.3
    timeout_s: float = 5.0
    item_store_s: float = 0.00012
    item_send_s: float = 0.00002


_IDLE, _SENDLIST, _GETLIST = "idle", "sendlist", "getlist"
_CRIT = mavlink.MAV_SEVERITY_CRITICAL


@dataclass
class MissionManager:
    """The vehicle's mission protocol endpoint (one per link, like PX4's)."""

    host: MissionHost
    send: Callable[[Any], None]
    system_id: int = 1
    component_id: int = 1
    timing: ProtocolTiming = field(default_factory=ProtocolTiming)
    max_count: dict[int, int] = field(default_factory=lambda: dict(MAX_COUNT))
    lists: dict[int, list[WireItem]] = field(default_factory=lambda: {0: [], 1: [], 2: []})
    crcs: dict[int, int] = field(default_factory=lambda: {0: 0, 1: 0, 2: 0})
    int_mode: bool = False
    state: str = _IDLE
    _type: int = 0
    _partner: tuple[int, int] = (0, 0)
    _seq: int = 0
    _count: int = 0
    _buf: list[WireItem] = field(default_factory=list)
    _current_flag: int = -1
    _crc: int = 0
    _last_sent: float = 0.0
    _last_recv: float = 0.0
    #: Wall seconds of work owed for what was handled (the caller's thread sleeps them).
    busy_s: float = 0.0

    # -- helpers ----------------------------------------------------------------------
    def _for_us(self, msg: Any) -> bool:
        return msg.target_system == self.system_id and msg.target_component in (
            self.component_id,
            mavlink.MAV_COMP_ID_MISSIONPLANNER,
            mavlink.MAV_COMP_ID_ALL,
        )

    def _ack(self, partner: tuple[int, int], result: int, opaque_id: int = 0) -> None:
        self.send(MissionAck(partner[0], partner[1], result, self._type, opaque_id=opaque_id))

    def _request(self, now: float) -> None:
        self._last_sent = now
        if self._seq >= self.max_count[self._type]:
            self.host.statustext("ERROR: Waypoint index exceeds list capacity", _CRIT)
            return
        cls = (
            mavlink.MAVLink_mission_request_int_message
            if self.int_mode
            else (mavlink.MAVLink_mission_request_message)
        )
        self.send(cls(self._partner[0], self._partner[1], self._seq, self._type))

    def _idle(self) -> None:
        self.state = _IDLE

    def _send_item(self, seq: int) -> None:
        item = stored_form(self.lists[self._type][seq], int_mode=self.int_mode)
        current = 1 if (self._type == MISSION and self.host.current_seq == seq) else 0
        args = (
            self._partner[0], self._partner[1], seq, item.frame, item.command, current,
            item.autocontinue, item.param1, item.param2, item.param3, item.param4,
        )  # fmt: skip
        if self.int_mode:
            msg = mavlink.MAVLink_mission_item_int_message(
                *args, item.x, item.y, item.z, item.mission_type
            )
        else:
            x = item.x * 1e-7 if item.is_global else float(item.x)
            y = item.y * 1e-7 if item.is_global else float(item.y)
            msg = mavlink.MAVLink_mission_item_message(*args, x, y, item.z, item.mission_type)
        self.send(msg)

    # -- entry points -----------------------------------------------------------------
    def handle(self, msg: Any, now: float) -> None:
        """Process one decoded message addressed to the mission protocol."""
        kind = msg.get_type()
        handler = _HANDLERS.get(kind)
        if handler is not None and self._for_us(msg):
            handler(self, msg, now)

    def tick(self, now: float) -> None:
        """Retries and timeouts; call often (every few milliseconds)."""
        if self.state == _GETLIST and now - self._last_sent > self.timing.retry_s:
            self._request(now)
        elif self.state != _IDLE and now - self._last_recv > self.timing.timeout_s:
            self.host.statustext("Operation timeout", _CRIT)
            self._idle()

    # -- handlers ---------------------------------------------------------------------
    def _on_count(self, msg: Any, now: float) -> None:
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = msg.mission_type
        if self.state == _GETLIST:
            self._last_recv = now
            if sender != self._partner:
                self.send(MissionAck(sender[0], sender[1], mavlink.MAV_MISSION_ERROR, mtype))
                return
            if self._seq == 0:
                self._request(now)  # our first request was lost: ask again (count kept)
                return
            self.host.statustext("WPM: REJ. CMD: Busy", _CRIT)
            self._ack(self._partner, mavlink.MAV_MISSION_ERROR)
            return
        if self.state != _IDLE:
            self.host.statustext("WPM: IGN MISSION_COUNT: Busy", _CRIT)
            self.send(MissionAck(sender[0], sender[1], mavlink.MAV_MISSION_ERROR, mtype))
            return
        self._last_recv = now
        self._partner = sender
        if mtype not in self.lists:
            self._type = mtype
            self._ack(sender, mavlink.MAV_MISSION_INVALID)
            return
        self._type = mtype
        if msg.count > self.max_count[mtype]:
            self._ack(sender, mavlink.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self._store(mtype, [], -1, 0)
            self._ack(sender, mavlink.MAV_MISSION_ACCEPTED)
            return
        self.state = _GETLIST
        self._seq = 0
        self._count = msg.count
        self._buf = []
        self._current_flag = -1
        self._crc = 0
        self._request(now)

    def _on_item(self, msg: Any, now: float, *, is_int: bool) -> None:
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if sender != self._partner:
            self.host.statustext("REJ. MIS ITEM: partner id mismatch", _CRIT)
            return
        self.int_mode = is_int
        if msg.mission_type != self._type:
            self._ack(self._partner, mavlink.MAV_MISSION_ERROR)
            return
        if self.state == _IDLE:
            if self._seq == msg.seq + 1:
                # The ack of a finished upload was lost and the client repeats the last item.
                self._ack(self._partner, mavlink.MAV_MISSION_ACCEPTED, self._crc)
            else:
                self.host.statustext("IGN MISSION_ITEM: No transfer", _CRIT)
                self._ack(self._partner, mavlink.MAV_MISSION_ERROR)
            return
        if self.state != _GETLIST:
            self.host.statustext("IGN MISSION_ITEM: Busy", _CRIT)
            self._ack(self._partner, mavlink.MAV_MISSION_ERROR)
            return
        self._last_recv = now
        if msg.seq != self._seq:
            return  # out of sequence: ignored, the retry timer asks for the right one
        if is_int:
            item = WireItem.from_msg(msg)
        else:  # float lat/lon: store as int like PX4's double → int round trip
            glob = msg.frame in (_F_GLOBAL, _F_REL)
            item = WireItem(
                seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2,
                param3=msg.param3, param4=msg.param4,
                x=round(msg.x * 1e7) if glob else round(msg.x),
                y=round(msg.y * 1e7) if glob else round(msg.y),
                z=msg.z, mission_type=msg.mission_type,
            )  # fmt: skip
        verdict = parse_result(item, int_mode=self.int_mode)
        if verdict != mavlink.MAV_MISSION_ACCEPTED:
            self.host.statustext("IGN MISSION_ITEM: Invalid item", _CRIT)
            self._ack(self._partner, verdict)
            self._idle()
            return
        bad = (self._type == MISSION and item.command in _FENCE_OR_RALLY) or (
            self._type == FENCE and item.command in (5001, 5002) and int(item.param1 + 0.5) < 3
        )
        if bad:
            self._ack(self._partner, mavlink.MAV_MISSION_ERROR)
            self._idle()
            return
        self._crc = crc32_items_step(item, self._crc)
        self._buf.append(item)
        self.busy_s += self.timing.item_store_s
        if item.current:
            self._current_flag = item.seq
        self._seq = item.seq + 1
        if self._seq < self._count:
            self._request(now)
            return
        self._idle()
        self._store(self._type, self._buf, self._current_flag, self._crc)
        self._ack(self._partner, mavlink.MAV_MISSION_ACCEPTED, self._crc)

    def _store(self, mtype: int, items: list[WireItem], current_flag: int, crc: int) -> None:
        if items and crc == self.crcs[mtype] and len(items) == len(self.lists[mtype]):
            return  # unchanged: PX4 does not publish a new mission
        self.lists[mtype] = list(items)
        self.crcs[mtype] = crc
        self.host.list_replaced(mtype, self.lists[mtype], current_flag)

    def _on_item_float(self, msg: Any, now: float) -> None:
        self._on_item(msg, now, is_int=False)

    def _on_item_int(self, msg: Any, now: float) -> None:
        self._on_item(msg, now, is_int=True)

    def _on_ack(self, msg: Any, now: float) -> None:
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if sender != self._partner:
            return
        if self.state == _SENDLIST and msg.mission_type == self._type:
            self._last_recv = now
            self._idle()
        elif self.state == _GETLIST:
            if msg.type == mavlink.MAV_MISSION_UNSUPPORTED:
                self.int_mode = not self.int_mode  # the client wants the other encoding
                self._request(now)
            elif msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED:
                self._idle()

    def _on_request_list(self, msg: Any, now: float) -> None:
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.state == _SENDLIST and self._seq == len(self.lists[self._type]):
            self._idle()  # a finished download whose final ack was lost
        resumable = (
            self.state == _SENDLIST and msg.mission_type == self._type and sender == self._partner
        )
        if self.state != _IDLE and not resumable:
            self.host.statustext("Mission download request ignored, already active", 6)
            return
        if msg.mission_type not in self.lists:
            return
        self._last_recv = now
        self.state = _SENDLIST
        self._type = msg.mission_type
        self._seq = 0
        self._partner = sender
        self._last_sent = now
        self.send(
            MissionCount(
                sender[0], sender[1], len(self.lists[self._type]), self._type,
                opaque_id=self.crcs[self._type],
            )
        )  # fmt: skip

    def _on_request(self, msg: Any, now: float, *, is_int: bool) -> None:
        self.int_mode = is_int
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if sender != self._partner:
            self.host.statustext("WPM: REJ. CMD: partner id mismatch", _CRIT)
            return
        if self.state == _IDLE:
            return  # PX4 silently ignores requests outside a transfer
        if self.state != _SENDLIST:
            self.host.statustext("WPM: REJ. CMD: Busy", _CRIT)
            return
        if msg.mission_type != self._type:
            return
        self._last_recv = now
        count = len(self.lists[self._type])
        if msg.seq == self._seq and self._seq < count:
            self._seq += 1
        elif msg.seq != self._seq - 1:
            self._idle()
            self._ack(self._partner, mavlink.MAV_MISSION_ERROR)
            self.host.statustext("WPM: REJ. CMD: Req. WP was unexpected", _CRIT)
            return
        if msg.seq < count:
            self._send_item(msg.seq)
            self.busy_s += self.timing.item_send_s

    def _on_request_float(self, msg: Any, now: float) -> None:
        self._on_request(msg, now, is_int=False)

    def _on_request_int(self, msg: Any, now: float) -> None:
        self._on_request(msg, now, is_int=True)

    def _on_clear_all(self, msg: Any, now: float) -> None:
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.state != _IDLE:
            self.host.statustext("WPM: IGN CLEAR CMD: Busy", _CRIT)
            return
        self._last_recv = now
        self._type = msg.mission_type if msg.mission_type in self.lists else MISSION
        types = [MISSION, FENCE, RALLY] if msg.mission_type == ALL_TYPES else [self._type]
        for t in types:
            if self.lists[t]:
                self.lists[t] = []
                self.crcs[t] = 0
                self.host.list_replaced(t, [], -1)
        self._ack(sender, mavlink.MAV_MISSION_ACCEPTED)

    def _on_set_current(self, msg: Any, now: float) -> None:
        if self.state != _IDLE:
            self.host.statustext("WPM: IGN WP CURR CMD: Busy", _CRIT)
            return
        self._last_recv = now
        if msg.seq < len(self.lists[MISSION]):
            self.host.set_current(msg.seq)
        else:
            self.host.statustext("WPM: WP CURR CMD: Not in list", _CRIT)


def crc32_items_step(item: WireItem, crc: int) -> int:
    """One step of :func:`crc32_items`."""
    raw = struct.pack(
        "<BHB4fiif",
        item.frame & 0xFF, item.command & 0xFFFF, item.autocontinue & 0xFF,
        item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
    )  # fmt: skip
    return _crc32part(raw, crc)


_HANDLERS: dict[str, Callable[[MissionManager, Any, float], None]] = {
    "MISSION_COUNT": MissionManager._on_count,
    "MISSION_ITEM": MissionManager._on_item_float,
    "MISSION_ITEM_INT": MissionManager._on_item_int,
    "MISSION_ACK": MissionManager._on_ack,
    "MISSION_REQUEST_LIST": MissionManager._on_request_list,
    "MISSION_REQUEST": MissionManager._on_request_float,
    "MISSION_REQUEST_INT": MissionManager._on_request_int,
    "MISSION_CLEAR_ALL": MissionManager._on_clear_all,
    "MISSION_SET_CURRENT": MissionManager._on_set_current,
}
