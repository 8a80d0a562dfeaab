"""The MAVSDK drone link against the simulated PX4 over real UDP on loopback.

The vehicle sends from its own port to a free port where MAVSDK listens
(``udpin://127.0.0.1:<port>``), as PX4 SITL does to 14540. Tests marked ``sitl`` run
against a real PX4 SITL when ``COGLANCE_PX4_URL`` is set (e.g.
``udpin://0.0.0.0:14540``) and are skipped otherwise.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import socket
import threading
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import replace
from typing import Any, TypeVar

import pytest

from coglance.errors import LinkError, LinkTimeout, UploadRejected
from fleet.drone import (
    CommandRejected,
    DroneLink,
    FlightMode,
    LandedState,
    LinkOptions,
    MavsdkDroneLink,
    MissionStatus,
)
from fleet.mavlink_mission import (
    AerialMission,
    MavCmd,
    MavFrame,
    MissionItem,
    SweepOptions,
    build_aerial_mission,
    compare_items,
    renumbered,
    with_lead_in,
)
from fleet.routes import RobotRoute
from sim.px4 import GeofenceAction, SimulatedPX4, VehicleConfig
from sim.px4_wire import Px4Mode
from sim.relay import LinkImpairment, LossyRelay
from tests.fleet.sweep_routes import FRAME, fence, sweep_route, sweep_stop

T = TypeVar("T")
START_EN = (0.0, 0.0)  # home = the site origin in these tests
SITL_URL = os.environ.get("COGLANCE_PX4_URL")
sitl = pytest.mark.skipif(not SITL_URL, reason="set COGLANCE_PX4_URL to run against PX4 SITL")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run(coro: Awaitable[T], timeout_s: float = 60.0) -> T:
    """Run one test coroutine with a bound on its time (no test can hang)."""

    async def bounded() -> T:
        return await asyncio.wait_for(coro, timeout_s)

    return asyncio.run(bounded())


@asynccontextmanager
async def sim_link(
    *, options: LinkOptions | None = None, relay: LossyRelay | None = None, **config: Any
) -> AsyncIterator[tuple[SimulatedPX4, MavsdkDroneLink]]:
    cfg = {"speedup": 25.0, "rates_hz": {"MISSION_CURRENT": 4.0}, **config}
    if relay is None:
        vehicle, url = SimulatedPX4.on_loopback(**cfg)
    else:
        url = f"udpin://127.0.0.1:{relay.client_addr[1]}"
        vehicle = SimulatedPX4(
            VehicleConfig(mavlink=f"udpout:127.0.0.1:{relay.vehicle_port}", **cfg)
        ).start()
    link = MavsdkDroneLink("uav", frame=FRAME, options=options or LinkOptions(settle_s=0.3))
    try:
        await link.connect(url, timeout_s=10.0)
        await link.wait_healthy(timeout_s=15.0)
        yield vehicle, link
    finally:
        await link.close()
        vehicle.stop()


async def until(pred: Callable[[], bool], timeout_s: float = 20.0, what: str = "") -> None:
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not pred():
        if asyncio.get_running_loop().time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


def sweep_mission(route: RobotRoute | None = None, *, takeoff: bool = True) -> AerialMission:
    return build_aerial_mission(
        route or sweep_route(), FRAME, options=SweepOptions(acceptance_radius_m=1.0),
        takeoff_from_en=START_EN if takeoff else None,
    )  # fmt: skip


def waypoints(n: int, *, alt: float = 10.0) -> AerialMission:
    items = [
        MissionItem(
            seq=0,
            frame=6,
            command=16,
            param1=0.5,
            param2=1.0,
            param4=float(i % 360),
            x=473977420 + 20 * (i % 50),
            y=85455940 + 20 * (i // 50),
            z=alt,
        )
        for i in range(n)
    ]
    return AerialMission(items=renumbered(items))


def test_the_link_satisfies_the_controller_interface() -> None:
    assert isinstance(MavsdkDroneLink(), DroneLink)


def test_no_autopilot_is_a_link_timeout_and_bad_urls_a_link_error() -> None:
    async def body() -> None:
        link = MavsdkDroneLink()
        with pytest.raises(LinkTimeout, match="no autopilot heartbeat"):
            await link.connect(f"udpin://127.0.0.1:{free_udp_port()}", timeout_s=0.5)
        with pytest.raises(LinkError, match="cannot open link"):
            await MavsdkDroneLink().connect("carrier-pigeon://x", timeout_s=0.5)
        with pytest.raises(LinkError, match="not connected"):
            await link.arm()

    run(body())


def test_400_items_upload_verified_and_read_back_identical_then_start_at_once() -> None:
    async def body() -> None:
        # Real time: PX4 checks the mission ~0.1 s after the ack and denies an early start.
        async with sim_link(speedup=1.0, boot_delay_s=0.2, gps_fix_delay_s=0.3) as (v, link):
            m = waypoints(400)
            report = await link.upload_mission(m)
            assert report.items == 400 and report.attempts == 1
            assert report.mission_id == v.missions.crcs[0] != 0
            back = await link.download_mission()
            assert compare_items(m.items, back) == []
            # upload_mission returned only once MISSION_CURRENT showed it valid: a start
            # now is accepted (PX4 denies one sent straight after the ack).
            await link.start_mission()
            await until(lambda: v.state().mode is Px4Mode.AUTO_MISSION, 3.0, "mission mode")
            assert v.state().armed

    run(body())


def test_a_two_occlusion_sweep_flies_to_completion_with_every_item_reached_in_order(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="fleet.drone")

    async def body() -> None:
        async with sim_link(speedup=30.0) as (v, link):
            await link.upload_geofence(fence(), FRAME)
            m = sweep_mission()
            await link.upload_mission(m)
            progress: list[Any] = []

            async def follow() -> None:
                async for p in link.mission_progress():
                    progress.append(p)

            task = asyncio.create_task(follow())
            pos = await anext(aiter(link.positions()))
            assert math.hypot(pos.e_m, pos.n_m) < 0.5 and pos.alt_rel_m < 0.5
            await link.start_mission()  # disarmed: MISSION_START arms and takes off
            states = link.landed_states()
            async for s in states:
                if s is LandedState.IN_AIR:
                    break
            pose = await anext(aiter(link.camera_poses()))
            assert pose.pitch_deg == -45.0 and 0.0 <= pose.yaw_deg < 360.0
            battery = await anext(aiter(link.battery()))
            assert battery.remaining is not None and 0.5 < battery.remaining <= 1.0
            # The mission ends with RTL: it lands and disarms.
            async for s in states:
                if s is LandedState.ON_GROUND:
                    break
            await until(lambda: not v.state().armed, 10.0, "disarm after landing")
            task.cancel()
            assert link.reached_items() == list(m.reported_indices)
            sweeps = [p for p in progress if p.task_id == "occ-2" and p.viewpoint_index == 3]
            assert sweeps and sweeps[0].current_seq == m.index_of("occ-2", 3)
            assert progress[-1].status is MissionStatus.COMPLETE
            assert math.hypot(v.pose().e_m, v.pose().n_m) < 0.5

    run(body(), timeout_s=90.0)
    sent = [r.getMessage() for r in caplog.records if "->" in r.getMessage()]
    assert any("upload geofence" in s for s in sent) and any("upload mission" in s for s in sent)
    assert any("MAV_CMD_MISSION_START" in s for s in sent)


async def fly_to_the_fourth_viewpoint(v: SimulatedPX4, link: MavsdkDroneLink) -> int:
    """Start the two-occlusion sweep and wait for occ-1's fourth viewpoint; its index."""
    first = sweep_mission()
    await link.upload_mission(first)
    await link.start_mission()
    k = first.index_of("occ-1", 4)
    await until(lambda: v.state().current_seq >= k, 30.0, "the fourth viewpoint")
    return k


