"""The simulated quadruped walks, turns and holds as a kinematic model should."""

from __future__ import annotations

import asyncio
import math

import httpx
import numpy as np
import pytest

from coglance.errors import SimulationError
from coglance.fleet.geo import LocalFrame
from coglance.fleet.ground import GroundRoute, GroundWaypoint, WaypointKind
from coglance.fleet.ground_agent import NoCameraError
from coglance.fleet.ground_api import RobotState
from coglance.sim.quadruped import (
    GroundPose,
    QuadrupedKinematics,
    QuadrupedParams,
    SimQuadruped,
    SimTarget,
    start_sim_agent,
)

FRAME = LocalFrame(origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_m=488.0)


def kin(**kw) -> QuadrupedKinematics:
    params = QuadrupedParams(speed_m_s=1.0, yaw_rate_deg_s=90.0)
    return QuadrupedKinematics(params, **kw)


def square() -> list[SimTarget]:
    return [
        SimTarget(e_m=10.0, n_m=0.0),
        SimTarget(e_m=10.0, n_m=10.0, heading_deg=270.0, hold_s=3.0),
        SimTarget(e_m=0.0, n_m=10.0),
        SimTarget(e_m=0.0, n_m=0.0, heading_deg=90.0, hold_s=1.0),
    ]


def test_walk_time_is_distance_over_speed_and_heading_follows_the_leg() -> None:
    k = kin()
    k.follow([SimTarget(e_m=30.0, n_m=40.0)])
    assert k.advance(25.0) == []
    assert k.state is RobotState.WALKING and k.speed_m_s == 1.0
    assert math.isclose(math.hypot(k.e_m, k.n_m), 25.0, rel_tol=1e-12)
    assert math.isclose(k.heading_deg, math.degrees(math.atan2(30.0, 40.0)))
    assert k.advance(25.0) == [0]
    assert k.state is RobotState.COMPLETED and k.speed_m_s == 0.0
    assert (k.e_m, k.n_m) == (30.0, 40.0) and k.index == 1


def test_viewpoint_turns_at_the_yaw_rate_then_holds() -> None:
    k = kin()
    k.follow([SimTarget(e_m=0.0, n_m=10.0, heading_deg=270.0, hold_s=4.0)])
    k.advance(10.0)  # arrive facing north (0°)
    assert k.state is RobotState.TURNING
    k.advance(0.5)  # 45° of the 90° left turn
    assert math.isclose(k.heading_deg, 315.0)
    k.advance(0.5)
    assert k.state is RobotState.DWELLING and math.isclose(k.heading_deg, 270.0)
    assert k.advance(3.9) == []
    assert k.advance(0.2) == [0] and k.state is RobotState.COMPLETED


@pytest.mark.parametrize("step_s", [0.01, 0.37, 2.5, 1000.0])
def test_any_step_size_gives_the_same_route(step_s: float) -> None:
    """One huge step and many small ones visit the same waypoints and end the same."""
    k = kin()
    k.follow(square())
    done: list[int] = []
    for _ in range(int(60.0 / step_s) + 1):
        done += k.advance(step_s)
        if k.state is RobotState.COMPLETED:
            break
    # 40 m walking + 1 s + 1 s turning + 4 s holding.
    assert done == [0, 1, 2, 3]
    assert (k.e_m, k.n_m, k.heading_deg) == (0.0, 0.0, 90.0)
    if step_s < 1000.0:
        assert k.time_s == pytest.approx(46.0, abs=step_s)


def test_completion_times_match_the_kinematics() -> None:
    k = kin()
    k.follow(square())
    times = {}
    t = 0.0
    while k.state is not RobotState.COMPLETED and t < 100:
        for i in k.advance(0.05):
            times[i] = k.time_s
        t += 0.05
    assert times[0] == pytest.approx(10.0, abs=0.051)
    assert times[1] == pytest.approx(10.0 + 10.0 + 1.0 + 3.0, abs=0.051)  # 90° left turn
    assert times[2] == pytest.approx(34.0, abs=0.051)
    # The robot arrives at (0, 0) heading south (180°) and turns 90° left to east.
    assert times[3] == pytest.approx(44.0 + 1.0 + 1.0, abs=0.051)


def test_operator_hold_freezes_position_and_dwell_time() -> None:
    k = kin()
    k.follow(square())
    k.advance(5.0)
    k.hold()
    pos = (k.e_m, k.n_m)
    assert k.advance(100.0) == [] and k.state is RobotState.HELD and k.speed_m_s == 0.0
    assert (k.e_m, k.n_m) == pos
    k.resume()
    assert k.state is RobotState.WALKING
    k.advance(5.0 + 10.0 + 1.0 + 1.5)  # mid-dwell at waypoint 1
    k.hold()
    k.advance(50.0)
    k.resume()
    assert k.state is RobotState.DWELLING
    assert k.advance(1.49) == [] and k.advance(0.02) == [1]


def test_a_new_route_mid_leg_redirects_without_stopping() -> None:
    k = kin()
    k.follow(square())
    k.advance(5.0)  # halfway along the first leg, heading east
    k.follow([SimTarget(e_m=5.0, n_m=-10.0), SimTarget(e_m=0.0, n_m=-10.0)], start_index=0)
    assert k.state is RobotState.WALKING and k.index == 0
    k.advance(1.0)
    assert k.speed_m_s == 1.0 and math.isclose(k.heading_deg, 180.0)
    assert (k.e_m, k.n_m) == pytest.approx((5.0, -1.0))
    assert k.advance(100.0) == [0, 1]


