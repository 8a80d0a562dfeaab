"""The mission clock follows the vehicle's clock (a lockstep SITL that falls behind)."""

from __future__ import annotations

import asyncio

import pytest

from coglance.mission.clock import MissionClock
from coglance.mission.pacing import VehiclePacer
from tests.vehicles import VEHICLES, vehicle


class Wall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_new_pace_changes_the_rate_and_never_the_time_already_counted() -> None:
    wall = Wall()
    clock = MissionClock(5.0, monotonic=wall)
    wall.t += 2.0
    assert clock() == pytest.approx(10.0)
    clock.pace(2.0)
    assert clock() == pytest.approx(10.0) and clock.speedup == 2.0
    wall.t += 3.0
    assert clock() == pytest.approx(16.0)
    assert clock.real_s(4.0) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="speedup must be > 0"):
        clock.pace(0.0)
    assert clock.speedup == 2.0


def run_vehicle(pacer: VehiclePacer, wall: Wall, rate: float, wall_s: float, v0: float) -> float:
    """The vehicle runs at ``rate`` for ``wall_s``, sending its time at 20 Hz."""
    v = v0
    for _ in range(int(wall_s * 20)):
        wall.t += 0.05
        v += 0.05 * rate
        pacer.sample(wall.t, v)
    return v


def test_mission_time_locks_onto_a_vehicle_slower_than_the_nominal_pace() -> None:
    wall = Wall()
    clock = MissionClock(5.0, monotonic=wall)
    pacer = VehiclePacer(clock)
    start_m = clock()
    v0 = 40.0  # the vehicle booted a while ago
    v = run_vehicle(pacer, wall, 3.77, 30.0, v0)
    assert clock.speedup == pytest.approx(3.77, rel=0.02)
    # mission time since the first sample is the vehicle's time since then
    assert clock() - start_m == pytest.approx(v - v0, abs=1.0)
    # it speeds up again when the machine is free
    v2 = run_vehicle(pacer, wall, 5.0, 30.0, v)
    assert clock.speedup == pytest.approx(5.0, rel=0.02)
    # back on the nominal pace a gap under half a wall second's worth is left alone
    assert clock() - start_m == pytest.approx(v2 - v0, abs=2.5)


def test_a_vehicle_at_the_nominal_pace_leaves_the_clock_alone() -> None:
    wall = Wall()
    clock = MissionClock(1.0, monotonic=wall)
    pacer = VehiclePacer(clock)
    changes = []
    v = 0.0
    for _ in range(400):
        wall.t += 0.05
        v += 0.05
        changes.append(pacer.sample(wall.t, v))
    assert all(c is None for c in changes) and clock.speedup == 1.0


def test_late_samples_of_a_vehicle_on_pace_do_not_slow_the_clock() -> None:
    """A loaded machine delivers telemetry late and in bursts: the simulated PX4, on
    wall time x its speed-up, must keep an exactly paced mission clock."""
    import random

    rng = random.Random(3)
    wall = Wall()
    clock = MissionClock(20.0, monotonic=wall)
    pacer = VehiclePacer(clock)
    t0 = wall.t
    for _ in range(1200):  # 60 s wall at 20 Hz, each sample 0-0.3 s late
        wall.t += 0.05
        delay = rng.uniform(0.0, 0.3)
        pacer.sample(wall.t, (wall.t - t0 - delay) * 20.0)
    assert clock.speedup == 20.0
    assert clock() == pytest.approx((wall.t - t0) * 20.0)


def test_a_vehicle_reboot_re_anchors_instead_of_running_the_clock_backwards() -> None:
    wall = Wall()
    clock = MissionClock(2.0, monotonic=wall)
    pacer = VehiclePacer(clock)
    run_vehicle(pacer, wall, 2.0, 10.0, 500.0)
    before = clock()
    run_vehicle(pacer, wall, 2.0, 10.0, 0.0)  # boot time starts again at 0
    assert clock() > before and clock.speedup == pytest.approx(2.0, rel=0.02)


def test_follow_paces_from_a_stream_until_it_ends() -> None:
    wall = Wall()
    clock = MissionClock(4.0, monotonic=wall)
    pacer = VehiclePacer(clock)

    async def times():  # type: ignore[no-untyped-def]
        v = 0.0
        for _ in range(400):
            wall.t += 0.05
            v += 0.05 * 3.0
            yield wall.t, v

    asyncio.run(pacer.follow(times()))
    assert clock.speedup == pytest.approx(3.0, rel=0.02)


@pytest.mark.parametrize("kind", VEHICLES)
def test_the_mission_clock_follows_a_vehicle_at_another_pace_than_asked(kind: str) -> None:
    """Asked for 1x (no --speedup) against a vehicle at a speed factor: after a few
    seconds mission time runs at the vehicle's pace and has counted the vehicle's time."""

    async def latest(link) -> float:  # type: ignore[no-untyped-def]
        async for _wall, vehicle_s in link.vehicle_times():
            return vehicle_s
        raise AssertionError("no vehicle time")  # pragma: no cover

    async def body() -> None:
        async with vehicle(kind, speed=4.0 if kind == "sim" else None) as veh:
            clock = MissionClock(1.0)
            pacer = VehiclePacer(clock)
            task = asyncio.create_task(pacer.follow(veh.link.vehicle_times()))
            try:
                v0, m0 = await latest(veh.link), clock()
                await asyncio.sleep(8.0)
                v1, m1 = await latest(veh.link), clock()
                rate = await veh.link.clock_rate(sample_s=1.0)
            finally:
                task.cancel()
        assert rate > 1.5  # the vehicle is not at the 1x asked for
        assert clock.speedup == pytest.approx(rate, rel=0.2)
        assert m1 - m0 == pytest.approx(v1 - v0, rel=0.1)

    asyncio.run(asyncio.wait_for(body(), 120.0))