def test_replacing_the_mission_mid_flight_continues_from_the_intended_item() -> None:
    async def body() -> None:
        async with sim_link(speedup=20.0) as (v, link):
            await fly_to_the_fourth_viewpoint(v, link)
            # Re-plan: the rest of occ-1, then a new occlusion instead of occ-2.
            old = sweep_route().stops[0]
            rest = replace(old, viewpoints=old.viewpoints[6:])
            new = build_aerial_mission(
                sweep_route(rest, sweep_stop("occ-3", 20.0, -15.0), revision=2), FRAME
            )
            nxt = new.index_of("occ-3")  # skip the rest of occ-1: go to occ-3's ROI
            reached_before = len(link.reached_items())
            report = await link.replace_in_flight(new, next_index=nxt)
            assert report.mission_id == v.missions.crcs[0]
            assert v.state().current_seq >= nxt and v.state().mode is Px4Mode.AUTO_MISSION
            await until(lambda: v.state().current_seq >= new.index_of("occ-3", 2), 30.0)
            # MISSION_ITEM_REACHED comes over UDP after the vehicle's own state moves on
            await until(lambda: len(link.reached_items()) > reached_before, 10.0, "the reports")
            after = link.reached_items()[reached_before:]
            assert after and min(after) >= nxt + 1  # flew the new items from nxt on
            assert v.state().roi is not None  # occ-3's ROI item ran
            roi = v.state().roi
            e, n = FRAME.to_en(*FRAME.to_wgs84(20.0, -15.0)[:2])
            assert math.hypot(roi[0] - e, roi[1] - n) < 0.1

    run(body(), timeout_s=90.0)


