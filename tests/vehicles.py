"""The two vehicles the drone side is tested against: the simulated PX4 and real PX4.

Real PX4 SITL (SIH quadrotor) is started through the ``px4-sih`` script named by
``$COGLANCE_PX4_SIH`` (``make test`` sets it when ``../shared/px4-sitl/px4-sih``
exists); without it the ``px4`` cases are skipped with :data:`PX4_MISSING`. Each case
gets a fresh vehicle at the construction site's home. ``$COGLANCE_PX4_SPEED`` sets
PX4's speed factor (default :data:`PX4_SPEED`).

Tests parametrised with :data:`VEHICLES` run once against each; they use what the
link reports (what a user of the link sees) and check the simulated vehicle's own
state only where ``vehicle.sim`` is set.
"""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import AsyncIterator, Awaitable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

import pytest

from coglance.fleet.drone import LinkOptions, MavsdkDroneLink
from coglance.sim.px4 import SimulatedPX4, VehicleConfig
from coglance.sim.px4_sitl import Px4Sitl, script_from_env
from coglance.sim.relay import LinkImpairment, LossyRelay
from tests.fleet.sweep_routes import FRAME

T = TypeVar("T")

__all__ = ["PX4_MISSING", "PX4_SPEED", "VEHICLES", "Vehicle", "px4_script", "vehicle"]

#: PX4 SITL's speed factor in the tests: SIH kept lockstep at 5x on 2 cores beside the
#: rest of the mission stack (see the README's real-PX4 section).
PX4_SPEED = float(os.environ.get("COGLANCE_PX4_SPEED", "5"))
PX4_MISSING = (
    "real PX4 not available: set COGLANCE_PX4_SIH to PX4 SITL's px4-sih script "
    "(make test does when ../shared/px4-sitl/px4-sih exists)"
)


def px4_script() -> Any:
    return script_from_env()


needs_px4 = pytest.mark.skipif(px4_script() is None, reason=PX4_MISSING)
#: ``@pytest.mark.parametrize("kind", VEHICLES)``: once on the simulated vehicle, once
#: on real PX4 SITL (marked ``px4``, skipped without it).
VEHICLES = [
    pytest.param("sim", id="sim"),
    pytest.param("px4", id="px4", marks=[pytest.mark.px4, needs_px4]),
]


@dataclass
class Vehicle:
    """A started vehicle and a connected, healthy link to it."""

    kind: str
    link: MavsdkDroneLink
    url: str
    speed: float
    sim: SimulatedPX4 | None = None

    def wall_s(self, vehicle_s: float) -> float:
        """Wall seconds for ``vehicle_s`` of the vehicle's time, with slack for a busy
        machine (bounds for waits, never assertions on time)."""
        return vehicle_s / self.speed * 3.0 + 10.0

    async def within(self, aw: Awaitable[T], vehicle_s: float, what: str) -> T:
        """``aw`` bounded by :meth:`wall_s` of ``vehicle_s``; on timeout an
        AssertionError naming ``what`` and what the link last saw (a stuck step
        says where it stuck)."""
        try:
            return await asyncio.wait_for(aw, self.wall_s(vehicle_s))
        except TimeoutError:
            raise AssertionError(
                f"{self.kind}: timed out after {self.wall_s(vehicle_s):.0f} s waiting for "
                f"{what}; items reached {self.link.reached_items()[-8:]}"
            ) from None


@asynccontextmanager
async def vehicle(
    kind: str,
    *,
    speed: float | None = None,
    options: LinkOptions | None = None,
    latency_s: float | None = None,
    **sim_config: Any,
) -> AsyncIterator[Vehicle]:
    """A fresh vehicle of ``kind`` ("sim" or "px4") at the site origin, and its link.

    ``speed``: the simulated vehicle's speed-up (default 25) or PX4's speed factor
    (default :data:`PX4_SPEED`); ``latency_s``: a relay between the two delays every
    datagram by that much each way (a slow radio: a mission upload then takes at least
    2 × latency per round trip, which carries at most 4 items, however fast the
    machine); ``sim_config``:
    :class:`sim.px4.VehicleConfig` fields for the simulated one.
    """
    opts = options or LinkOptions(settle_s=0.3)
    home = (FRAME.origin_lat_deg, FRAME.origin_lon_deg, FRAME.origin_alt_m)
    px4: Px4Sitl | None = None
    sim: SimulatedPX4 | None = None
    relay: LossyRelay | None = None
    if kind == "sim":
        rate = speed or 25.0
        cfg = {"speedup": rate, "rates_hz": {"MISSION_CURRENT": 4.0}, **sim_config}
        cfg.update(home_lat_deg=home[0], home_lon_deg=home[1], home_alt_amsl_m=home[2])
        if latency_s is None:
            sim, url = SimulatedPX4.on_loopback(**cfg)
        else:
            relay, url = _slow_radio(latency_s, vehicle_port=0)
            target = f"udpout:127.0.0.1:{relay.vehicle_port}"
            sim = SimulatedPX4(VehicleConfig(mavlink=target, **cfg)).start()
    elif kind == "px4":
        script = px4_script()
        if script is None:
            pytest.skip(PX4_MISSING)
        rate = speed or PX4_SPEED
        px4 = Px4Sitl(script, home=home, speed=rate)
        url = px4.start().url
        if latency_s is not None:  # PX4 sends to 14540+N: the relay listens there
            relay, url = _slow_radio(latency_s, vehicle_port=int(url.rsplit(":", 1)[1]))
    else:
        raise ValueError(f"vehicle kind must be 'sim' or 'px4', got {kind!r}")
    link = MavsdkDroneLink("uav", frame=FRAME, options=opts)
    try:
        await link.connect(url, timeout_s=20.0)
        await link.wait_healthy(timeout_s=60.0)
        yield Vehicle(kind=kind, link=link, url=url, speed=rate, sim=sim)
    finally:
        await link.close()
        if sim is not None:
            sim.stop()
        if px4 is not None:
            px4.stop()
        if relay is not None:
            relay.stop()


def _slow_radio(latency_s: float, *, vehicle_port: int) -> tuple[LossyRelay, str]:
    """A relay that loses nothing and delays each datagram by ``latency_s``, and the URL
    the link opens behind it."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = int(probe.getsockname()[1])
    slow = LinkImpairment(drop=0.0, duplicate=0.0, reorder=0.0, delay_s=latency_s, jitter_s=0.0)
    relay = LossyRelay(("127.0.0.1", port), impairment=slow, vehicle_port=vehicle_port)
    return relay.start(), f"udpin://127.0.0.1:{port}"
