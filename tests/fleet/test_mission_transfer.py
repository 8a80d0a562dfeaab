"""The loss-tolerant mission-protocol client against the simulated PX4 mission manager.

No sockets: both state machines run in virtual time, connected by a seeded channel
that drops, duplicates and reorders real MAVLink 2 datagrams (pymavlink encodes and
parses every message, so single-precision and NaN handling are those of the wire).
"""

from __future__ import annotations

import heapq
import itertools
import math
import random
from dataclasses import dataclass, field
from typing import Any

import pytest

from coglance.fleet.mavlink_mission import MavCmd, MissionItem, compare_items, renumbered
from coglance.fleet.mission_transfer import Downloader, TransferOutcome, Uploader
from coglance.sim.px4_mission import MissionManager, WireItem, crc32_items, stored_form
from coglance.sim.px4_wire import mavlink, new_codec


@dataclass
class Host:
    current_seq: int = 0
    texts: list[str] = field(default_factory=list)
    replaced: int = 0

    def list_replaced(self, mission_type: int, items: list[WireItem], current_flag: int) -> None:
        self.replaced += 1

    def set_current(self, seq: int) -> None:
        self.current_seq = seq

    def statustext(self, text: str, severity: int) -> None:
        self.texts.append(text)


@dataclass
class Channel:
    """Virtual-time link between a client state machine and the vehicle's manager."""

    seed: int
    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.001
    host: Host = field(default_factory=Host)
    now: float = 0.0

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)
        self.q: list[tuple[float, int, bool, bytes]] = []
        self.last_due = {True: 0.0, False: 0.0}
        self.order = itertools.count()
        self.vehicle_codec = new_codec(1, 1)
        self.client_codec = new_codec(245, 190)
        self.manager = MissionManager(host=self.host, send=self._from_vehicle)

    def _put(self, data: bytes, to_client: bool) -> None:
        if self.rng.random() < self.drop:
            return
        copies = 2 if self.rng.random() < self.duplicate else 1
        for _ in range(copies):
            due = max(self.now + self.delay_s * (0.5 + self.rng.random()), self.last_due[to_client])
            self.last_due[to_client] = due  # a queue: jitter alone does not reorder
            if self.rng.random() < self.reorder:
                due += 0.004  # held back: later datagrams overtake it
            heapq.heappush(self.q, (due, next(self.order), to_client, data))

    def _from_vehicle(self, msg: Any) -> None:
        self._put(msg.pack(self.vehicle_codec), True)

    def _from_client(self, outs: list[Any]) -> None:
        for out in outs:
            cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{out.name}")]
            args = [out.fields.get(n, 0) for n in cls.fieldnames]
            args = [math.nan if a is None else a for a in args]
            self._put(cls(*args).pack(self.client_codec), False)

    def run(self, client: Uploader | Downloader, *, limit_s: float = 60.0) -> float:
        t0 = self.now
        self._from_client(client.start(self.now))
        while not client.done and self.now - t0 < limit_s:
            while self.q and self.q[0][0] <= self.now:
                _, _, to_client, data = heapq.heappop(self.q)
                if to_client:
                    for m in self.client_codec.parse_buffer(data) or []:
                        d = m.to_dict()
                        self._from_client(client.on_message(d.pop("mavpackettype"), d, self.now))
                else:
                    for m in self.vehicle_codec.parse_buffer(data) or []:
                        self.manager.handle(m, self.now)
            self.manager.tick(self.now)
            self._from_client(client.on_tick(self.now))
            self.now += 0.001
        # let stragglers arrive, as on a real link
        end = self.now + 0.05
        while self.q and self.q[0][0] <= end:
            _, _, to_client, data = heapq.heappop(self.q)
            if not to_client:
                for m in self.vehicle_codec.parse_buffer(data) or []:
                    self.manager.handle(m, self.q[0][0] if self.q else end)
        self.now = end
        return self.now - t0


