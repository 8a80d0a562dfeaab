"""One scripted MAVSDK session, run against any vehicle, recording what a client sees.

The simulated vehicle (:mod:`sim.px4`) stands in for PX4 in most tests, so it must be
indistinguishable from PX4 for everything the drone link uses. :func:`observe` drives
a vehicle through the same session every time — boot, fence, a first upload with a
start sent at once, a short sweep-like flight with in-flight replacements under each
of PX4's index rules, a mission PX4 accepts and then finds infeasible, a refused item,
a 400-item round trip, return and landing — and returns a :class:`Observations`
record of what came back over MAVLink. :func:`compare` puts two records side by side
(:class:`Row`), so the simulated vehicle can be diffed against real PX4 SITL
(``coglance sim fidelity``).

Observables are of three kinds (:class:`Kind`): ``EXACT`` values that must be equal
(results, reported indices, the mission checksum, statustexts), ``TIMING`` wall-clock
durations that must agree within a factor (``timing_factor``, 2 by default), and
``INFO`` values printed but not compared (they depend on the machine or the build).

The session runs on the wall clock of the client: a vehicle simulated ``speed`` times
faster than real time (PX4's ``PX4_SIM_SPEED_FACTOR``, :class:`sim.px4.VehicleConfig`
``speedup``) flies the same mission in ``1/speed`` of the time; flight phases wait on
what the vehicle reports, never on fixed sleeps, except the short settling waits after
a replacement, which are scaled by ``1/speed``.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import json
import math
import re
import statistics
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

from coglance.errors import LinkError, LinkTimeout

__all__ = [
    "Kind",
    "Observation",
    "Observations",
    "Row",
    "SideBySide",
    "compare",
    "observe",
    "render",
    "side_by_side",
]

T = TypeVar("T")


class Kind(enum.Enum):
    """How an observable is compared."""

    EXACT = "exact"
    TIMING = "timing"
    INFO = "info"


@dataclass(frozen=True, kw_only=True)
class Observation:
    """One observable: its name, what was seen (JSON-able), how it is compared."""

    name: str
    value: Any
    kind: Kind = Kind.EXACT
    note: str = ""


@dataclass(kw_only=True)
class Observations:
    """Everything one session saw, in order."""

    vehicle: str
    items: list[Observation] = field(default_factory=list)

    def add(self, name: str, value: Any, kind: Kind = Kind.EXACT, note: str = "") -> None:
        self.items.append(Observation(name=name, value=value, kind=kind, note=note))

    def get(self, name: str) -> Observation | None:
        return next((o for o in self.items if o.name == name), None)

    def to_json(self) -> dict[str, Any]:
        return {
            "vehicle": self.vehicle,
            "observations": [
                {"name": o.name, "value": o.value, "kind": o.kind.value, "note": o.note}
                for o in self.items
            ],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Observations:
        obs = cls(vehicle=str(data["vehicle"]))
        for o in data["observations"]:
            obs.add(o["name"], o["value"], Kind(o["kind"]), o.get("note", ""))
        return obs


@dataclass(frozen=True, kw_only=True)
class Row:
    """One line of a side-by-side comparison."""

    name: str
    kind: Kind
    a: Any
    b: Any
    same: bool


def compare(a: Observations, b: Observations, *, timing_factor: float = 2.0) -> list[Row]:
    """Rows for every observable either record has (in ``a``'s order, then ``b``'s).

    ``EXACT`` rows are the same when the values are equal, ``TIMING`` rows when both are
    positive and within ``timing_factor`` of each other, ``INFO`` rows always.
    """
    names = [o.name for o in a.items] + [o.name for o in b.items if a.get(o.name) is None]
    rows = []
    for name in names:
        oa, ob = a.get(name), b.get(name)
        kind = (oa or ob).kind  # type: ignore[union-attr]
        va = None if oa is None else oa.value
        vb = None if ob is None else ob.value
        if oa is None or ob is None:
            same = kind is Kind.INFO
        elif kind is Kind.TIMING:
            same = (
                isinstance(va, int | float)
                and isinstance(vb, int | float)
                and va > 0
                and vb > 0
                and max(va, vb) / min(va, vb) <= timing_factor
            )
        elif kind is Kind.INFO:
            same = True
        else:
            same = va == vb
        rows.append(Row(name=name, kind=kind, a=va, b=vb, same=same))
    return rows


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3f}"
    text = json.dumps(v) if not isinstance(v, str) else v
    return text if len(text) <= 60 else text[:57] + "..."


def render(rows: Sequence[Row], a_name: str, b_name: str) -> str:
    """A plain-text table of :func:`compare` rows; differences marked ``DIFF``."""
    w = max([len(r.name) for r in rows] + [10])
    head = f"{'observable':<{w}}  {'kind':<6}  {a_name:<40}  {b_name:<40}  verdict"
    lines = [head, "-" * len(head)]
    for r in rows:
        verdict = "same" if r.same else "DIFF"
        if r.kind is Kind.INFO:
            verdict = "(info)"
        lines.append(
            f"{r.name:<{w}}  {r.kind.value:<6}  {_cell(r.a):<40}  {_cell(r.b):<40}  {verdict}"
        )
    return "\n".join(lines)


# -------------------------------------------------------------------------------------
# the session

_DIGITS = re.compile(r"-?\d+(?:\.\d+)?")
#: PX4's statustexts that a mission client reacts to or shows an operator; the session
#: records which of them each vehicle sent (PX4 sends many others: sensor and logger
#: notes that depend on the build and the machine).
MISSION_TEXTS = (
    "Armed by mission start",
    "Takeoff detected",
    "Executing Mission",
    "Climb to N meters above home",
    "Mission finished, loitering",
    "Returning to launch",
    "RTL: start return at N m (N m above destination)",
    "RTL: land at destination",
    "Landing detected",
    "Disarmed by landing",
    "Mission start denied! No valid mission",
    "Geofence violation for waypoint N",
)
#: Vehicle seconds the vehicle holds at the item a replacement is made on, so that the
#: index it flies is the same for every vehicle and speed while the uploads run.
HOLD_S = 40.0


def normalize_text(text: str) -> str:
    """A statustext with its numbers replaced by ``N`` and PX4's tab suffix dropped."""
    return _DIGITS.sub("N", text.strip().rstrip("\t").strip())