def test_start_index_skips_reached_waypoints_and_may_complete_at_once() -> None:
    k = kin()
    k.follow(square(), start_index=2)
    assert k.advance(100.0) == [2, 3]
    k.follow(square(), start_index=4)
    assert k.state is RobotState.COMPLETED
    with pytest.raises(SimulationError, match="start_index"):
        k.follow(square(), start_index=5)


def test_battery_drains_and_a_flat_battery_is_a_fault() -> None:
    params = QuadrupedParams(speed_m_s=1.0, walk_runtime_h=0.01, stand_runtime_h=0.02)
    k = QuadrupedKinematics(params)
    k.follow([SimTarget(e_m=1000.0, n_m=0.0)])
    k.advance(18.0)  # half of the 36 s walking runtime
    assert k.battery_pct == pytest.approx(50.0)
    k.advance(100.0)
    assert k.state is RobotState.FAULT and k.battery_pct == 0.0
    assert "battery" in (k.last_error or "")
    assert k.e_m == pytest.approx(36.0)  # it sat down where the battery ran out


def test_parameters_are_checked() -> None:
    with pytest.raises(SimulationError, match="speed_m_s"):
        QuadrupedParams(speed_m_s=0.0)
    with pytest.raises(SimulationError, match="yaw_rate"):
        QuadrupedParams(yaw_rate_deg_s=-1.0)
    with pytest.raises(SimulationError, match="dt_s"):
        kin().advance(float("nan"))
    with pytest.raises(SimulationError, match="time_scale"):
        SimQuadruped(frame=FRAME, time_scale=0.0)


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def gps_route() -> GroundRoute:
    lat, lon, _ = FRAME.to_wgs84([0.0, 20.0], [10.0, 10.0], [0.0, 0.0])
    return GroundRoute(
        route_id="r",
        revision=0,
        robot_id="spot",
        waypoints=(
            GroundWaypoint(lat_deg=lat[0], lon_deg=lon[0], kind=WaypointKind.VIA),
            GroundWaypoint(
                lat_deg=lat[1],
                lon_deg=lon[1],
                kind=WaypointKind.VIEWPOINT,
                heading_deg=180.0,
                hold_s=2.0,
                task_id="t1",
            ),
        ),
    )


def test_backend_runs_on_scaled_time_and_reports_wgs84() -> None:
    clock = FakeClock()
    sim = SimQuadruped(frame=FRAME, time_scale=10.0, clock=clock)
    asyncio.run(sim.follow(gps_route(), start_index=0))
    clock.t += 1.0  # 10 simulated seconds at 1.2 m/s: 12 m along the first 10 m leg
    s = sim.status()
    assert s.time_s == pytest.approx(10.0) and s.waypoint_index == 1
    e, n = FRAME.to_en(s.lat_deg, s.lon_deg)
    assert (e, n) == pytest.approx((2.0, 10.0), abs=1e-6)
    assert s.heading_deg == pytest.approx(90.0)
    clock.t += 10.0
    s = sim.status()
    assert s.state is RobotState.COMPLETED and s.heading_deg == 180.0
    assert [i for _, i in sim.completed[("r", 0)]] == [0, 1]


def test_camera_source_gets_the_pose_and_no_camera_is_refused() -> None:
    clock = FakeClock()
    poses: list[GroundPose] = []

    def camera(pose: GroundPose) -> np.ndarray:
        poses.append(pose)
        return np.zeros((4, 6, 3), np.uint8)

    sim = SimQuadruped(frame=FRAME, start_en=(3.0, 4.0), start_heading_deg=45.0, camera=camera)
    frame = asyncio.run(sim.latest_frame())
    assert poses[0].e_m == 3.0 and poses[0].n_m == 4.0 and poses[0].heading_deg == 45.0
    assert poses[0].camera_height_m == 0.5 and frame.image.shape == (4, 6, 3)
    assert FRAME.to_en(frame.lat_deg, frame.lon_deg) == pytest.approx((3.0, 4.0), abs=1e-6)
    blind = SimQuadruped(frame=FRAME, clock=clock)
    with pytest.raises(NoCameraError, match="no camera"):
        asyncio.run(blind.latest_frame())


def test_sim_agent_restart_keeps_the_body_and_forgets_the_route() -> None:
    agent = start_sim_agent(frame=FRAME, time_scale=20.0, start_en=(1.0, 1.0))
    try:
        with httpx.Client(
            base_url=agent.base_url + "/v1", headers={"Authorization": f"Bearer {agent.token}"}
        ) as c:
            assert c.put("/route", json=gps_route().to_wire()).status_code == 200
            c.post("/hold")
            held = c.get("/status").json()
            agent.kill()
            with pytest.raises(httpx.TransportError):
                c.get("/status")
            agent.restart()
            fresh = c.get("/status").json()
    finally:
        agent.stop()
    assert held["state"] == "held" and held["route_id"] == "r"
    assert fresh["state"] == "idle" and fresh["route_id"] is None
    assert fresh["boot_id"] != held["boot_id"]
    assert (fresh["lat_deg"], fresh["lon_deg"]) == (held["lat_deg"], held["lon_deg"])
    assert fresh["heading_deg"] == held["heading_deg"]
    # Standing still drains slowly: a few simulated seconds passed between the two.
    assert fresh["battery_pct"] == pytest.approx(held["battery_pct"], abs=0.05)
