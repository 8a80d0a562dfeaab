"""A loss-tolerant client for the MAVLink mission protocol (pure state machines).

MAVSDK's ``mission_raw`` gives up on an item after five tries and leaves retransmission
to the autopilot, which PX4 does every ~0.3 s: on a link losing one datagram in five a
400-item upload then fails nearly every time. :class:`Uploader` and :class:`Downloader`
speak the same protocol (``MISSION_COUNT``/``MISSION_REQUEST_INT``/``MISSION_ITEM_INT``/
``MISSION_ACK``, and ``MISSION_REQUEST_LIST`` for downloads) with PX4's receiver rules
in mind, and retransmit on their own:

* the retransmission interval follows the measured round trip (4 × smoothed RTT,
  within ``[min_retry_s, max_retry_s]``), so a lost datagram costs milliseconds on a
  fast link and nothing is sent early on a slow radio;
* uploads answer PX4's legacy ``MISSION_REQUEST`` with ``MISSION_ITEM_INT`` (PX4 then
  switches to int mode) and, after a silence, send the expected item *and the next
  ones* (PX4 takes whichever it is waiting for and ignores the others), because a lost
  request and a lost item look the same from here;
* ``MISSION_COUNT`` is repeated only before the first request (later PX4 would answer
  "Busy"); a ``MAV_MISSION_ERROR`` that does not stop the transfer is tolerated;
* downloads re-request only the expected item (PX4 aborts on any other index) and
  restart from ``MISSION_REQUEST_LIST`` when PX4 aborts; the final ack is sent twice.

Nothing here touches a socket or a clock: callers feed decoded messages (name + fields,
as MAVSDK's ``mavlink_direct`` delivers them) with a monotonic time and send the
:class:`Outgoing` messages returned.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from coglance.fleet.mavlink_mission import MissionItem

__all__ = ["Downloader", "Outgoing", "TransferOutcome", "Uploader", "item_fields"]

ACCEPTED = 0
ERROR = 1
CANCELLED = 15
#: MISSION_ACK results that end a transfer for good (the item/list is refused).
REFUSALS = frozenset(range(2, 15))


@dataclass(frozen=True)
class Outgoing:
    """A MAVLink message to send: its name and its fields."""

    name: str
    fields: dict[str, Any]


class TransferOutcome(enum.Enum):
    RUNNING = "running"
    ACCEPTED = "accepted"
    REFUSED = "refused"
    STALLED = "stalled"


def item_fields(it: MissionItem, target: tuple[int, int]) -> dict[str, Any]:
    """``MISSION_ITEM_INT`` fields of an item (NaN params as ``None``)."""
    return {
        "target_system": target[0],
        "target_component": target[1],
        "seq": it.seq,
        "frame": it.frame,
        "command": it.command,
        "current": int(it.current),
        "autocontinue": int(it.autocontinue),
        "param1": it.param1,
        "param2": it.param2,
        "param3": it.param3,
        "param4": it.param4,
        "x": it.x,
        "y": it.y,
        "z": it.z,
        "mission_type": it.mission_type,
    }


def _opt(v: Any) -> float | None:
    if v is None:
        return None
    f = float(v)
    return None if math.isnan(f) else f


@dataclass
class _Clock:
    """Round-trip estimate (Jacobson/Karels) and the retransmission timer."""

    min_retry_s: float
    max_retry_s: float
    srtt: float | None = None
    rttvar: float = 0.0
    sent_at: float = 0.0
    progress_at: float = 0.0
    retries: int = 0

    @property
    def retry_s(self) -> float:
        base = self.max_retry_s / 4 if self.srtt is None else self.srtt + 4.0 * self.rttvar
        return min(self.max_retry_s, max(self.min_retry_s, base * (1.5 ** min(self.retries, 6))))

    def sample(self, rtt: float | None, now: float) -> None:
        """Progress at ``now``; ``rtt`` is a round trip to learn from, or ``None`` for
        an answer to a retransmission (Karn: its round trip is ambiguous)."""
        self.progress_at = now
        self.retries = 0
        if rtt is None:
            return
        rtt = max(0.0, rtt)
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt

    def due(self, now: float) -> bool:
        return now - self.sent_at >= self.retry_s


@dataclass
class Uploader:
    """Client side of a mission upload (go-back-N over PX4's stop-and-wait receiver).

    On each request the uploader keeps up to ``window`` items ahead in flight: PX4 takes
    the one it waits for, asks for the next — which is already on its way — and ignores
    items out of sequence, so a clean link moves ``window`` items per round trip and a
    lost item costs one re-request. A request repeating the last one (the vehicle
    still waits for it) or a silence longer than the retransmission timeout sends the
    window again from the requested item.

    Parameters
    ----------
    items
        The list to upload (``seq`` 0…n-1, all of one ``mission_type``).
    mission_type
        0 mission, 1 fence, 2 rally.
    target
        ``(system_id, component_id)`` of the autopilot.
    stall_s
        Give up when the vehicle made no progress for this long (PX4 drops a transfer
        after ~5 s of silence).
    """

    items: Sequence[MissionItem]
    mission_type: int = 0
    target: tuple[int, int] = (1, 1)
    min_retry_s: float = 0.003
    max_retry_s: float = 0.3
    stall_s: float = 5.0
    window: int = 4
    outcome: TransferOutcome = TransferOutcome.RUNNING
    result: int | None = None
    opaque_id: int = 0
    last_requested: int | None = None
    errors: int = 0
    sent: int = 0
    _clock: _Clock = field(init=False)
    _started: bool = False
    _error_at: float = -1.0
    _next: int = 0
    _sent_at: dict[int, float] = field(default_factory=dict)
    _resent: set[int] = field(default_factory=set)
    _base_at: float = 0.0

    def __post_init__(self) -> None:
        self._clock = _Clock(self.min_retry_s, self.max_retry_s)
        for i, it in enumerate(self.items):
            if it.seq != i or it.mission_type != self.mission_type:
                raise ValueError(f"item {i} has seq {it.seq} / type {it.mission_type}")

    @property
    def done(self) -> bool:
        return self.outcome is not TransferOutcome.RUNNING

    def _count(self) -> Outgoing:
        return Outgoing(
            "MISSION_COUNT",
            {
                "target_system": self.target[0],
                "target_component": self.target[1],
                "count": len(self.items),
                "mission_type": self.mission_type,
                "opaque_id": 0,
            },
        )

    def _fill(self, now: float) -> list[Outgoing]:
        """Send items from ``_next`` up to the window past the vehicle's position."""
        base = self.last_requested if self.last_requested is not None else 0
        end = min(len(self.items), base + self.window)
        out = []
        while self._next < end:
            seq = self._next
            if seq in self._sent_at:
                self._resent.add(seq)
            self._sent_at[seq] = now
            self.sent += 1
            out.append(Outgoing("MISSION_ITEM_INT", item_fields(self.items[seq], self.target)))
            self._next += 1
        if out:
            self._clock.sent_at = now
        return out

    def start(self, now: float) -> list[Outgoing]:
        self._started = True
        self._clock.sent_at = self._clock.progress_at = now
        self._sent_at[-1] = now
        return [self._count()]

    def on_message(self, name: str, f: dict[str, Any], now: float) -> list[Outgoing]:
        if self.done or int(f.get("mission_type", 0)) != self.mission_type:
            return []
        if name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(f.get("seq", -1))
            if not 0 <= seq < len(self.items):
                return []
            base = self.last_requested
            if base is None or seq > base:
                # Progress: the vehicle took everything before ``seq``.
                prev = seq - 1
                rtt = None if prev in self._resent else now - self._sent_at.get(prev, now)
                self._clock.sample(rtt, now)
                self.last_requested = seq
                self._base_at = now
                self._next = max(self._next, seq)
            elif seq == base and now - self._base_at > self._clock.retry_s:
                # The vehicle asks again for what it waits for: that item was lost.
                self._next = seq
                self._base_at = now
            else:
                return []  # stale, or a duplicate of a request already served
            return self._fill(now)
        if name == "MISSION_ACK":
            kind = int(f.get("type", ERROR))
            # The last request may be lost while the speculative last item got through:
            # an ACCEPTED after everything was sent is the end of this transfer.
            if kind == ACCEPTED and (self._next >= len(self.items) or not self.items):
                self.outcome = TransferOutcome.ACCEPTED
                self.result = ACCEPTED
                self.opaque_id = int(f.get("opaque_id", 0) or 0)
            elif kind in REFUSALS:
                self.outcome = TransferOutcome.REFUSED
                self.result = kind
            elif kind == ERROR:
                self.errors += 1  # e.g. "Busy" for a stale COUNT: PX4 may carry on
                self._error_at = now
                if self.last_requested is None:
                    # Busy before our transfer began (a download whose final ack was
                    # lost, say): cancel whatever it is doing and count again.
                    self._clock.progress_at = now
                    return [self._cancel(), self._count()]
        return []

    def _cancel(self) -> Outgoing:
        return Outgoing(
            "MISSION_ACK",
            {
                "target_system": self.target[0],
                "target_component": self.target[1],
                "type": CANCELLED,
                "mission_type": self.mission_type,
                "opaque_id": 0,
            },
        )

    def on_tick(self, now: float) -> list[Outgoing]:
        if self.done or not self._started:
            return []
        c = self._clock
        error_stop = self._error_at > c.progress_at and now - self._error_at > 0.5
        if now - c.progress_at > self.stall_s or error_stop:
            # Silence, or an error after which the vehicle stopped asking: it gave up.
            self.outcome = TransferOutcome.STALLED
            self.result = ERROR if self.errors else None
            return []
        if not c.due(now):
            return []
        c.retries += 1
        c.sent_at = now
        if self.last_requested is None:
            self._resent.add(-1)
            return [self._count()]
        self._next = self.last_requested  # go back: resend the window
        return self._fill(now)


@dataclass
class Downloader:
    """Client side of a mission download (see the module docstring)."""

    mission_type: int = 0
    target: tuple[int, int] = (1, 1)
    # Not too eager: a retried request overtaken by the next one makes PX4 abort.
    min_retry_s: float = 0.01
    max_retry_s: float = 0.3
    stall_s: float = 5.0
    outcome: TransferOutcome = TransferOutcome.RUNNING
    items: list[MissionItem] = field(default_factory=list)
    count: int | None = None
    opaque_id: int = 0
    restarts: int = 0
    restart_after: int = 8
    _clock: _Clock = field(init=False)
    _started: bool = False

    def __post_init__(self) -> None:
        self._clock = _Clock(self.min_retry_s, self.max_retry_s)

    @property
    def done(self) -> bool:
        return self.outcome is not TransferOutcome.RUNNING

    def _base(self) -> dict[str, Any]:
        return {
            "target_system": self.target[0],
            "target_component": self.target[1],
            "mission_type": self.mission_type,
        }

    def _list(self) -> Outgoing:
        return Outgoing("MISSION_REQUEST_LIST", self._base())

    def _request(self) -> Outgoing:
        return Outgoing("MISSION_REQUEST_INT", {**self._base(), "seq": len(self.items)})

    def _ack(self) -> list[Outgoing]:
        ack = Outgoing("MISSION_ACK", {**self._base(), "type": ACCEPTED, "opaque_id": 0})
        return [ack, ack]  # a lost final ack would keep PX4 busy for 5 s

    def start(self, now: float) -> list[Outgoing]:
        self._started = True
        self._clock.sent_at = self._clock.progress_at = now
        return [self._list()]

    def on_message(self, name: str, f: dict[str, Any], now: float) -> list[Outgoing]:
        if self.done or int(f.get("mission_type", 0)) != self.mission_type:
            return []
        if name == "MISSION_COUNT":
            if self.count is not None:
                return []  # a duplicate of the count we already follow
            self.count = int(f.get("count", 0))
            self.opaque_id = int(f.get("opaque_id", 0) or 0)
            self._clock.sample(self._rtt(now), now)
            self._clock.sent_at = now
            if self.count == 0:
                self.outcome = TransferOutcome.ACCEPTED
                return self._ack()
            return [self._request()]
        if name == "MISSION_ITEM_INT" and self.count is not None:
            if int(f.get("seq", -1)) != len(self.items):
                return []
            self.items.append(
                MissionItem(
                    seq=int(f["seq"]),
                    frame=int(f.get("frame", 0)),
                    command=int(f.get("command", 0)),
                    current=bool(f.get("current", 0)),
                    autocontinue=bool(f.get("autocontinue", 1)),
                    param1=_opt(f.get("param1")),
                    param2=_opt(f.get("param2")),
                    param3=_opt(f.get("param3")),
                    param4=_opt(f.get("param4")),
                    x=int(f.get("x", 0)),
                    y=int(f.get("y", 0)),
                    z=_opt(f.get("z")) or 0.0,
                    mission_type=self.mission_type,
                )
            )
            self._clock.sample(self._rtt(now), now)
            self._clock.sent_at = now
            if len(self.items) == self.count:
                self.outcome = TransferOutcome.ACCEPTED
                return self._ack()
            return [self._request()]
        if name == "MISSION_ACK" and int(f.get("type", 0)) != ACCEPTED and self.count is not None:
            # PX4 aborted the download (e.g. a stale request arrived): start over.
            return self._restart(now)
        return []

    def _rtt(self, now: float) -> float | None:
        return None if self._clock.retries else now - self._clock.sent_at

    def _restart(self, now: float) -> list[Outgoing]:
        self.restarts += 1
        self.items.clear()
        self.count = None
        self._clock.sent_at = now
        self._clock.retries = 0
        return [self._list()]

    def on_tick(self, now: float) -> list[Outgoing]:
        if self.done or not self._started:
            return []
        c = self._clock
        if now - c.progress_at > self.stall_s:
            self.outcome = TransferOutcome.STALLED
            return []
        if not c.due(now):
            return []
        c.sent_at = now
        c.retries += 1
        if self.count is not None and c.retries > self.restart_after:
            # PX4 drops a download on an unexpected request and then ignores requests
            # silently; if its error ack was lost we only see silence: start over.
            return self._restart(now)
        return [self._list() if self.count is None else self._request()]
