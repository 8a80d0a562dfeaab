"""A minimal pymavlink ground station for wire-level tests of the simulated PX4.

It binds a free UDP port on loopback (the simulated vehicle sends there, as PX4 SITL
sends to 14540), records every message it receives, and sends as system 245 /
component 190 (what MAVSDK uses).
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from typing import Any

from coglance.sim.px4 import SimulatedPX4, VehicleConfig
from coglance.sim.px4_wire import MissionCount, mavlink, new_codec

__all__ = ["MavClient", "vehicle_and_client"]


class MavClient:
    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.port = self.sock.getsockname()[1]
        self.codec = new_codec(245, 190)
        self.peer: tuple[str, int] | None = None
        self.log: list[tuple[float, Any]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, OSError):
                continue
            self.peer = addr
            for m in self.codec.parse_buffer(data) or []:
                with self._lock:
                    self.log.append((time.monotonic(), m))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        self.sock.close()

    def send(self, msg: Any) -> None:
        assert self.peer is not None, "no vehicle heard yet"
        self.sock.sendto(msg.pack(self.codec), self.peer)

    def messages(self, kind: str, since: float = 0.0) -> list[Any]:
        with self._lock:
            return [m for t, m in self.log if t >= since and m.get_type() == kind]

    def wait(
        self,
        kind: str,
        cond: Callable[[Any], bool] = lambda m: True,
        *,
        since: float | None = None,
        timeout_s: float = 5.0,
    ) -> Any:
        since = time.monotonic() if since is None else since
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.messages(kind, since):
                if cond(m):
                    return m
            time.sleep(0.005)
        raise AssertionError(f"no {kind} matching within {timeout_s} s")

    def text_seen(self, words: str, since: float = 0.0) -> bool:
        return any(words in m.text for m in self.messages("STATUSTEXT", since))

    # -- protocol helpers -------------------------------------------------------------
    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        t = time.monotonic()
        self.send(self.codec.command_long_encode(1, 1, cmd, 0, *p))
        ack = self.wait("COMMAND_ACK", lambda m: m.command == cmd, since=t, timeout_s=timeout_s)
        return int(ack.result)

    def item(self, seq: int, **kw: Any) -> Any:
        f = dict(frame=6, command=16, current=int(seq == 0), autocontinue=1, param1=0.0,
                 param2=1.0, param3=0.0, param4=math.nan, x=473977420, y=85455940, z=10.0,
                 mission_type=0)  # fmt: skip
        f.update(kw)
        return self.codec.mission_item_int_encode(
            1, 1, seq, f["frame"], f["command"], f["current"], f["autocontinue"], f["param1"],
            f["param2"], f["param3"], f["param4"], f["x"], f["y"], f["z"], f["mission_type"],
        )  # fmt: skip

    def upload(self, items: list[Any], mission_type: int = 0, timeout_s: float = 5.0) -> Any:
        """Stop-and-wait upload answering both request kinds; returns the MISSION_ACK."""
        t = time.monotonic()
        self.send(MissionCount(1, 1, len(items), mission_type))
        served: set[tuple[str, int, float]] = set()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                for i, m in enumerate(self.messages(kind, t)):
                    key = (kind, m.seq, i)
                    if key not in served and m.mission_type == mission_type:
                        served.add(key)
                        self.send(items[m.seq])
            acks = [a for a in self.messages("MISSION_ACK", t) if a.mission_type == mission_type]
            if acks:
                return acks[-1]
            time.sleep(0.002)
        raise AssertionError("upload: no MISSION_ACK")

    def download(self, mission_type: int = 0, *, ack: bool = True) -> list[Any]:
        t = time.monotonic()
        self.send(self.codec.mission_request_list_encode(1, 1, mission_type))
        count = self.wait("MISSION_COUNT", since=t).count
        items = []
        for seq in range(count):
            t1 = time.monotonic()
            self.send(self.codec.mission_request_int_encode(1, 1, seq, mission_type))
            items.append(self.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, since=t1))
        if ack:
            self.send(self.codec.mission_ack_encode(1, 1, 0, mission_type))
        return items


@contextmanager
def vehicle_and_client(**config: Any):  # type: ignore[no-untyped-def]
    """A started vehicle sending to a fresh client; both closed afterwards."""
    client = MavClient()
    cfg = {"speedup": 20.0, **config}
    vehicle = SimulatedPX4(VehicleConfig(mavlink=f"udpout:127.0.0.1:{client.port}", **cfg))
    vehicle.start()
    try:
        client.wait("HEARTBEAT", timeout_s=5.0, since=0.0)
        yield vehicle, client
    finally:
        vehicle.stop()
        client.close()


MAV = mavlink