def _nav_at(e_m: float, n_m: float) -> MissionItem:
    lat, lon = FRAME.to_wgs84(e_m, n_m)[:2]
    return MissionItem(
        seq=0, frame=6, command=16, param2=1.0, x=round(lat * 1e7), y=round(lon * 1e7), z=10.0
    )


def test_a_lead_in_keeps_the_vehicle_from_heading_for_the_new_item_at_its_kept_index() -> None:
    """PX4 flies to the new mission's item at its current index the moment an in-flight
    upload lands; behind a lead-in of DO items it runs on to the intended item instead."""

    async def body() -> None:
        async with sim_link(speedup=20.0) as (v, link):
            k = await fly_to_the_fourth_viewpoint(v, link)
            here = (v.pose().e_m, v.pose().n_m)
            a = (here[0], here[1] + 8.0)  # where the new mission should go first
            b = (here[0], here[1] - 40.0)  # an item further on, at the kept index
            new = AerialMission(items=renumbered([_nav_at(*a)] + [_nav_at(*b)] * (k + 20)))
            assert new[v.state().current_seq].command == MavCmd.NAV_WAYPOINT  # the hazard
            lead = v.state().current_seq + 10
            padded = with_lead_in(new, lead)
            assert len(padded) == len(new) + lead
            assert all(padded[i].command == MavCmd.DO_SET_ROI_NONE for i in range(lead))
            assert padded[lead] == replace(new[0], seq=lead, current=True)
            # from the moment the vehicle holds the new mission until it is at a (where
            # b is its next item), the distance to b
            to_b: list[float] = []

            async def watch() -> None:
                while len(v.stored_items(0)) != len(padded):
                    await asyncio.sleep(0.002)
                while math.dist((v.pose().e_m, v.pose().n_m), a) > 1.5:
                    to_b.append(math.dist((v.pose().e_m, v.pose().n_m), b))
                    await asyncio.sleep(0.005)

            w = asyncio.create_task(watch())
            await link.replace_in_flight(padded, next_index=lead)
            await asyncio.wait_for(w, 20.0)
            assert v.state().current_seq >= lead
            # it never turned towards b (braking out of the old mission's last leg aside)
            assert to_b and min(to_b) >= to_b[0] - 3.0

    run(body(), timeout_s=90.0)


