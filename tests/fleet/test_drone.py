"""The MAVSDK drone link against the simulated PX4 and real PX4 SITL, over real UDP.

The vehicle sends from its own port to a free port where MAVSDK listens
(``udpin://127.0.0.1:<port>``), as PX4 SITL does to 14540. Tests parametrised with
``tests.vehicles.VEHICLES`` run against both vehicles (the real one when
``$COGLANCE_PX4_SIH`` names PX4's ``px4-sih`` script, skipped otherwise) and judge by
what the link reports; the simulated vehicle's own state is checked where it exists.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import threading
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import replace
from typing import Any, TypeVar

import pytest

from coglance.errors import LinkError, LinkTimeout, UploadRejected
from coglance.fleet.drone import (
    CommandRejected,
    DroneLink,
    FlightMode,
    LandedState,
    LinkOptions,
    MavsdkDroneLink,
    MissionStatus,
)
from coglance.fleet.mavlink_mission import (
    AerialMission,
    MavCmd,
    MavFrame,
    MissionItem,
    SweepOptions,
    build_aerial_mission,
    compare_items,
    renumbered,
    viewpoint_key,
)
from coglance.fleet.routes import RobotRoute
from coglance.sim.px4 import GeofenceAction, SimulatedPX4, VehicleConfig
from coglance.sim.px4_wire import Px4Mode
from coglance.sim.relay import LinkImpairment, LossyRelay
from tests.fleet.sweep_routes import FRAME, fence, sweep_route, sweep_stop
from tests.vehicles import VEHICLES, Vehicle, needs_px4, vehicle

T = TypeVar("T")
START_EN = (0.0, 0.0)  # home = the site origin in these tests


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


@pytest.mark.parametrize("kind", VEHICLES)
def test_400_items_upload_verified_and_read_back_identical_then_start_at_once(kind: str) -> None:
    async def body() -> None:
        # 1x: PX4 checks the mission a moment after the ack and denies an early start
        async with vehicle(kind, speed=1.0, boot_delay_s=0.2, gps_fix_delay_s=0.3) as veh:
            link = veh.link
            m = waypoints(400)
            report = await link.upload_mission(m)
            assert report.items == 400 and report.attempts == 1 and report.mission_id != 0
            if veh.sim is not None:
                assert report.mission_id == veh.sim.missions.crcs[0]
            back = await link.download_mission()
            assert compare_items(m.items, back) == []
            # upload_mission returned only once MISSION_CURRENT showed it valid: a start
            # now is accepted (PX4 denies one sent straight after the ack).
            await link.start_mission()
            async for mode in link.flight_modes():
                if mode is FlightMode.MISSION:
                    break
            async for armed in link.armed():
                if armed:
                    break

    run(body(), timeout_s=120.0)


async def _follow(link: MavsdkDroneLink, into: list[Any]) -> None:
    async for p in link.mission_progress():
        into.append(p)


def _passed(progress: list[Any], mission_id: int, m: AerialMission, *, since: int = 0) -> list[int]:
    """Position items from ``since`` on of mission ``mission_id`` the progress shows
    passed, in order (as ``DroneWatch.newly_reached`` takes them)."""
    out: list[int] = []
    for p in progress:
        if p.mission_id != mission_id or p.reached_seq is None:
            continue
        for seq in m.reported_indices:
            if since <= seq <= p.reached_seq and seq not in out:
                out.append(seq)
    return out


@pytest.mark.parametrize("kind", VEHICLES)
def test_a_two_occlusion_sweep_flies_to_completion_with_every_item_passed_in_order(
    kind: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="coglance.fleet.drone")

    async def body() -> None:
        async with vehicle(kind) as veh:
            link = veh.link
            await link.upload_geofence(fence(), FRAME)
            m = sweep_mission()
            report = await link.upload_mission(m)
            progress: list[Any] = []
            task = asyncio.create_task(_follow(link, progress))
            pos = await anext(aiter(link.positions()))
            assert math.hypot(pos.e_m, pos.n_m) < 1.5 and pos.alt_rel_m < 0.5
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
            async for armed in link.armed():
                if not armed:
                    break
            task.cancel()
            assert _passed(progress, report.mission_id, m) == list(m.reported_indices)
            sweeps = [p for p in progress if p.task_id == "occ-2" and p.viewpoint_index == 3]
            assert sweeps and sweeps[0].current_seq == m.index_of("occ-2", 3)
            assert [p.status for p in progress][-1] is MissionStatus.COMPLETE
            here = await anext(aiter(link.positions()))
            assert math.hypot(here.e_m, here.n_m) < 2.0  # back home

    run(body(), timeout_s=300.0)
    sent = [r.getMessage() for r in caplog.records if "->" in r.getMessage()]
    assert any("upload geofence" in s for s in sent) and any("upload mission" in s for s in sent)
    assert any("MAV_CMD_MISSION_START" in s for s in sent)


async def fly_to(veh: Vehicle, m: AerialMission, index: int) -> int:
    """Upload ``m``, start it and wait until the vehicle flies to item ``index``; the
    mission's checksum."""
    report = await veh.within(veh.link.upload_mission(m), 30.0, "the upload")
    await veh.within(veh.link.start_mission(), 30.0, "the mission to start")

    async def flying_to_index() -> int:
        async for p in veh.link.mission_progress():
            if p.mission_id == report.mission_id and p.current_seq >= index:
                return report.mission_id
        raise AssertionError("progress ended")  # pragma: no cover

    return await veh.within(flying_to_index(), 240.0, f"the vehicle to fly to item {index}")


