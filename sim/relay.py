"""A lossy UDP relay for reliability tests: seeded drop, duplicate, reorder, delay.

Sits between a vehicle and a client on loopback::

    vehicle (udpout) ──► vehicle_port ┐           ┌─► client (udpin, e.g. MAVSDK)
                                      └─ relay ───┘
    vehicle ◄── from vehicle_port ◄──────────────── client replies to client-side port

The vehicle sends to :attr:`LossyRelay.vehicle_port`; the relay forwards each datagram
from its client-side socket to the client's address and sends the client's replies
back to wherever the vehicle's datagrams came from. Each direction has its own random
stream derived from the seed, so a given seed drops, duplicates and delays the same
datagram numbers every run (timing on a real socket still varies a little).

Per datagram and direction: dropped with probability ``drop``; otherwise delayed by
``delay_s`` ± ``jitter_s`` (first in, first out, as a queue does); with probability
``reorder`` held back until the next datagram in the same direction has gone (the two
swap places) or ``reorder_s`` has passed; with probability ``duplicate`` sent a second
time after another independent delay.
"""

from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from coglance.errors import SimulationError

__all__ = ["LinkImpairment", "LossyRelay", "RelayStats"]


@dataclass(frozen=True, kw_only=True)
class LinkImpairment:
    """What the relay does to each datagram (probabilities in [0, 1], times in s)."""

    drop: float = 0.2
    duplicate: float = 0.05
    reorder: float = 0.05
    delay_s: float = 0.0005
    jitter_s: float = 0.0005
    reorder_s: float = 0.005

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise SimulationError(f"relay {name} must be a probability in [0, 1], got {v}")
        for name in ("delay_s", "jitter_s", "reorder_s"):
            if getattr(self, name) < 0:
                raise SimulationError(f"relay {name} must be >= 0 s")


@dataclass
class RelayStats:
    """Datagrams seen per fate, both directions together."""

    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0


@dataclass(order=True)
class _Pending:
    due: float
    order: int
    data: bytes = field(compare=False)
    to_client: bool = field(compare=False)


class LossyRelay:
    """A seeded lossy UDP relay; see the module docstring.

    Parameters
    ----------
    client_addr
        ``(host, port)`` where the client listens (e.g. MAVSDK ``udpin://127.0.0.1:P``).
    impairment
        Loss model.
    seed
        Seed of the per-direction random streams.
    host
        Loopback address to bind both sides on.
    vehicle_port
        The port the vehicle sends to; 0 (default) picks a free one.
    """

    def __init__(
        self,
        client_addr: tuple[str, int],
        *,
        impairment: LinkImpairment | None = None,
        seed: int = 0,
        host: str = "127.0.0.1",
        vehicle_port: int = 0,
    ) -> None:
        self.client_addr = client_addr
        self.impairment = impairment or LinkImpairment()
        self.seed = seed
        self.stats = RelayStats()
        self._rng = {True: random.Random(seed * 2 + 1), False: random.Random(seed * 2 + 2)}
        self._vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._client_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._vehicle_sock.bind((host, vehicle_port))
        except OSError as exc:
            self._vehicle_sock.close()
            self._client_sock.close()
            raise SimulationError(
                f"relay cannot bind UDP {host}:{vehicle_port} for the vehicle side "
                f"({exc.strerror}); is a client already listening there?"
            ) from exc
        self._client_sock.bind((host, 0))
        self._vehicle_addr: tuple[str, int] | None = None
        self._queue: list[_Pending] = []
        self._held: dict[bool, tuple[bytes, float] | None] = {True: None, False: None}
        self._last_due = {True: 0.0, False: 0.0}
        self._order = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def reseed(self, seed: int) -> None:
        """Start new random streams (a fresh seeded run on the same sockets)."""
        self.seed = seed
        self._rng = {True: random.Random(seed * 2 + 1), False: random.Random(seed * 2 + 2)}

    @property
    def vehicle_port(self) -> int:
        """Where the vehicle should send (its ``udpout`` target): ``vehicle_port`` when
        one was given (a vehicle with a fixed target, as PX4 SITL's 14540+N), else a free
        port."""
        return int(self._vehicle_sock.getsockname()[1])

    def start(self) -> LossyRelay:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        self._vehicle_sock.close()
        self._client_sock.close()

    def __enter__(self) -> LossyRelay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---------------------------------------------------------------------------------

    def _schedule(self, data: bytes, to_client: bool, now: float) -> None:
        imp = self.impairment
        rng = self._rng[to_client]
        self.stats.received += 1
        if rng.random() < imp.drop:
            self.stats.dropped += 1
            return
        copies = 2 if rng.random() < imp.duplicate else 1
        if copies == 2:
            self.stats.duplicated += 1
        for _ in range(copies):
            delay = max(0.0, imp.delay_s + rng.uniform(-imp.jitter_s, imp.jitter_s))
            held = self._held[to_client]
            if held is None and rng.random() < imp.reorder:
                # Hold it back: the next datagram this way overtakes it.
                self._held[to_client] = (data, now + imp.reorder_s)
                self.stats.reordered += 1
                continue
            self._push(data, to_client, now + delay)
            if held is not None:
                self._held[to_client] = None
                self._push(held[0], to_client, now + delay + 1e-5)

    def _push(self, data: bytes, to_client: bool, due: float) -> None:
        due = max(due, self._last_due[to_client])  # jitter does not reorder a queue
        self._last_due[to_client] = due
        self._order += 1
        heapq.heappush(self._queue, _Pending(due, self._order, data, to_client))

    def _release_held(self, now: float) -> None:
        for direction, held in self._held.items():
            if held is not None and now >= held[1]:
                self._held[direction] = None
                self._push(held[0], direction, now)

    def _flush(self, now: float) -> None:
        while self._queue and self._queue[0].due <= now:
            p = heapq.heappop(self._queue)
            try:
                if p.to_client:
                    self._client_sock.sendto(p.data, self.client_addr)
                elif self._vehicle_addr is not None:
                    self._vehicle_sock.sendto(p.data, self._vehicle_addr)
                self.stats.forwarded += 1
            except OSError:  # pragma: no cover - the far end went away
                pass

    def _run(self) -> None:
        socks = [self._vehicle_sock, self._client_sock]
        while not self._stop.is_set():
            now = time.monotonic()
            self._release_held(now)
            timeout = 0.01
            if self._queue:
                timeout = max(0.0, min(timeout, self._queue[0].due - now))
            for held in self._held.values():
                if held is not None:
                    timeout = max(0.0, min(timeout, held[1] - now))
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):  # pragma: no cover - closed during stop
                break
            now = time.monotonic()
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:  # pragma: no cover
                    continue
                if s is self._vehicle_sock:
                    self._vehicle_addr = addr
                    self._schedule(data, True, now)
                else:
                    self._schedule(data, False, now)
            self._flush(time.monotonic())