def test_geofence_breach_is_handled_by_the_vehicle_and_reported(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="fleet.drone")

    async def body() -> None:
        async with sim_link(speedup=30.0) as (v, link):
            await link.upload_geofence(fence(), FRAME)
            assert v.state().fence_active and len(v.stored_items(1)) == 9
            v.set_params(gf_action=GeofenceAction.RETURN, rtl_return_alt_m=15.0)
            texts: list[str] = []

            async def listen() -> None:
                async for t in link.status_texts():
                    texts.append(t.text)

            listener = asyncio.create_task(listen())
            await link.arm()
            await link.takeoff(8.0)
            await until(lambda: v.state().mode is Px4Mode.AUTO_LOITER and v.pose().u_m > 7.5)
            modes = link.flight_modes()
            v.inject_breach()
            async for mode in modes:
                if mode is FlightMode.RETURN_TO_LAUNCH:
                    break
            await until(lambda: not v.state().armed, 30.0, "landing after RTL")
            await until(lambda: "Disarmed by landing" in texts, 5.0, "the landing text")
            assert any("Geofence breached" in t for t in texts)
            listener.cancel()
            # A fence that leaves home outside is refused before upload.
            away = fence().shrunk(1.0)
            with pytest.raises(UploadRejected, match="home"):
                await link.upload_geofence(away, _shifted(FRAME, 200.0))

    run(body(), timeout_s=90.0)
    sent = " ".join(r.getMessage() for r in caplog.records)
    assert "-> arm" in sent and "-> takeoff to 8.0 m" in sent


def _shifted(frame: Any, de_m: float) -> Any:
    lat, lon, _ = frame.to_wgs84(de_m, 0.0)
    return replace(frame, origin_lat_deg=float(lat), origin_lon_deg=float(lon))


def test_hold_resume_return_and_land_commands_reach_the_vehicle() -> None:
    async def body() -> None:
        async with sim_link(speedup=30.0) as (v, link):
            await link.upload_mission(sweep_mission())
            await link.start_mission()
            await until(lambda: v.state().current_seq >= 3, 20.0, "the sweep")
            await link.hold()
            assert v.state().mode is Px4Mode.AUTO_LOITER
            held = v.state().current_seq
            await link.resume()
            assert v.state().mode is Px4Mode.AUTO_MISSION and v.state().current_seq >= held
            await link.return_to_launch()
            assert v.state().mode is Px4Mode.AUTO_RTL
            await link.land()
            assert v.state().mode is Px4Mode.AUTO_LAND
            async for s in link.landed_states():
                if s is LandedState.ON_GROUND:
                    break
            async for armed in link.armed():
                if not armed:
                    break

    run(body())


@pytest.mark.parametrize(
    ("bad", "result"),
    [
        (dict(command=int(MavCmd.CONDITION_YAW), frame=int(MavFrame.MISSION), param1=90.0),
         "MAV_MISSION_UNSUPPORTED"),
        (dict(frame=int(MavFrame.GLOBAL_TERRAIN_ALT_INT)), "MAV_MISSION_UNSUPPORTED_FRAME"),
    ],
)  # fmt: skip
def test_an_unsupported_item_is_refused_by_the_vehicle_and_named(bad: dict, result: str) -> None:  # type: ignore[type-arg]
    async def body() -> None:
        async with sim_link() as (v, link):
            await link.upload_mission(sweep_mission())
            before = v.stored_items()
            m = sweep_mission()
            items = list(m.items)
            items[5] = replace(items[5], **bad)
            with pytest.raises(UploadRejected) as err:
                await link.upload_mission(replace(m, items=tuple(items)))
            e = err.value
            assert e.item_index == 5 and e.result == result
            assert "item 5" in str(e) and "occ-1" in str(e) and result in str(e)
            assert v.stored_items() == before  # the old mission stays

    run(body())