@pytest.mark.parametrize("kind", VEHICLES)
def test_replacing_the_mission_mid_flight_continues_at_the_intended_item(kind: str) -> None:
    async def body() -> None:
        async with vehicle(kind) as veh:
            link = veh.link
            first = sweep_mission()
            await fly_to(veh, first, first.index_of("occ-1", 4))
            # Re-plan: occ-3 first, then the rest of occ-1 (the vehicle leaves occ-1).
            old = sweep_route().stops[0]
            rest = replace(old, viewpoints=old.viewpoints[6:])
            new = build_aerial_mission(
                sweep_route(sweep_stop("occ-3", 20.0, -15.0), rest, revision=2), FRAME
            )
            progress: list[Any] = []
            task = asyncio.create_task(_follow(link, progress))
            report = await veh.within(
                link.replace_in_flight(new, next_index=0), 60.0, "the replacement"
            )
            # item 0 is occ-3's ROI: PX4 runs it at once and flies to occ-3's first viewpoint
            assert report.intended_index == 0
            assert report.continued_index == new.index_of("occ-3", 0) == new.first_flown(0)
            assert report.first_reported_index == report.continued_index
            assert not report.corrected
            goal = new.index_of("occ-3", 2)

            async def past_goal() -> None:
                while not any(p.mission_id == report.mission_id and p.current_seq > goal
                              for p in progress):  # fmt: skip
                    await asyncio.sleep(0.05)

            await veh.within(past_goal(), 240.0, f"the new mission to pass item {goal}")
            task.cancel()
            # in the new mission: occ-3's viewpoints from the first one, nothing else
            passed = _passed(progress, report.mission_id, new)
            assert passed[:3] == [new.index_of("occ-3", k) for k in range(3)]
            if veh.sim is not None:  # occ-3's ROI ran (the old one was dropped)
                roi = veh.sim.state().roi
                assert roi is not None and math.hypot(roi[0] - 20.0, roi[1] + 15.0) < 0.1

    run(body(), timeout_s=300.0)


