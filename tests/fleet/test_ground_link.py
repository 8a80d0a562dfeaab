"""GroundLink against a simulated quadruped agent over real HTTP on loopback."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from coglance.errors import LinkError, LinkTimeout, UploadRejected
from coglance.fleet.ground_api import RobotState, RouteResult
from coglance.fleet.ground_link import CameraUnavailable, GroundLink, GroundStatus
from coglance.sim.quadruped import SimAgent, start_sim_agent
from tests.fleet.ground_scenarios import FRAME, RecordingCamera, patrol, replan

pytestmark = pytest.mark.asyncio

#: Simulated seconds per wall second: patrol() (~60 m, 3 turns, 3 s of holds) takes
#: about 65 simulated seconds, i.e. ~1.6 s of wall time.
SPEEDUP = 40.0


@pytest.fixture
def agent() -> Iterator[SimAgent]:
    a = start_sim_agent(frame=FRAME, time_scale=SPEEDUP, robot_id="spot")
    yield a
    a.stop()


def link_to(agent: SimAgent, **kw) -> GroundLink:
    kw.setdefault("retries", 6)
    kw.setdefault("backoff_s", 0.05)
    return GroundLink(agent.base_url, token=agent.token, frame=FRAME, **kw)


async def statuses_until_completed(link: GroundLink) -> list[GroundStatus]:
    """Every status of a 50 Hz stream up to and including the first completed one."""
    seen: list[GroundStatus] = []
    async with asyncio.timeout(20):
        async for st in link.status_stream(rate_hz=50):
            seen.append(st)
            if st.completed:
                return seen
    raise AssertionError("unreachable")


async def test_push_and_walk_to_completion_with_progress_in_order(agent) -> None:
    route = patrol(1)
    async with link_to(agent) as link:
        pushed = await link.push_route(route)
        assert pushed.result is RouteResult.APPLIED and pushed.waypoint_count == len(route) == 9
        seen = await statuses_until_completed(link)
    indices = [s.waypoint_index for s in seen]
    assert indices == sorted(indices), "progress went backwards"
    assert indices[-1] == 9 and len(set(indices)) >= 5
    assert {s.state for s in seen} >= {RobotState.WALKING, RobotState.COMPLETED}
    times = [s.time_s for s in seen]
    assert times == sorted(times)
    last = seen[-1]
    # It stands on the last viewpoint, facing its heading (the occlusion).
    assert (last.e_m, last.n_m) == pytest.approx((0.0, 15.0), abs=1e-6)
    assert last.heading_deg == pytest.approx(270.0)
    assert last.route_id == route.route_id and last.revision == 1
    assert 99.0 < last.battery_pct < 100.0
    # Every waypoint was completed exactly once, in order.
    assert [i for _, i in agent.backend.completed[("site-a/spot", 1)]] == list(range(9))


async def test_resending_is_idempotent_and_an_old_revision_is_refused(agent) -> None:
    async with link_to(agent) as link:
        await link.push_route(patrol(2))
        again = await link.push_route(patrol(2))
        assert again.result is RouteResult.UNCHANGED
        with pytest.raises(UploadRejected, match="older than the installed revision 2") as exc:
            await link.push_route(patrol(1))
        assert exc.value.result == "stale_revision"
        st = await link.status()
        assert st.revision == 2


async def test_replan_mid_route_continues_without_stopping(agent) -> None:
    async with link_to(agent) as link:
        await link.push_route(patrol(1))
        # Any moment while walking the old route's first legs will do.
        st = await link.wait_for(
            lambda s: 1 <= (s.waypoint_index or 0) <= 6 and s.state is RobotState.WALKING,
            timeout_s=10,
            what="walking the old route",
        )
        switch_index = st.waypoint_index
        new = replan(2)
        pushed = await link.push_route(new)
        assert pushed.result is RouteResult.APPLIED and pushed.waypoint_index == 0
        after = await statuses_until_completed(link)
    assert all(s.revision == 2 for s in after)
    # Until the first new waypoint is reached the robot never stood still.
    first_leg = [s for s in after if s.waypoint_index == 0]
    assert first_leg and all(s.state is RobotState.WALKING and s.speed_m_s > 0 for s in first_leg)
    assert all(s.state not in (RobotState.IDLE, RobotState.HELD) for s in after)
    done_old = [i for _, i in agent.backend.completed[("site-a/spot", 1)]]
    done_new = [i for _, i in agent.backend.completed[("site-a/spot", 2)]]
    assert max(done_old, default=-1) < switch_index, "walked on with the old revision"
    assert done_new == list(range(len(new)))
    assert (after[-1].e_m, after[-1].n_m) == pytest.approx((0.0, 15.0), abs=1e-6)


async def test_hold_stops_the_robot_and_resume_carries_on(agent) -> None:
    async with link_to(agent) as link:
        await link.push_route(patrol(1))
        await link.wait_for(lambda s: (s.waypoint_index or 0) >= 1, timeout_s=10)
        held = await link.hold()
        assert held.state is RobotState.HELD and held.speed_m_s == 0.0
        await asyncio.sleep(0.3)  # 12 simulated seconds
        still = await link.status()
        assert still.state is RobotState.HELD
        assert (still.e_m, still.n_m) == pytest.approx((held.e_m, held.n_m), abs=1e-9)
        assert still.waypoint_index == held.waypoint_index
        assert (await link.hold()).state is RobotState.HELD  # idempotent
        resumed = await link.resume()
        assert resumed.state is RobotState.WALKING
        done = await link.wait_for(lambda s: s.completed, timeout_s=20)
        assert done.waypoint_index == 9


async def test_agent_restart_mid_route_is_detected_and_the_route_resumes(agent) -> None:
    route = patrol(1)
    async with link_to(agent) as link:
        await link.push_route(route)
        before = await link.wait_for(lambda s: 4 <= (s.waypoint_index or 0) <= 6, timeout_s=10)
        seen_index = before.waypoint_index
        boot = before.boot_id
        agent.kill()
        # The agent comes back 0.3 s later; the link's retries bridge the gap.
        timer = threading.Timer(0.3, agent.restart)
        timer.start()
        try:
            st = await link.status()
        finally:
            timer.join()
        assert link.recoveries == 1
        assert st.boot_id != boot and st.route_id == route.route_id and st.revision == 1
        assert st.waypoint_index >= seen_index
        done = await link.wait_for(lambda s: s.completed, timeout_s=20)
    assert done.waypoint_index == len(route)
    resumed = [i for _, i in agent.backend.completed[(route.route_id, 1)]]
    # The new agent walked on from the first waypoint the link had not seen reached.
    assert resumed == list(range(seen_index, len(route)))


async def test_an_agent_that_comes_back_without_the_route_gets_it_again(agent) -> None:
    async with link_to(agent) as link:
        await link.push_route(patrol(3))
        await link.wait_for(lambda s: (s.waypoint_index or 0) >= 2, timeout_s=10)
        agent.restart()  # immediately up again, empty
        st = await link.status()
        assert st.revision == 3 and link.recoveries == 1
        # A recovered link keeps no false memory: re-pushing the same revision is a no-op.
        assert (await link.push_route(patrol(3))).result is RouteResult.UNCHANGED


async def test_a_newer_revision_from_elsewhere_is_not_overwritten(agent) -> None:
    async with link_to(agent) as link, link_to(agent) as other:
        await link.push_route(patrol(1))
        await other.push_route(replan(2))
        st = await link.status()
        assert st.revision == 2 and link.recoveries == 0


async def test_frames_come_through_the_link_with_their_pose() -> None:
    camera = RecordingCamera(height=30, width=40)
    agent = start_sim_agent(frame=FRAME, camera=camera, start_en=(7.0, 8.0), start_heading_deg=90.0)
    try:
        async with link_to(agent) as link:
            frame = await link.latest_frame()
    finally:
        agent.stop()
    assert frame.image.shape == (30, 40, 3) and frame.image.dtype == np.uint8
    assert np.array_equal(frame.image, RecordingCamera(30, 40)(camera.poses[0]))
    assert (frame.e_m, frame.n_m) == pytest.approx((7.0, 8.0), abs=1e-6)
    assert frame.heading_deg == 90.0 and frame.camera_height_m == 0.5


async def test_no_camera_raises_camera_unavailable_without_retrying(agent) -> None:
    async with link_to(agent, sleep=_forbid_sleep) as link:
        with pytest.raises(CameraUnavailable, match="no camera is attached"):
            await link.latest_frame()


async def test_wrong_token_is_a_link_error_not_retried(agent) -> None:
    async with GroundLink(agent.base_url, token="nope", sleep=_forbid_sleep) as link:
        with pytest.raises(LinkError, match=r"401 unauthorized.*check the agent token"):
            await link.status()
        with pytest.raises(LinkError, match="401"):
            await link.push_route(patrol(1))


async def test_invalid_route_from_the_agent_names_the_waypoint(agent) -> None:
    """A route valid for the planner but not for this agent (robot id) is refused."""
    bad = patrol(1)
    bad = type(bad)(route_id=bad.route_id, revision=1, robot_id="rover", waypoints=bad.waypoints)
    async with link_to(agent) as link:
        with pytest.raises(UploadRejected, match="robot_id: this agent drives 'spot'"):
            await link.push_route(bad)
        assert (await link.status()).route_id is None


async def test_an_unreachable_agent_fails_after_the_retries() -> None:
    agent = start_sim_agent(frame=FRAME)
    url = agent.base_url
    agent.stop()  # nothing listens on the port now
    sleeps: list[float] = []

    async def fake_sleep(s: float) -> None:
        sleeps.append(s)

    async with GroundLink(
        url, token="t", retries=5, backoff_s=0.1, backoff_max_s=0.5, sleep=fake_sleep
    ) as link:
        with pytest.raises(LinkError, match=r"connection failed.*after 6 attempt") as exc:
            await link.push_route(patrol(1))
    assert not isinstance(exc.value, LinkTimeout)
    assert sleeps == [0.1, 0.2, 0.4, 0.5, 0.5]


# -- retry policy, through a mock transport (no sockets) --------------------------------------
def scripted(responses: list) -> tuple[httpx.MockTransport, list[httpx.Request]]:
    requests: list[httpx.Request] = []

    def handle(request: httpx.Request) -> httpx.Response:
        requests.append(request)
        item = responses[min(len(requests) - 1, len(responses) - 1)]
        if isinstance(item, Exception):
            raise item
        return item

    return httpx.MockTransport(handle), requests


def accepted(revision: int = 1) -> httpx.Response:
    return httpx.Response(
        200,
        json={
            "route_id": "site-a/spot",
            "revision": revision,
            "result": "applied",
            "waypoint_count": 9,
            "waypoint_index": 0,
        },
    )


async def test_5xx_and_timeouts_are_retried_with_backoff_then_succeed() -> None:
    transport, requests = scripted(
        [
            httpx.ConnectError("refused"),
            httpx.ReadTimeout("slow"),
            httpx.Response(503, json={"error": "busy", "message": "busy", "retryable": True}),
            httpx.Response(502, text="bad gateway"),
            accepted(),
        ]
    )
    sleeps: list[float] = []

    async def fake_sleep(s: float) -> None:
        sleeps.append(s)

    async with GroundLink(
        "http://robot:8080", token="t", transport=transport, sleep=fake_sleep, backoff_s=0.1
    ) as link:
        result = await link.push_route(patrol(1))
    assert result.attempts == 5 and sleeps == [0.1, 0.2, 0.4, 0.8]
    # Every attempt re-sent the same body with the token: safe, the agent is idempotent.
    assert len({r.content for r in requests}) == 1
    assert all(r.headers["authorization"] == "Bearer t" for r in requests)
    assert requests[0].url.path == "/v1/route" and requests[0].method == "PUT"


async def test_timeouts_to_the_end_raise_link_timeout_naming_the_request() -> None:
    transport, requests = scripted([httpx.ReadTimeout("slow")])
    async with GroundLink(
        "http://robot:8080", token="t", transport=transport, retries=2, sleep=_no_sleep
    ) as link:
        with pytest.raises(
            LinkTimeout, match=r"PUT /v1/route \(site-a/spot rev 1\).*timed out.*3 attempt"
        ):
            await link.push_route(patrol(1))
    assert len(requests) == 3


async def test_4xx_and_non_retryable_5xx_are_not_retried() -> None:
    refusal = httpx.Response(
        422,
        json={
            "error": "invalid_request",
            "message": "waypoints[7].lat_deg: Input should be less than or equal to 90",
            "field": "waypoints[7].lat_deg",
            "retryable": False,
        },
    )
    transport, requests = scripted([refusal])
    async with GroundLink(
        "http://robot:8080", token="t", transport=transport, sleep=_forbid_sleep
    ) as link:
        with pytest.raises(UploadRejected, match=r"waypoints\[7\]\.lat_deg") as exc:
            await link.push_route(patrol(1))
    assert exc.value.item_index == 7 and exc.value.result == "invalid_request"
    assert len(requests) == 1
    fatal = httpx.Response(
        500, json={"error": "camera_error", "message": "bad image", "retryable": False}
    )
    transport, requests = scripted([fatal])
    async with GroundLink(
        "http://robot:8080", token="t", transport=transport, sleep=_forbid_sleep
    ) as link:
        with pytest.raises(LinkError, match="camera_error"):
            await link.latest_frame()
    assert len(requests) == 1


async def test_a_malformed_answer_is_a_link_error() -> None:
    transport, _ = scripted([httpx.Response(200, json={"state": "flying"})])
    async with GroundLink("http://robot:8080", token="t", transport=transport) as link:
        with pytest.raises(LinkError, match="not a valid StatusBody"):
            await link.status()


async def _no_sleep(_: float) -> None:
    return None


async def _forbid_sleep(_: float) -> None:
    raise AssertionError("the link retried a request it must not retry")
