"""The simulated PX4 on the wire: what a MAVLink client sees, message by message.

A pymavlink ground station on a real loopback socket checks the facts of PX4.md:
identity and modes, the command protocol, the mission protocol with PX4's quirks, the
feasibility check after the acknowledgement, and flight.
"""

from __future__ import annotations

import math
import time

import pytest

from coglance.errors import SimulationError
from coglance.sim.px4 import GeofenceAction, SimulatedPX4, VehicleConfig, parse_mavlink_url
from coglance.sim.px4_mission import ProtocolTiming, crc32_items
from coglance.sim.px4_navigator import LandedState, MissionState
from coglance.sim.px4_wire import Px4Mode, mavlink
from tests.sim.mav_client import MavClient, vehicle_and_client

M = mavlink
NAN = math.nan
HOME = (47.397742, 8.545594)
FAST_MC = {"MISSION_CURRENT": 4.0}  # where PX4's 1 Hz is not what is tested


def wp(client: MavClient, seq: int, de: float = 0.0, dn: float = 0.0, **kw):  # type: ignore[no-untyped-def]
    """A waypoint ``de``/``dn`` metres east/north of home (small-angle), 10 m up."""
    lat = HOME[0] + dn / 111_200.0
    lon = HOME[1] + de / (111_200.0 * math.cos(math.radians(HOME[0])))
    return client.item(seq, x=round(lat * 1e7), y=round(lon * 1e7), **kw)


def test_heartbeat_identity_modes_and_autopilot_version() -> None:
    with vehicle_and_client() as (_v, c):
        hb = c.wait("HEARTBEAT")
        assert (hb.type, hb.autopilot, hb.mavlink_version) == (2, 12, 3)
        assert hb.base_mode == 0x1D and hb.custom_mode == 0x03040000  # AUTO.LOITER, disarmed
        assert hb.system_status == M.MAV_STATE_STANDBY
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        ver = c.wait("AUTOPILOT_VERSION", since=0.0)
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        # DO_SET_MODE p1=1 (custom), p2 main, p3 sub; the next heartbeat shows it.
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 3, 0) == 0
        t = time.monotonic()
        hb = c.wait("HEARTBEAT", since=t, timeout_s=2.0)
        assert hb.custom_mode == 0x00030000 and hb.base_mode == 0x51
        assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 99, 0) == M.MAV_RESULT_UNSUPPORTED
        assert c.command(M.MAV_CMD_CONDITION_YAW, 90) == M.MAV_RESULT_UNSUPPORTED
        assert c.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == M.MAV_RESULT_UNSUPPORTED


def test_position_appears_only_after_the_gps_fix() -> None:
    with vehicle_and_client(speedup=1.0, boot_delay_s=0.2, gps_fix_delay_s=1.2) as (_v, c):
        t0 = time.monotonic()
        first = c.wait("GLOBAL_POSITION_INT", since=0.0, timeout_s=3.0)
        home = c.wait("HOME_POSITION", since=0.0, timeout_s=3.0)
        assert c.log[0][0] < t0 + 0.2  # heartbeats already flowed before the fix
        assert abs(first.lat / 1e7 - HOME[0]) < 1e-6 and home.altitude == 488000
        sys = c.wait("SYS_STATUS", since=time.monotonic())
        assert sys.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
        assert sys.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK


def test_telemetry_flows_at_px4_like_rates() -> None:
    with vehicle_and_client() as (_v, c):
        c.wait("GLOBAL_POSITION_INT", since=0.0)
        t = time.monotonic()
        time.sleep(2.0)
        counts = {k: len(c.messages(k, t)) for k in (
            "HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "SYS_STATUS", "BATTERY_STATUS",
            "EXTENDED_SYS_STATE", "MISSION_CURRENT", "GPS_RAW_INT", "HOME_POSITION",
        )}  # fmt: skip
        assert 1 <= counts["HEARTBEAT"] <= 3
        assert 15 <= counts["GLOBAL_POSITION_INT"] <= 25 and 15 <= counts["ATTITUDE"] <= 25
        for k in ("SYS_STATUS", "BATTERY_STATUS", "EXTENDED_SYS_STATE", "MISSION_CURRENT"):
            assert 1 <= counts[k] <= 3, k
        assert counts["HOME_POSITION"] >= 1
        # SET_MESSAGE_INTERVAL changes a stream's rate.
        assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 1e5) == 0
        t = time.monotonic()
        time.sleep(1.0)
        assert len(c.messages("BATTERY_STATUS", t)) >= 7