@pytest.mark.parametrize("kind", VEHICLES)
def test_a_replacement_skips_what_the_vehicle_flew_while_the_upload_ran(kind: str) -> None:
    """The new mission starts with the viewpoint being flown to; over a slow radio its
    upload takes seconds of the vehicle's time, during which the vehicle flies on through
    the old mission; the link moves it past the new mission's copies of what it flew, so
    nothing is flown twice.

    The radio delays each datagram by 25 ms and the link keeps at most 4 items in flight
    per round trip, so the ~200-item upload lasts at least 2.5 s of wall time on any
    machine: about 12 s of the vehicle's time at 5x (less when lockstep PX4 falls
    behind) — a few viewpoints, not all 15 that are left."""

    async def body() -> None:
        speed = 5.0 if kind == "sim" else None
        async with vehicle(kind, speed=speed, latency_s=0.025) as veh:
            link = veh.link
            first = sweep_mission()
            old_id = await fly_to(veh, first, first.index_of("occ-1", 1))
            occ1, occ2 = sweep_route().stops
            rest = replace(occ1, viewpoints=occ1.viewpoints[1:])
            filler = [sweep_stop(f"far-{i}", 20.0, 25.0 - 0.5 * i) for i in range(10)]
            new = build_aerial_mission(sweep_route(rest, occ2, *filler, revision=2), FRAME)
            assert len(new) >= 200
            progress: list[Any] = []
            task = asyncio.create_task(_follow(link, progress))
            report = await veh.within(
                link.replace_in_flight(new, next_index=0), 60.0, "the replacement"
            )
            # the old mission's viewpoints passed before the switch
            flown = {viewpoint_key(first[s]) for s in _passed(progress, old_id, first)}
            flown.discard(None)
            assert report.corrected and flown, (
                f"the vehicle passed no viewpoint in the {report.upload.upload_s:.1f} s upload"
            )
            # it goes on at the first viewpoint of the new mission it had not flown
            order = [viewpoint_key(new[s]) for s in new.reported_indices]
            expected = next(k for k in order if k is not None and k not in flown)
            assert viewpoint_key(new[report.continued_index]) == expected
            # and flies on from there: no viewpoint it flew is passed again
            nxt = new.first_flown(report.continued_index + 1)  # the next position item

            async def past_next() -> None:
                while not any(p.mission_id == report.mission_id and p.current_seq > nxt
                              for p in progress):  # fmt: skip
                    await asyncio.sleep(0.05)

            await veh.within(past_next(), 240.0, f"the new mission to pass item {nxt}")
            task.cancel()
            passed = _passed(progress, report.mission_id, new, since=report.continued_index)
            again = {viewpoint_key(new[s]) for s in passed}
            assert not again & flown

    run(body(), timeout_s=300.0)


def test_geofence_breach_is_handled_by_the_vehicle_and_reported(
    caplog: pytest.LogCaptureFixture,
) -> None:
    caplog.set_level(logging.INFO, logger="coglance.fleet.drone")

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
            assert any("Geofence: approaching or outside geofence" in t for t in texts)
            assert any("Failsafe activated" in t for t in texts)
            listener.cancel()
            # A fence that leaves home outside is refused before upload.
            away = fence().shrunk(1.0)
            with pytest.raises(UploadRejected, match="home"):
                await link.upload_geofence(away, _shifted(FRAME, 200.0))

    run(body(), timeout_s=90.0)
    sent = " ".join(r.getMessage() for r in caplog.records)
    assert "-> arm" in sent and "-> takeoff to 8.0 m" in sent