def waypoints(n: int, *, z: float = 10.0) -> tuple[MissionItem, ...]:
    return renumbered(
        MissionItem(
            seq=0,
            frame=6,
            command=16,
            param1=1.0,
            param2=1.0,
            param4=None if i % 3 else 90.0,
            x=473977420 + 37 * i,
            y=85455940 - 11 * i,
            z=z + 0.25 * (i % 7),
        )
        for i in range(n)
    )


def as_items(wire: list[WireItem]) -> list[MissionItem]:
    return [MissionItem.from_wire(w) for w in wire]


def test_clean_upload_moves_several_items_per_round_trip_and_reports_the_checksum() -> None:
    ch = Channel(seed=0)
    items = waypoints(400)
    up = Uploader(items=items)
    took = ch.run(up)
    assert up.outcome is TransferOutcome.ACCEPTED and ch.host.replaced == 1
    stored = ch.manager.lists[0]
    assert compare_items(items, as_items(stored)) == []
    assert up.opaque_id == crc32_items(stored) != 0
    # 400 items, 2 ms round trips: stop-and-wait would take 0.8 s.
    assert took < 0.45
    # The first upload after boot was asked for with the legacy MISSION_REQUEST.
    assert ch.manager.int_mode


def test_download_returns_the_list_as_px4_stores_it() -> None:
    ch = Channel(seed=1)
    ch.run(Uploader(items=waypoints(50)))
    down = Downloader()
    ch.run(down)
    assert down.outcome is TransferOutcome.ACCEPTED and down.opaque_id == ch.manager.crcs[0]
    want = [stored_form(w) for w in ch.manager.lists[0]]
    assert compare_items(as_items(want), down.items, tol=0.0) == []
    assert ch.manager.state == "idle"  # the final ack arrived: PX4 is not left busy


@pytest.mark.slow
def test_400_items_up_and_down_through_20_percent_loss_20_seeds_of_20() -> None:
    for seed in range(20):
        ch = Channel(seed=seed, drop=0.2, duplicate=0.05, reorder=0.05)
        items = waypoints(400, z=10.0 + seed)
        up = Uploader(items=items)
        ch.run(up)
        assert up.outcome is TransferOutcome.ACCEPTED, (seed, up.result)
        down = Downloader()
        ch.run(down)
        assert down.outcome is TransferOutcome.ACCEPTED, seed
        assert compare_items(items, down.items) == [], seed


def test_an_unsupported_item_is_refused_naming_it_and_the_old_list_stays() -> None:
    ch = Channel(seed=2)
    ch.run(Uploader(items=waypoints(5)))
    before = list(ch.manager.lists[0])
    items = list(waypoints(6))
    items[4] = MissionItem(seq=4, frame=2, command=int(MavCmd.CONDITION_YAW), param1=90.0)
    up = Uploader(items=items)
    ch.run(up)
    assert up.outcome is TransferOutcome.REFUSED
    assert up.result == mavlink.MAV_MISSION_UNSUPPORTED and up.last_requested == 4
    assert ch.manager.lists[0] == before
    assert "IGN MISSION_ITEM: Invalid item" in ch.host.texts


def test_a_vehicle_left_busy_by_a_lost_download_ack_is_cancelled_and_the_upload_goes_on() -> None:
    ch = Channel(seed=3)
    ch.run(Uploader(items=waypoints(3)))
    # A download whose final ack never arrived leaves PX4 in its send state.
    ch.manager.state, ch.manager._partner, ch.manager._last_recv = "sendlist", (245, 190), ch.now
    up = Uploader(items=waypoints(4, z=20.0))
    ch.run(up)
    assert up.outcome is TransferOutcome.ACCEPTED and up.errors >= 1
    assert "WPM: IGN MISSION_COUNT: Busy" in ch.host.texts


def test_a_silent_vehicle_stalls_the_transfer_instead_of_hanging() -> None:
    ch = Channel(seed=4, drop=1.0)
    up = Uploader(items=waypoints(3), stall_s=1.0)
    took = ch.run(up)
    assert up.outcome is TransferOutcome.STALLED and 1.0 <= took < 1.2
    down = Downloader(stall_s=1.0)
    ch.run(down)
    assert down.outcome is TransferOutcome.STALLED
