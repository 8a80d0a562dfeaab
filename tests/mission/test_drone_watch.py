"""The drone watch: faults seen on the vehicle's telemetry streams."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Any

import pytest
from shapely.geometry import box

from coglance.clock import MissionClock
from coglance.fleet.drone_types import CameraPose, PositionSample
from coglance.fleet.geo import Geofence
from coglance.mission.controller import Abort, Trigger
from coglance.mission.drone_watch import DroneWatch
from coglance.mission.events import EventLog

FENCE = Geofence(inclusion_polygons=(box(-50, -50, 50, 50),))


def _pose(e: float, n: float) -> CameraPose:
    pos = PositionSample(
        lat_deg=0.0, lon_deg=0.0, alt_amsl_m=10.0, alt_rel_m=10.0, e_m=e, n_m=n, u_m=10.0
    )
    return CameraPose(position=pos, yaw_deg=0.0, pitch_deg=-45.0)


class _Link:
    """Telemetry of a vehicle that flies along ``track`` and then keeps still."""

    def __init__(self, track: list[tuple[float, float]]) -> None:
        self.track = track

    async def camera_poses(self) -> AsyncIterator[CameraPose]:
        for e, n in self.track:
            yield _pose(e, n)
            await asyncio.sleep(0)

    async def _nothing(self) -> AsyncIterator[Any]:
        return
        yield

    mission_progress = flight_modes = landed_states = status_texts = _nothing


def _watch_after(track: list[tuple[float, float]], tmp_path) -> DroneWatch:
    async def go() -> DroneWatch:
        watch = DroneWatch(
            _Link(track),  # type: ignore[arg-type]
            robot_id="uav",
            fence=FENCE,
            events=EventLog(tmp_path / "events.jsonl", clock=lambda: 0.0),
            clock=MissionClock(1.0),
            timeout_s=60.0,
            fence_margin_m=0.5,
        )
        watch.start()
        for _ in range(len(track) + 5):  # let the stream run out, as while re-planning
            await asyncio.sleep(0)
        await watch.stop()
        return watch

    return asyncio.run(go())


def test_a_breach_the_vehicle_flew_back_from_is_still_reported(tmp_path) -> None:
    # outside by 4 m (beyond the 0.5 m tolerance), then back inside before any check ran
    watch = _watch_after([(40.0, 0.0), (54.0, 0.0), (45.0, 0.0)], tmp_path)
    assert watch.position_en == (45.0, 0.0)
    with pytest.raises(Abort) as err:
        watch.check()
    assert err.value.trigger is Trigger.FENCE_BREACH
    assert "(54.0 E, 0.0 N) was 4.0 m outside" in err.value.reason


def test_positions_inside_the_fence_or_its_tolerance_are_no_breach(tmp_path) -> None:
    watch = _watch_after([(40.0, 0.0), (50.4, 0.0), (45.0, 0.0)], tmp_path)
    watch.check()  # 0.4 m out is within the 0.5 m tolerance: nothing raised