@pytest.mark.px4
@needs_px4
def test_px4_takes_its_geofence_action_on_a_breach_and_says_why() -> None:
    """PX4 refuses every command that would cross its fence ("Reposition is outside
    geofence"), so the breach is made with its own maximum distance from home
    (GF_MAX_HOR_DIST) shrunk below where the vehicle is; GF_ACTION 3 returns."""

    async def body() -> None:
        async with vehicle("px4") as veh:
            link = veh.link
            texts: list[str] = []

            async def listen() -> None:
                async for t in link.status_texts():
                    texts.append(t.text)

            listener = asyncio.create_task(listen())
            await link.upload_geofence(fence(), FRAME)
            await link.set_param("GF_ACTION", 3)
            m = sweep_mission(sweep_route(sweep_stop("occ-1", 20.0, 15.0, hold_s=30.0)))
            await fly_to(veh, m, m.index_of("occ-1", 1))
            await link.set_param("GF_MAX_HOR_DIST", 10.0)  # the vehicle is ~25 m out
            async for mode in link.flight_modes():
                if mode is FlightMode.RETURN_TO_LAUNCH:
                    break
            await until(lambda: "Disarmed by landing" in texts, veh.wall_s(120.0), "landing")
            listener.cancel()
            assert "Geofence: exceeding maximum distance to Home" in texts
            assert any(t.startswith("Failsafe activated") for t in texts)
            with pytest.raises(CommandRejected):
                await link.set_param("NO_SUCH_PARAM", 1)

    run(body(), timeout_s=300.0)


def _shifted(frame: Any, de_m: float) -> Any:
    lat, lon, _ = frame.to_wgs84(de_m, 0.0)
    return replace(frame, origin_lat_deg=float(lat), origin_lon_deg=float(lon))


@pytest.mark.parametrize("kind", VEHICLES)
def test_hold_resume_return_and_land_commands_reach_the_vehicle(kind: str) -> None:
    async def body() -> None:
        async with vehicle(kind) as veh:
            link = veh.link
            modes = link.flight_modes()

            async def mode_is(want: FlightMode) -> None:
                async for mode in modes:
                    if mode is want:
                        return

            m = sweep_mission()
            mid = await fly_to(veh, m, 3)
            await link.hold()
            await asyncio.wait_for(mode_is(FlightMode.HOLD), 10.0)
            held = (await anext(aiter(link.mission_progress()))).current_seq
            await link.resume()
            await asyncio.wait_for(mode_is(FlightMode.MISSION), 10.0)
            async for p in link.mission_progress():
                assert p.mission_id == mid and p.current_seq >= held  # went on, not back
                break
            await link.return_to_launch()
            await asyncio.wait_for(mode_is(FlightMode.RETURN_TO_LAUNCH), 10.0)
            await link.land()
            await asyncio.wait_for(mode_is(FlightMode.LAND), 10.0)
            async for s in link.landed_states():
                if s is LandedState.ON_GROUND:
                    break
            async for armed in link.armed():
                if not armed:
                    break

    run(body(), timeout_s=180.0)


@pytest.mark.parametrize("kind", VEHICLES)
@pytest.mark.parametrize(
    ("bad", "result"),
    [
        (dict(command=int(MavCmd.CONDITION_YAW), frame=int(MavFrame.MISSION), param1=90.0),
         "MAV_MISSION_UNSUPPORTED"),
        (dict(frame=int(MavFrame.GLOBAL_TERRAIN_ALT_INT)), "MAV_MISSION_UNSUPPORTED_FRAME"),
    ],
)  # fmt: skip
def test_an_unsupported_item_is_refused_by_the_vehicle_and_named(
    kind: str,
    bad: dict,
    result: str,  # type: ignore[type-arg]
) -> None:
    async def body() -> None:
        async with vehicle(kind) as veh:
            link = veh.link
            await link.upload_mission(sweep_mission())
            before = await link.download_mission()
            m = sweep_mission()
            items = list(m.items)
            items[5] = replace(items[5], **bad)
            with pytest.raises(UploadRejected) as err:
                await link.upload_mission(replace(m, items=tuple(items)))
            e = err.value
            assert e.item_index == 5 and e.result == result
            assert "item 5" in str(e) and "occ-1" in str(e) and result in str(e)
            assert compare_items(before, await link.download_mission()) == []  # the old stays

    run(body(), timeout_s=120.0)


@pytest.mark.parametrize("kind", VEHICLES)
def test_a_mission_the_vehicle_rejects_after_accepting_it_names_the_waypoint(kind: str) -> None:
    async def body() -> None:
        async with vehicle(kind) as veh:
            link = veh.link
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

    run(body(), timeout_s=120.0)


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