def test_first_upload_after_boot_is_asked_with_the_legacy_request_then_request_int() -> None:
    with vehicle_and_client() as (v, c):
        items = [wp(c, i, de=2.0 * i) for i in range(5)]
        t = time.monotonic()
        ack = c.upload(items)
        assert ack.type == M.MAV_MISSION_ACCEPTED
        legacy = c.messages("MISSION_REQUEST", t)
        assert [m.seq for m in legacy] == [0]
        assert [m.seq for m in c.messages("MISSION_REQUEST_INT", t)] == [1, 2, 3, 4]
        # The checksum is in the ack and in MISSION_CURRENT.
        stored = v.stored_items()
        assert ack.opaque_id == crc32_items(stored) != 0
        mc = c.wait("MISSION_CURRENT", lambda m: m.mission_id == ack.opaque_id, timeout_s=3.0)
        assert mc.total == 5
        # The second upload after boot uses MISSION_REQUEST_INT from the start.
        t = time.monotonic()
        c.upload([wp(c, i, de=3.0 * i) for i in range(3)])
        assert not c.messages("MISSION_REQUEST", t)


def test_stalled_upload_is_re_requested_and_then_dropped_without_an_error_ack() -> None:
    timing = ProtocolTiming(retry_s=0.3, timeout_s=1.5)
    with vehicle_and_client(timing=timing) as (v, c):
        t = time.monotonic()
        c.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
        c.wait("STATUSTEXT", lambda m: b"Operation timeout" in m.text.encode(), since=t,
               timeout_s=4.0)  # fmt: skip
        reqs = [m for m in c.messages("MISSION_REQUEST", t) if m.seq == 0]
        assert 4 <= len(reqs) <= 7  # every ~0.3 s for 1.5 s
        assert not c.messages("MISSION_ACK", t)
        assert v.missions.state == "idle"


def test_out_of_sequence_items_are_ignored_and_the_expected_one_re_requested() -> None:
    with vehicle_and_client() as (v, c):
        items = [wp(c, i) for i in range(3)]
        t = time.monotonic()
        c.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
        c.wait("MISSION_REQUEST", since=t)
        c.send(items[2])  # out of sequence (an ITEM_INT: PX4 switches to int mode)
        t2 = time.monotonic()
        again = c.wait("MISSION_REQUEST_INT", since=t2, timeout_s=1.0)
        assert again.seq == 0 and v.missions.state == "getlist"
        # A new count while item 0 is still awaited restarts cleanly; the upload finishes.
        assert c.upload(items).type == M.MAV_MISSION_ACCEPTED