@dataclass
class _Seen:
    """What the raw-message watchers collected (event-loop thread only)."""

    t0: float = field(default_factory=time.monotonic)
    currents: list[tuple[float, int, int, int, int]] = field(default_factory=list)
    reached: list[tuple[float, int]] = field(default_factory=list)
    acks: list[tuple[float, int, int, int]] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    chunks: dict[int, list[str]] = field(default_factory=dict)
    heartbeat: dict[str, Any] | None = None
    system_id: int | None = None

    def current(self) -> tuple[float, int, int, int, int] | None:
        return self.currents[-1] if self.currents else None

    def currents_since(self, t: float, *, mission_id: int | None = None) -> list[int]:
        """Reported current indices since ``t`` (of mission ``mission_id`` only, when
        given), repeats folded."""
        out: list[int] = []
        for when, seq, _total, _state, mid in self.currents:
            if mission_id is not None and mid != mission_id:
                continue
            if when >= t and (not out or out[-1] != seq):
                out.append(seq)
        return out

    def texts_since(self, t: float) -> list[str]:
        return [normalize_text(x) for when, x in self.texts if when >= t]


async def _until(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise LinkTimeout(f"fidelity session: no {what} within {timeout_s:g} s")
        await asyncio.sleep(0.01)


async def _bounded(aw: Awaitable[T], timeout_s: float, what: str) -> T:
    try:
        return await asyncio.wait_for(aw, timeout_s)
    except TimeoutError as exc:
        raise LinkTimeout(f"fidelity session: {what} took over {timeout_s:g} s") from exc


@dataclass(frozen=True, kw_only=True)
class _Geo:
    """Positions around home as MISSION_ITEM_INT x/y."""

    lat0: float
    lon0: float

    def xy(self, east_m: float, north_m: float) -> tuple[int, int]:
        lat = self.lat0 + north_m / 111_320.0
        lon = self.lon0 + east_m / (111_320.0 * math.cos(math.radians(self.lat0)))
        return round(lat * 1e7), round(lon * 1e7)


class _Session:
    def __init__(
        self, url: str, *, speed: float, name: str, origin: tuple[float, float] | None
    ) -> None:
        self.url = url
        self.speed = speed
        self.origin = origin
        self.obs = Observations(vehicle=name)
        self.seen = _Seen()
        self._tasks: list[asyncio.Task[None]] = []

    # -- plumbing --------------------------------------------------------------------
    async def connect(self) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self.sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await self.sdk.add_any_connection(self.url)
        system = await self.sdk.first_autopilot(timeout_s=30.0)
        if system is None:
            self.sdk.destroy()
            raise LinkTimeout(f"fidelity session: no autopilot on {self.url} within 30 s")
        self.system = system
        self.mission = MissionRawAsync(system)
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.direct = MavlinkDirectAsync(system)
        for name in (
            "HEARTBEAT",
            "MISSION_CURRENT",
            "MISSION_ITEM_REACHED",
            "MISSION_ACK",
            "STATUSTEXT",
        ):
            self._tasks.append(asyncio.create_task(self._watch(name)))

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        with contextlib.suppress(Exception):
            self.sdk.destroy()

    async def _watch(self, name: str) -> None:
        async for msg in self.direct.subscribe_message(name):
            f = json.loads(msg.fields_json)
            now = time.monotonic()
            s = self.seen
            if name == "HEARTBEAT" and int(f.get("autopilot", 0)) != 8:
                s.heartbeat = f
                s.system_id = s.system_id or int(getattr(msg, "system_id", 1) or 1)
            elif name == "MISSION_CURRENT":
                s.currents.append(
                    (
                        now,
                        int(f.get("seq", 0)),
                        int(f.get("total", 0)),
                        int(f.get("mission_state", 0)),
                        int(f.get("mission_id", 0)),
                    )
                )
            elif name == "MISSION_ITEM_REACHED":
                s.reached.append((now, int(f.get("seq", -1))))
            elif name == "MISSION_ACK":
                s.acks.append(
                    (now, int(f.get("type", 0)), int(f.get("mission_type", 0)),
                     int(f.get("opaque_id", 0)))
                )  # fmt: skip
            elif name == "STATUSTEXT":
                text, chunk = str(f.get("text", "")), int(f.get("id", 0) or 0)
                if chunk:  # MAVLink 2 long text: 50-byte chunks sharing an id
                    s.chunks.setdefault(chunk, []).append(text)
                    if len(text.encode()) >= 50:
                        continue
                    text = "".join(s.chunks.pop(chunk))
                s.texts.append((now, text))

    def scaled(self, sim_s: float) -> float:
        """Wall seconds for ``sim_s`` of vehicle time."""
        return sim_s / self.speed

    async def command(self, command: int, params: Sequence[float]) -> int:
        """COMMAND_LONG; the COMMAND_ACK result (MAV_RESULT)."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        sysid = self.seen.system_id or 1
        fields: dict[str, Any] = {"target_system": sysid, "target_component": 1, "command": command}
        for i, v in enumerate(list(params) + [0.0] * (7 - len(params)), start=1):
            fields[f"param{i}"] = float(v) if math.isfinite(v) else None
        msg = MavlinkMessage(
            message_name="COMMAND_LONG",
            target_system_id=sysid,
            target_component_id=1,
            fields_json=json.dumps(fields),
        )
        ack = await _bounded(self.direct.send_command(msg), 5.0, f"command {command}")
        return int(json.loads(ack.fields_json).get("result", -1))

    async def send(self, name: str, fields: dict[str, Any]) -> None:
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        sysid = self.seen.system_id or 1
        await self.direct.send_message(
            MavlinkMessage(
                message_name=name,
                target_system_id=sysid,
                target_component_id=1,
                fields_json=json.dumps({"target_system": sysid, "target_component": 1, **fields}),
            )
        )

    def item(
        self,
        command: int,
        east_m: float = 0.0,
        north_m: float = 0.0,
        alt_m: float = 10.0,
        *,
        p1: float = 0.0,
        p2: float = 1.0,
        p4: float = math.nan,
        current: bool = False,
        frame: int = 6,
        mission_type: int = 0,
    ) -> Any:
        from mavsdk.plugins.mission_raw import MissionItem

        x, y = self.geo.xy(east_m, north_m) if frame != 2 else (0, 0)
        return MissionItem(
            0, frame, command, int(current), 1, p1, p2, 0.0, p4, x, y, alt_m, mission_type
        )

    @staticmethod
    def numbered(items: list[Any]) -> list[Any]:
        for k, it in enumerate(items):
            it.seq = k
        return items

    async def upload(self, items: list[Any]) -> tuple[str, float, int]:
        """Upload; (result name, seconds until the ack, the ack's checksum)."""
        from mavsdk.plugins.mission_raw import MissionRawError

        t0 = time.monotonic()
        try:
            await _bounded(self.mission.upload_mission(self.numbered(items)), 30.0, "upload")
            result = "SUCCESS"
        except MissionRawError as exc:
            result = str(exc).split(":")[0].strip().split()[0].rstrip(";")
        dt = time.monotonic() - t0
        await asyncio.sleep(0.05)  # the watcher may lag MAVSDK's result
        acks = [a for a in self.seen.acks if a[0] >= t0 and a[2] == 0]
        crc = acks[-1][3] if acks and acks[-1][1] == 0 else 0
        return result, dt, crc

    async def wait_mission(self, crc: int, states: set[int], timeout_s: float) -> float:
        """Wall seconds until MISSION_CURRENT shows mission ``crc`` in one of ``states``."""
        t0 = time.monotonic()

        def shown() -> bool:
            c = self.seen.current()
            return c is not None and c[4] == crc and c[3] in states

        await _until(shown, timeout_s, f"MISSION_CURRENT of mission {crc:#x} in {states}")
        return time.monotonic() - t0

    async def settle(self, sim_s: float = 2.0) -> None:
        await asyncio.sleep(max(self.scaled(sim_s), 0.6))

    # -- the script ------------------------------------------------------------------
    async def run(self) -> Observations:
        obs, seen = self.obs, self.seen
        t_connect = time.monotonic()
        await self.connect()
        await _until(lambda: seen.heartbeat is not None, 10.0, "heartbeat")
        async for h in self.telemetry.subscribe_health():
            if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
                break
        obs.add("connect to healthy, s", round(time.monotonic() - t_connect, 2), Kind.INFO)
        await asyncio.sleep(1.2)  # a heartbeat sent after the vehicle is ready
        hb = seen.heartbeat or {}
        obs.add(
            "heartbeat when ready (type, autopilot, base_mode, custom_mode, status, version)",
            [int(hb.get(k, -1)) for k in (
                "type", "autopilot", "base_mode", "custom_mode", "system_status",
                "mavlink_version",
            )],
        )  # fmt: skip
        home = None
        async for hp in self.telemetry.subscribe_home():
            if math.isfinite(hp.latitude_deg):
                home = hp
                break
        assert home is not None
        lat0, lon0 = self.origin or (home.latitude_deg, home.longitude_deg)
        self.geo = _Geo(lat0=lat0, lon0=lon0)
        await self.fence()
        await self.first_upload_and_flight()
        await self.refusals()
        await self.round_trip()
        await self.return_home()
        return obs

    async def fence(self) -> None:
        from mavsdk.plugins.mission_raw import MissionRawError

        corners = [(-150.0, -150.0), (150.0, -150.0), (150.0, 150.0), (-150.0, 150.0)]
        items = self.numbered(
            [self.item(5001, e, n, 0.0, p1=4.0, frame=5, mission_type=1) for e, n in corners]
        )
        try:
            await _bounded(self.mission.upload_geofence(items), 20.0, "fence upload")
            result = "SUCCESS"
        except MissionRawError as exc:
            result = str(exc).split(":")[0].strip().split()[0].rstrip(";")
        self.obs.add("fence upload (4-vertex inclusion polygon)", result)

    def sweep_mission(
        self, shift_m: float = 0.0, *, flag: int | None = None, hold_at: int | None = None
    ) -> list[Any]:
        """Takeoff, then two stops of ROI + 3 waypoints + ROI_NONE (11 items: position
        items 0, 2-4, 7-9; DO items 1, 5, 6, 10); waypoints hold 1 s, ``hold_at``
        :data:`HOLD_S`."""
        it = self.item
        items = [it(22, 0.0, 0.0, 10.0, p2=0.0)]
        for cx, cy in ((25.0, 0.0), (25.0, 30.0)):
            items.append(it(195, cx + shift_m, cy, 0.0))
            for de, dn in ((-8.0, 0.0), (0.0, -8.0), (8.0, 0.0)):
                yaw = (math.degrees(math.atan2(-de, -dn)) + 360.0) % 360.0
                items.append(it(16, cx + de + shift_m, cy + dn, 10.0, p1=1.0, p4=yaw))
            items.append(it(197, frame=2, alt_m=0.0))
        if hold_at is not None:
            items[hold_at].param1 = HOLD_S
        if flag is not None:
            items[flag].current = 1
        return items

    async def upload_unflagged(self, items: list[Any]) -> tuple[str, float, int]:
        """Upload with no item flagged current (MAVSDK's ``mission_raw`` insists on one)
        through the project's protocol client over ``mavlink_direct``."""
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        from coglance.fleet.mavlink_mission import MissionItem
        from coglance.fleet.mission_transfer import TransferOutcome, Uploader

        sysid = self.seen.system_id or 1
        wire = [MissionItem.from_wire(it) for it in self.numbered(items)]
        up = Uploader(items=wire, target=(sysid, 1))
        plugin = self.direct._plugin

        def send(outs: list[Any]) -> None:
            for out in outs:
                plugin.send_message(
                    MavlinkMessage(
                        message_name=out.name, target_system_id=sysid, target_component_id=1,
                        fields_json=json.dumps(out.fields),
                    )
                )  # fmt: skip

        def on_msg(msg: Any, _user: Any = None) -> None:
            send(up.on_message(msg.message_name, json.loads(msg.fields_json), time.monotonic()))

        names = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
        handles = [plugin.subscribe_message(n, on_msg) for n in names]
        t0 = time.monotonic()
        try:
            send(up.start(t0))
            while not up.done and time.monotonic() - t0 < 30.0:
                await asyncio.sleep(0.005)
                send(up.on_tick(time.monotonic()))
        finally:
            for h in handles:
                plugin.unsubscribe_message(h)
        result = {TransferOutcome.ACCEPTED: "SUCCESS"}.get(up.outcome, up.outcome.value.upper())
        return result, time.monotonic() - t0, up.opaque_id

    async def first_upload_and_flight(self) -> None:
        obs, seen = self.obs, self.seen
        items = self.sweep_mission(flag=0, hold_at=4)
        t_text = time.monotonic()
        result, _dt, crc = await self.upload(items)
        start_now = await self.command(300, [0.0, 0.0])
        obs.add("first upload after boot", result)
        obs.add("MISSION_START right after the first upload's ack (MAV_RESULT)", start_now)
        valid_s = await self.wait_mission(crc, {2, 3}, 10.0)
        obs.add("ack to MISSION_CURRENT showing the mission valid, s", round(valid_s, 2),
                Kind.INFO, "PX4 SITL: 0.07-0.24 s at 5x, 0.78 s at 1x")  # fmt: skip
        c = seen.current()
        obs.add("MISSION_CURRENT mission_id equals the ack's opaque_id", c is not None and
                c[4] == crc and crc != 0)  # fmt: skip
        obs.add("mission checksum of the session's first mission", crc)
        obs.add("MISSION_CURRENT (seq, total, state) before the start",
                None if c is None else [c[1], c[2], c[3]])  # fmt: skip
        t_fly = time.monotonic()
        started = await self.command(300, [0.0, 0.0])
        obs.add("MISSION_START once valid (MAV_RESULT)", started)
        # fly to the first stop's last viewpoint (item 4, held), then replace in flight
        await _until(lambda: (c := seen.current()) is not None and c[1] == 4 and
                     any(s == 3 for t, s in seen.reached if t >= t_fly),
                     self.scaled(120.0) + 20.0, "item 4 current after 3 reached")  # fmt: skip
        obs.add("MISSION_CURRENT sequence while flying to item 4", seen.currents_since(t_fly))
        obs.add("MISSION_ITEM_REACHED sequence to item 3",
                _fold([s for t, s in seen.reached if t >= t_fly]))  # fmt: skip
        t_end = await self.replacements()
        await _until(lambda: (c := seen.current()) is not None and c[3] == 5,
                     self.scaled(180.0) + 30.0, "mission complete")  # fmt: skip
        obs.add("MISSION_CURRENT sequence from item 9 to the end", seen.currents_since(t_end))
        ends = [s for t, s in seen.reached if t >= t_end]
        obs.add("after item 9: the last item (10) reported reached, and last",
                bool(ends) and ends[-1] == 10)  # fmt: skip
        c = seen.current()
        obs.add("MISSION_CURRENT (seq, total, state) at the end",
                None if c is None else [c[1], c[2], c[3]])  # fmt: skip
        with contextlib.suppress(LinkTimeout):  # the text may trail the state
            await _until(lambda: "Mission finished, loitering" in seen.texts_since(t_end),
                         3.0, "mission finished text")  # fmt: skip
        mode = await _bounded(self._first(self.telemetry.subscribe_flight_mode()), 5.0, "mode")
        obs.add("flight mode after the mission", mode.name)
        texts = seen.texts_since(t_text)
        obs.add("mission statustexts seen (in order, first of each)",
                _firsts([x for x in texts if x in MISSION_TEXTS]))  # fmt: skip
        obs.add("other statustexts during the flight", sorted(set(texts) - set(MISSION_TEXTS)),
                Kind.INFO)  # fmt: skip

    @staticmethod
    async def _first(gen: Any) -> Any:
        async for x in gen:
            return x
        return None  # pragma: no cover

    async def replacements(self) -> float:
        """In flight, holding at item 4: one replacement under each of PX4's index
        rules, each holding at the item it should continue at; then two
        ``MISSION_SET_CURRENT``. Returns when the last one was sent."""
        obs, seen = self.obs, self.seen

        async def first_after(t0: float, crc: int = 0) -> int | None:
            # the new mission's first report: PX4 may still report the old one's
            # index once between its ack and the switch
            await self.settle()
            after = seen.currents_since(t0, mission_id=crc or None)
            return after[0] if after else None

        async def replace(label: str, items: list[Any], *, flagged: bool = True) -> None:
            t0 = time.monotonic()
            upload = self.upload if flagged else self.upload_unflagged
            result, _dt, crc = await upload(items)
            first = await first_after(t0, crc)
            c = seen.current()
            obs.add(f"{label}: result, first index reported, mission state",
                    [result, first, None if c is None else c[3]])  # fmt: skip

        last = seen.reached[-1][1] if seen.reached else None
        t_first = time.monotonic()
        await replace("replace at item 4, none flagged", self.sweep_mission(1.0, hold_at=4),
                      flagged=False)  # fmt: skip
        # PX4 repeats the last MISSION_ITEM_REACHED only 10 times at its slow rate, so
        # whether a repeat comes after the replacement depends on when item 3 was reached
        obs.add("the last item reached (3) is still reported after that replacement",
                last in [s for t, s in seen.reached if t >= t_first], Kind.INFO,
                "PX4 repeats the last reached item 10 times, then stops")  # fmt: skip
        await replace("replace, position item 8 flagged", self.sweep_mission(2.0, flag=8,
                      hold_at=8))  # fmt: skip
        await replace("the same items again, item 3 flagged",
                      self.sweep_mission(2.0, flag=3, hold_at=8))  # fmt: skip
        await replace("replace, DO item 5 (ROI_NONE) flagged",
                      self.sweep_mission(3.0, flag=5, hold_at=7))  # fmt: skip
        t0 = time.monotonic()
        await self.send("MISSION_SET_CURRENT", {"seq": 1})
        await self.settle()
        # PX4 runs the DO item within a navigator cycle; whether a MISSION_CURRENT shows
        # it first depends on timing (seen both ways), the position item after it comes
        after = seen.currents_since(t0)
        obs.add("MISSION_SET_CURRENT to DO item 1 (ROI): then position item 2 current",
                bool(after) and after[-1] == 2 and set(after) <= {1, 2})  # fmt: skip
        obs.add("MISSION_SET_CURRENT to DO item 1 (ROI): DO item 1 reported reached",
                1 in [s for t, s in seen.reached if t >= t0])  # fmt: skip
        t0 = time.monotonic()
        await self.send("MISSION_SET_CURRENT", {"seq": 9})
        obs.add("MISSION_SET_CURRENT to position item 9: first index reported",
                await first_after(t0))  # fmt: skip
        return t0

    async def refusals(self) -> None:
        obs, seen = self.obs, self.seen
        # accepted, then infeasible: a waypoint outside the fence
        items = [
            self.item(16, 10.0, 0.0, current=True), self.item(16, 400.0, 0.0),
            self.item(16, 0.0, 10.0),
        ]  # fmt: skip
        t0 = time.monotonic()
        result, _dt, crc = await self.upload(items)
        obs.add("upload with waypoint 2 outside the fence", result)
        with contextlib.suppress(LinkTimeout):
            await self.wait_mission(crc, {1}, 5.0)
        with contextlib.suppress(LinkTimeout):  # the text and the state come apart
            await _until(lambda: any("eofence" in x for x in seen.texts_since(t0)), 3.0,
                         "geofence text")  # fmt: skip
        c = seen.current()
        obs.add("after it: MISSION_CURRENT (total, state)", None if c is None else [c[2], c[3]])
        obs.add("after it: statustexts", [x for x in seen.texts_since(t0) if "eofence" in x])
        obs.add("MISSION_START of it (MAV_RESULT)", await self.command(300, [0.0, 0.0]))
        # refused at upload: CONDITION_YAW
        items = [
            self.item(16, 10.0, 0.0, current=True),
            self.item(115, frame=2, alt_m=0.0, p1=90.0),
        ]
        result, _dt, _crc = await self.upload(items)
        obs.add("upload with a CONDITION_YAW item", result)
        stored = await _bounded(self.mission.download_mission(), 20.0, "download")
        obs.add("items stored after that refusal", len(stored))

    async def round_trip(self) -> None:
        obs = self.obs
        ups, downs, results = [], [], []
        for rep in range(3):  # medians: PX4's own times vary by 2-3x between tries
            items = [
                self.item(16, 2.0 * (k % 20), 2.0 * (k // 20), 10.0 + (k % 7) + rep, p1=0.5,
                          p4=float((k * 45) % 360), current=k == 0)
                for k in range(400)
            ]  # fmt: skip
            result, dt, _crc = await self.upload(items)
            t0 = time.monotonic()
            stored = await _bounded(self.mission.download_mission(), 30.0, "download")
            downs.append(time.monotonic() - t0)
            ups.append(dt)
            results.append(result)
        obs.add("400-item uploads", results)
        obs.add("400-item upload, median of 3, s", round(statistics.median(ups), 3), Kind.TIMING)
        obs.add("400-item download, median of 3, s", round(statistics.median(downs), 3),
                Kind.TIMING)  # fmt: skip
        same = len(stored) == 400 and all(
            (s.command, s.x, s.y) == (i.command, i.x, i.y) and abs(s.z - i.z) < 1e-3
            for s, i in zip(stored, items, strict=True)
        )
        obs.add("400 items read back equal (command, x, y, z)", same)

    async def return_home(self) -> None:
        obs, seen = self.obs, self.seen
        t0 = time.monotonic()
        result = await self.command(20, [])
        obs.add("RTL (MAV_RESULT)", result)
        await _until(
            lambda: any("Disarmed by landing" in x for x in seen.texts_since(t0)),
            self.scaled(240.0) + 30.0,
            "disarm after the return",
        )
        texts = seen.texts_since(t0)
        obs.add("statustexts of the return (in order, first of each)",
                _firsts([x for x in texts if x in MISSION_TEXTS]))  # fmt: skip
        obs.add("other statustexts of the return", sorted(set(texts) - set(MISSION_TEXTS)),
                Kind.INFO)  # fmt: skip


def _fold(seq: Sequence[int]) -> list[int]:
    out: list[int] = []
    for s in seq:
        if not out or out[-1] != s:
            out.append(s)
    return out


def _firsts(seq: Sequence[str]) -> list[str]:
    out: list[str] = []
    for s in seq:
        if s not in out:
            out.append(s)
    return out


async def observe(
    url: str,
    *,
    speed: float = 1.0,
    name: str = "vehicle",
    origin: tuple[float, float] | None = None,
) -> Observations:
    """Run the session against the vehicle at ``url`` (a MAVSDK connection URL).

    ``speed``: how many times faster than real time the vehicle runs (settling waits
    are scaled by it). ``origin`` (latitude, longitude in degrees): where the session's
    items are laid out from; give two vehicles the same one so that their items, and
    so their mission checksums, are identical (default: the vehicle's home, which PX4
    takes from a noisy GPS). The vehicle must be freshly started (no mission, no fence)
    on the ground, within 100 m of ``origin``. Raises
    :class:`~coglance.errors.LinkError` when the vehicle does not answer or the script
    cannot go on.
    """
    session = _Session(url, speed=speed, name=name, origin=origin)
    try:
        return await session.run()
    except (AssertionError, KeyError, ValueError) as exc:
        raise LinkError(f"fidelity session against {name} failed: {exc!r}") from exc
    finally:
        await session.close()


@dataclass(frozen=True, kw_only=True)
class SideBySide:
    """The session run against PX4 and against the simulated vehicle."""

    px4: Observations
    sim: Observations
    rows: list[Row]
    speed: float

    @property
    def differences(self) -> list[Row]:
        return [r for r in self.rows if not r.same]


def side_by_side(
    px4_url: str,
    *,
    speed: float,
    home: tuple[float, float, float],
    timing_factor: float = 2.0,
) -> SideBySide:
    """Run :func:`observe` against the PX4 at ``px4_url`` (running ``speed`` times real
    time, booted at ``home``: latitude, longitude, altitude AMSL), then against a
    simulated vehicle started here at the same home and speed, and compare."""
    from coglance.sim.px4 import SimulatedPX4

    origin = (home[0], home[1])
    px4 = asyncio.run(observe(px4_url, speed=speed, name="px4", origin=origin))
    vehicle, url = SimulatedPX4.on_loopback(
        home_lat_deg=home[0], home_lon_deg=home[1], home_alt_amsl_m=home[2], speedup=speed
    )
    try:
        sim = asyncio.run(observe(url, speed=speed, name="sim", origin=origin))
    finally:
        vehicle.stop()
    rows = compare(px4, sim, timing_factor=timing_factor)
    return SideBySide(px4=px4, sim=sim, rows=rows, speed=speed)
