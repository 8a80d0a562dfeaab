"""The lossy relay: seeded fates per datagram, both directions, on real sockets."""

from __future__ import annotations

import itertools
import socket
import time
from collections import Counter

import pytest

from coglance.errors import SimulationError
from coglance.sim.relay import LinkImpairment, LossyRelay


def _pump(seed: int, n: int = 1000, **imp: float) -> tuple[Counter[int], list[int], LossyRelay]:
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # read after sending
    client.bind(("127.0.0.1", 0))
    client.settimeout(0.3)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    relay = LossyRelay(client.getsockname(), impairment=LinkImpairment(**imp), seed=seed).start()
    try:
        for i in range(n):
            vehicle.sendto(i.to_bytes(4, "big"), ("127.0.0.1", relay.vehicle_port))
            if i % 5 == 0:
                time.sleep(0.001)  # a link's pace: the relay is a Python thread
        got: list[int] = []
        while True:
            try:
                data, addr = client.recvfrom(64)
            except TimeoutError:
                break
            got.append(int.from_bytes(data, "big"))
        # The reply direction reaches the vehicle from the relay's vehicle-side port.
        replies = 0
        for _ in range(20):
            client.sendto(b"pong", addr)
        time.sleep(0.05)
        vehicle.settimeout(0.05)
        while True:
            try:
                vehicle.recvfrom(64)
                replies += 1
            except TimeoutError:
                break
        assert replies > 0
    finally:
        relay.stop()
        client.close()
        vehicle.close()
    return Counter(got), got, relay


def test_fates_follow_the_probabilities_and_the_seed() -> None:
    counts, order, relay = _pump(7, drop=0.2, duplicate=0.05, reorder=0.05)
    n = 1000
    delivered = len(counts)
    assert 0.75 * n < delivered < 0.85 * n  # ~20 % dropped
    dups = sum(1 for c in counts.values() if c == 2)
    assert 0.02 * n < dups < 0.08 * n
    swapped = sum(1 for a, b in itertools.pairwise(order) if b < a)
    assert swapped > 0.01 * n  # some datagrams were overtaken
    again, _, _ = _pump(7, drop=0.2, duplicate=0.05, reorder=0.05)
    assert again == counts  # same seed: the same datagrams dropped and duplicated
    other, _, _ = _pump(8, drop=0.2, duplicate=0.05, reorder=0.05)
    assert other != counts
    assert relay.stats.dropped + relay.stats.forwarded >= n


def test_a_clean_relay_keeps_order_and_rejects_bad_settings() -> None:
    counts, order, _ = _pump(1, n=300, drop=0.0, duplicate=0.0, reorder=0.0, jitter_s=0.001)
    assert order == list(range(300)) and set(counts.values()) == {1}
    with pytest.raises(SimulationError, match="probability"):
        LinkImpairment(drop=1.5)