def test_refusals_as_px4_gives_them_and_the_old_mission_stays() -> None:
    with vehicle_and_client() as (v, c):
        assert c.upload([wp(c, i) for i in range(3)]).type == M.MAV_MISSION_ACCEPTED
        before = v.stored_items()
        t = time.monotonic()
        c.send(M.MAVLink_mission_count_message(1, 1, 20000, 0))
        ack = c.wait("MISSION_ACK", since=t)
        assert ack.type == M.MAV_MISSION_NO_SPACE
        yaw = c.item(1, frame=2, command=M.MAV_CMD_CONDITION_YAW, param1=90.0)
        ack = c.upload([wp(c, 0), yaw, wp(c, 2)])
        assert ack.type == M.MAV_MISSION_UNSUPPORTED
        terrain = wp(c, 1, frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
        assert c.upload([wp(c, 0), terrain]).type == M.MAV_MISSION_UNSUPPORTED_FRAME
        local = wp(c, 0, frame=M.MAV_FRAME_LOCAL_NED)
        assert c.upload([local]).type == M.MAV_MISSION_UNSUPPORTED_FRAME
        assert v.stored_items() == before
        # MISSION_COUNT 0 is accepted and clears.
        assert c.upload([]).type == M.MAV_MISSION_ACCEPTED and v.stored_items() == []


def test_a_download_of_count_zero_must_be_acknowledged() -> None:
    with vehicle_and_client() as (_v, c):
        c.download(ack=False)  # empty: count 0, and we "forget" the ack
        t = time.monotonic()
        c.send(M.MAVLink_mission_count_message(1, 1, 1, 0))
        busy = c.wait("MISSION_ACK", since=t)
        assert busy.type == M.MAV_MISSION_ERROR and c.text_seen("Busy", t)
        c.send(M.MAVLink_mission_ack_message(1, 1, 0, 0))  # the ack ends it
        assert c.upload([wp(c, 0)]).type == M.MAV_MISSION_ACCEPTED


def test_download_returns_items_as_px4_stores_them() -> None:
    with vehicle_and_client() as (_v, c):
        items = [wp(c, 0, param1=2.0, param2=1.5, param3=7.0, param4=-90.0)]
        items.append(c.item(1, frame=6, command=M.MAV_CMD_DO_SET_ROI_LOCATION, param1=3.0))
        c.upload(items)
        back = c.download()
        assert (back[0].param1, back[0].param2, back[0].param3) == (2.0, 1.5, 0.0)
        assert back[0].param4 == pytest.approx(270.0, abs=1e-4)  # yaw wrapped to [0, 360)
        assert back[0].current == 1 and back[1].current == 0
        assert back[1].param1 == 0.0 and back[1].command == M.MAV_CMD_DO_SET_ROI_LOCATION


def _fence_items(c: MavClient, half_m: float = 40.0) -> list:  # type: ignore[type-arg]
    corners = [(-half_m, -half_m), (half_m, -half_m), (half_m, half_m), (-half_m, half_m)]
    return [
        wp(c, i, de=e, dn=n, frame=5, command=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
           param1=4.0, mission_type=1, z=0.0)
        for i, (e, n) in enumerate(corners)
    ]  # fmt: skip


def test_accepted_is_not_valid_a_waypoint_outside_the_fence_is_rejected_afterwards() -> None:
    with vehicle_and_client() as (v, c):
        assert c.upload(_fence_items(c), mission_type=1).type == M.MAV_MISSION_ACCEPTED
        assert v.state().fence_active
        t = time.monotonic()
        ack = c.upload([wp(c, 0, de=5.0), wp(c, 1, de=10.0), wp(c, 2, de=70.0)])
        assert ack.type == M.MAV_MISSION_ACCEPTED
        text = c.wait("STATUSTEXT", lambda m: "Geofence violation" in m.text, since=t)
        assert text.text == "Geofence violation for waypoint 3"  # PX4 counts from 1
        mc = c.wait("MISSION_CURRENT", lambda m: m.mission_id == ack.opaque_id, since=t + 0.05)
        assert mc.mission_state == MissionState.NO_MISSION
        assert c.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_DENIED
        assert c.text_seen("Mission start denied! No valid mission", t)


def test_a_start_sent_right_after_the_ack_is_denied_and_works_a_moment_later() -> None:
    # Real time: the navigator checks ~0.1 s after the ack.
    with vehicle_and_client(speedup=1.0, boot_delay_s=0.1, gps_fix_delay_s=0.2) as (_v, c):
        c.wait("HOME_POSITION", since=0.0, timeout_s=3.0)
        ack = c.upload([c.item(0, command=M.MAV_CMD_NAV_TAKEOFF), wp(c, 1, de=5.0)])
        assert c.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_DENIED
        t = time.monotonic()

        def valid(m):  # type: ignore[no-untyped-def]
            return m.mission_id == ack.opaque_id and m.mission_state == MissionState.NOT_STARTED

        mc = c.wait("MISSION_CURRENT", valid, since=t, timeout_s=3.0)
        assert mc.total == 2
        assert c.command(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_ACCEPTED
        assert c.text_seen("Armed by mission start")
        hb = c.wait("HEARTBEAT", lambda m: m.base_mode & 0x80, timeout_s=2.0)
        assert hb.custom_mode == Px4Mode.AUTO_MISSION.custom_mode and hb.system_status == 4


def test_a_fence_that_does_not_contain_home_is_dropped() -> None:
    with vehicle_and_client() as (v, c):
        far = [
            wp(c, i, de=e + 500.0, dn=n, frame=5, mission_type=1, param1=4.0,
               command=M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
            for i, (e, n) in enumerate([(-10, -10), (10, -10), (10, 10), (-10, 10)])
        ]  # fmt: skip
        t = time.monotonic()
        assert c.upload(far, mission_type=1).type == M.MAV_MISSION_ACCEPTED
        assert c.text_seen("doesn't contain Home", t) and not v.state().fence_active
        vertex = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
        few = [wp(c, i, frame=5, mission_type=1, param1=2.0, command=vertex) for i in range(2)]
        assert c.upload(few, mission_type=1).type == M.MAV_MISSION_ERROR


def test_mission_flight_reports_reached_items_and_finishes_loitering() -> None:
    with vehicle_and_client(speedup=30.0, rates_hz=FAST_MC) as (v, c):
        c.wait("HOME_POSITION", since=0.0)
        items = [
            c.item(0, command=M.MAV_CMD_NAV_TAKEOFF, z=10.0),
            wp(c, 1, dn=10.0, z=10.0, command=M.MAV_CMD_DO_SET_ROI_LOCATION, param2=0.0),
            wp(c, 2, de=10.0, param1=2.0),
            wp(c, 3, de=-10.0),
            c.item(4, frame=2, command=M.MAV_CMD_DO_SET_ROI_NONE, param2=0.0),
        ]
        ack = c.upload(items)
        c.wait("MISSION_CURRENT", lambda m: m.mission_id == ack.opaque_id and m.mission_state == 2)
        t = time.monotonic()
        assert c.command(M.MAV_CMD_MISSION_START, 0, 0) == 0
        c.wait("STATUSTEXT", lambda m: "Mission finished, loitering" in m.text, since=t,
               timeout_s=20.0)  # fmt: skip
        reached, current = [], []
        for m in c.messages("MISSION_ITEM_REACHED", t):
            if not reached or reached[-1] != m.seq:
                reached.append(m.seq)
        for m in c.messages("MISSION_CURRENT", t):
            if not current or current[-1] != m.seq:
                current.append(m.seq)
        # As PX4 SITL: one report per navigator cycle, so a DO item run behind a reached
        # item is the one reported reached (takeoff 0 + ROI 1 -> 1, waypoint 3 +
        # ROI_NONE 4 -> 4), and a DO item is never current except at the mission's end.
        assert reached == [1, 2, 4]
        assert current == [0, 2, 3, 4]
        mc = c.wait("MISSION_CURRENT", since=time.monotonic(), timeout_s=2.0)
        assert mc.mission_state == MissionState.COMPLETE and mc.seq == 4
        hb = c.wait("HEARTBEAT", since=time.monotonic(), timeout_s=2.0)
        assert hb.custom_mode == Px4Mode.AUTO_LOITER.custom_mode
        p = v.pose()
        assert abs(p.e_m + 10.0) < 1.0 and abs(p.u_m - 10.0) < 0.8
        assert v.state().roi is None


def test_kinematics_speed_limits_roi_yaw_and_the_time_scale() -> None:
    with vehicle_and_client(speedup=15.0, rates_hz=FAST_MC) as (v, c):
        c.wait("HOME_POSITION", since=0.0)
        roi = wp(c, 0, dn=30.0, z=0.0, command=M.MAV_CMD_DO_SET_ROI_LOCATION, param2=0.0)
        ack = c.upload([c.item(0, command=M.MAV_CMD_NAV_TAKEOFF, z=10.0),
                        wp(c, 1, dn=30.0, z=0.0, command=M.MAV_CMD_DO_SET_ROI_LOCATION,
                           param2=0.0),
                        wp(c, 2, de=40.0, z=10.0, param1=3.0)])  # fmt: skip
        del roi
        c.wait("MISSION_CURRENT", lambda m: m.mission_id == ack.opaque_id and m.mission_state == 2)
        assert c.command(M.MAV_CMD_MISSION_START, 0, 0) == 0
        t_wall, p0 = time.monotonic(), v.pose()
        samples = []
        while time.monotonic() - t_wall < 1.6:
            samples.append(v.pose())
            time.sleep(0.05)
        sim_elapsed = samples[-1].time_s - p0.time_s
        assert sim_elapsed == pytest.approx(15.0 * (time.monotonic() - t_wall), rel=0.2)
        assert max(math.hypot(s.ve_m_s, s.vn_m_s) for s in samples) <= 5.0 + 1e-6
        assert max(s.vu_m_s for s in samples) <= 3.0 + 1e-6
        at = [s for s in samples if math.hypot(s.e_m - 40.0, s.n_m) < 1.0]
        assert at, "did not reach the waypoint"
        bearing_to_roi = math.degrees(math.atan2(0.0 - at[-1].e_m, 30.0 - at[-1].n_m)) % 360
        assert abs((at[-1].yaw_deg - bearing_to_roi + 180) % 360 - 180) < 12.0
        assert at[-1].camera_pitch_deg == -45.0
        assert v.state().battery_remaining < 1.0


def test_in_flight_upload_keeps_the_index_clamped_unless_an_item_is_flagged() -> None:
    """PX4's rules (observed on PX4 SITL, ``coglance sim fidelity``): with no item
    flagged ``current`` the old index is kept, clamped to the new length; a flagged
    item becomes current at once; the old mission's ROI is dropped either way."""
    with vehicle_and_client(speedup=15.0, rates_hz=FAST_MC) as (v, c):
        c.wait("HOME_POSITION", since=0.0)
        first = [
            c.item(0, command=M.MAV_CMD_NAV_TAKEOFF, z=10.0),
            wp(c, 1, dn=20.0, z=0.0, command=M.MAV_CMD_DO_SET_ROI_LOCATION, param2=0.0),
        ]
        first += [wp(c, i, de=4.0 * i, param1=5.0) for i in range(2, 6)]  # fmt: skip
        ack = c.upload(first)
        c.wait("MISSION_CURRENT", lambda m: m.mission_id == ack.opaque_id and m.mission_state == 2)
        c.command(M.MAV_CMD_MISSION_START, 0, 0)
        c.wait("MISSION_CURRENT", lambda m: m.seq == 4, timeout_s=10.0)
        assert v.state().roi is not None
        ack2 = c.upload([c.item(0, command=M.MAV_CMD_NAV_TAKEOFF, z=10.0, current=0),
                         wp(c, 1, dn=-5.0), wp(c, 2, dn=-10.0, param1=30.0)])  # fmt: skip
        mc = c.wait("MISSION_CURRENT", lambda m: m.mission_id == ack2.opaque_id)
        assert mc.seq == 2 and mc.total == 3  # kept index 4, clamped to the new length
        s = v.state()
        assert s.mode is Px4Mode.AUTO_MISSION and s.roi is None
        ack3 = c.upload([c.item(0, command=M.MAV_CMD_NAV_TAKEOFF, z=10.0, current=0),
                         wp(c, 1, dn=-6.0, current=1, param1=30.0),
                         wp(c, 2, dn=-10.0)])  # fmt: skip
        mc = c.wait("MISSION_CURRENT", lambda m: m.mission_id == ack3.opaque_id)
        assert mc.seq == 1  # the flagged item, at once
        # MISSION_SET_CURRENT moves it (the message, not the unsupported command).
        t = time.monotonic()
        c.send(c.codec.mission_set_current_encode(1, 1, 2))
        c.wait("MISSION_CURRENT", lambda m: m.seq == 2 and m.mission_id == ack3.opaque_id,
               since=t)  # fmt: skip


def test_rtl_lands_and_disarms_and_geofence_breach_takes_the_configured_action() -> None:
    with vehicle_and_client(speedup=40.0) as (v, c):
        c.wait("HOME_POSITION", since=0.0)
        c.upload(_fence_items(c, 40.0), mission_type=1)
        v.set_params(gf_action=GeofenceAction.RETURN, rtl_return_alt_m=15.0)
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert c.command(M.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, 488.0 + 8.0) == 0
        c.wait("HEARTBEAT", lambda m: m.custom_mode == Px4Mode.AUTO_LOITER.custom_mode and
               v.pose().u_m > 7.5, timeout_s=10.0)  # fmt: skip
        t = time.monotonic()
        v.inject_breach()
        c.wait("STATUSTEXT", lambda m: "approaching or outside geofence" in m.text, since=t)
        c.wait("HEARTBEAT", lambda m: m.custom_mode == Px4Mode.AUTO_RTL.custom_mode, since=t)
        c.wait("STATUSTEXT", lambda m: "Disarmed by landing" in m.text, since=t, timeout_s=20.0)
        assert c.text_seen("Landing detected", t) and c.text_seen("RTL: start return", t)
        s = v.state()
        assert not s.armed and s.landed_state is LandedState.ON_GROUND
        assert math.hypot(v.pose().e_m, v.pose().n_m) < 0.5
        assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0


def test_link_cut_hook_and_urls() -> None:
    with vehicle_and_client() as (v, c):
        v.cut_link()
        time.sleep(0.1)
        t = time.monotonic()
        time.sleep(1.3)
        assert not c.messages("HEARTBEAT", t)
        v.cut_link(False)
        c.wait("HEARTBEAT", since=time.monotonic(), timeout_s=2.0)
    assert parse_mavlink_url("udpout:127.0.0.1:14540") == ("udpout", "127.0.0.1", 14540)
    assert parse_mavlink_url("udpin://0.0.0.0:14580") == ("udpin", "0.0.0.0", 14580)
    with pytest.raises(SimulationError, match="udpout:HOST:PORT"):
        parse_mavlink_url("tcp://x:1")
    with pytest.raises(SimulationError, match="speedup"):
        VehicleConfig(speedup=0.0)


def test_udpin_waits_for_a_client_to_dial_in() -> None:
    v = SimulatedPX4(VehicleConfig(mavlink="udpin:127.0.0.1:0", speedup=20.0)).start()
    c = MavClient()
    try:
        host, port = v.address
        c.peer = (host, port)
        time.sleep(0.3)
        assert not c.messages("HEARTBEAT")  # nobody to send to yet
        c.send(c.codec.heartbeat_encode(6, 8, 0, 0, 4, 3))
        c.wait("HEARTBEAT", timeout_s=2.0)
    finally:
        v.stop()
        c.close()