def test_a_mission_the_vehicle_rejects_after_accepting_it_names_the_waypoint() -> None:
    async def body() -> None:
        async with sim_link() as (_v, link):
            await link.upload_geofence(fence(), FRAME)
            outside = sweep_route(sweep_stop("occ-1", -10.0, 0.0), sweep_stop("far", 58.0, 0.0))
            m = sweep_mission(outside)  # not validated here on purpose: the vehicle checks
            with pytest.raises(UploadRejected) as err:
                await link.upload_mission(m)
            e = err.value
            assert "Geofence violation for waypoint" in str(e)
            bad = m.items[e.item_index]
            assert bad.task_id == "far" and bad.viewpoint_index is not None
            with pytest.raises(CommandRejected, match="MAV_RESULT_DENIED"):
                await link.start_mission()
            with pytest.raises(LinkError, match="outside the mission"):
                await link.set_current(999)

    run(body())


@pytest.mark.slow
def test_uploads_succeed_through_a_lossy_relay_20_seeded_runs_of_20() -> None:
    """20 % loss each way, 5 % duplicates, 5 % reordering: verified and valid every time."""
    port = free_udp_port()
    relay = LossyRelay(("127.0.0.1", port), impairment=LinkImpairment(drop=0.2), seed=0).start()

    async def body() -> list[int]:
        attempts = []
        async with sim_link(relay=relay, speedup=5.0) as (v, link):
            for seed in range(20):
                relay.reseed(seed)
                route = sweep_route(
                    sweep_stop("occ-1", -10.0 + seed * 0.5, 0.0), sweep_stop("occ-2", 15.0, 10.0)
                )
                m = sweep_mission(route)
                report = await link.upload_mission(m)
                assert report.mission_id == v.missions.crcs[0], seed
                assert compare_items(m.items, [_as_item(w) for w in v.stored_items()]) == []
                attempts.append(report.attempts)
        return attempts

    try:
        attempts = run(body(), timeout_s=120.0)
    finally:
        relay.stop()
    assert len(attempts) == 20
    assert relay.stats.dropped > 0.15 * relay.stats.received
    assert relay.stats.duplicated > 0 and relay.stats.reordered > 0


def _as_item(w: Any) -> MissionItem:
    return MissionItem.from_wire(w)


def test_threads_end_with_the_link_and_the_vehicle() -> None:
    before = {t.ident for t in threading.enumerate()}

    async def body() -> None:
        async with sim_link() as (_v, link):
            await link.upload_mission(waypoints(10))

    run(body())
    left = [t for t in threading.enumerate() if t.ident not in before and t.is_alive()]
    assert not [t for t in left if t.name in ("sim-px4", "lossy-relay")]


# ---------------------------------------------------------------------------------
# the same link against a real PX4 SITL


@sitl
def test_sitl_400_item_round_trip_and_refusal() -> None:
    async def body() -> None:
        link = MavsdkDroneLink("sitl", frame=FRAME)
        try:
            await link.connect(str(SITL_URL), timeout_s=20.0)
            await link.wait_healthy(timeout_s=60.0)
            m = waypoints(400)
            await link.upload_mission(m)
            assert compare_items(m.items, await link.download_mission()) == []
            items = list(sweep_mission().items)
            items[3] = replace(items[3], command=int(MavCmd.CONDITION_YAW), frame=2)
            with pytest.raises(UploadRejected) as err:
                await link.upload_mission(AerialMission(items=tuple(items)))
            assert err.value.item_index == 3
        finally:
            await link.close()

    run(body(), timeout_s=120.0)


@sitl
def test_sitl_sweep_mission_flies_and_returns() -> None:
    async def body() -> None:
        link = MavsdkDroneLink("sitl", frame=FRAME)
        try:
            await link.connect(str(SITL_URL), timeout_s=20.0)
            await link.wait_healthy(timeout_s=60.0)
            m = sweep_mission(sweep_route(sweep_stop("occ-1", 10.0, 10.0, hold_s=0.0)))
            await link.upload_mission(m)
            await link.start_mission()
            async for s in link.landed_states():
                if s is LandedState.IN_AIR:
                    break
            async for s in link.landed_states():
                if s is LandedState.ON_GROUND:
                    break
            assert link.reached_items()[-1] == m.reported_indices[-1]
        finally:
            await link.close()

    run(body(), timeout_s=600.0)
