"""The ground agent's HTTP API over real sockets: auth, validation, revisions, frames."""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from typing import Any

import cv2
import httpx
import numpy as np
import pytest

from coglance.errors import UploadRejected
from coglance.fleet.ground import MAX_WAYPOINTS
from coglance.fleet.ground_agent import MAX_BODY_BYTES, AgentConfigError, RouteBook, create_app
from coglance.fleet.ground_api import RouteResult
from coglance.fleet.ground_server import (
    AgentServer,
    check_listen_address,
    is_loopback,
    parse_listen,
    read_token_file,
)
from coglance.sim.quadruped import SimAgent, SimQuadruped, start_sim_agent
from tests.fleet.ground_scenarios import FRAME, RecordingCamera, patrol, replan, wire_route


def client(agent: SimAgent, token: str | None = "agent") -> httpx.Client:
    headers = {}
    if token is not None:
        headers["Authorization"] = f"Bearer {agent.token if token == 'agent' else token}"
    return httpx.Client(base_url=agent.base_url + "/v1", headers=headers, timeout=5.0)


@pytest.fixture
def agent() -> Iterator[SimAgent]:
    a = start_sim_agent(frame=FRAME, time_scale=1.0, robot_id="spot")
    yield a
    a.stop()


@pytest.fixture(scope="module")
def idle_agent() -> Iterator[SimAgent]:
    """An agent no test gives a valid route to."""
    a = start_sim_agent(frame=FRAME, robot_id="spot")
    yield a
    a.stop()


@pytest.fixture(scope="module")
def walking_agent() -> Iterator[tuple[SimAgent, httpx.Client]]:
    """One agent walking patrol rev 1 for all the malformed-request tests."""
    a = start_sim_agent(frame=FRAME, time_scale=1.0, robot_id="spot")
    c = client(a)
    assert c.put("/route", json=wire_route()).status_code == 200
    yield a, c
    c.close()
    a.stop()


def installed(a: SimAgent) -> tuple[str, int, str]:
    book: RouteBook = a.server.app.state.route_book
    assert book.route is not None
    return book.route.route_id, book.route.revision, book.route.digest()


# -- authentication -----------------------------------------------------------------------
ENDPOINTS = [
    ("GET", "/status", None),
    ("PUT", "/route", wire_route()),
    ("POST", "/hold", None),
    ("POST", "/resume", None),
    ("GET", "/frame", None),
]


@pytest.mark.parametrize(("method", "path", "body"), ENDPOINTS)
@pytest.mark.parametrize("token", [None, "wrong-token"])
def test_every_endpoint_needs_the_token(idle_agent, method, path, body, token) -> None:
    agent = idle_agent
    with client(agent, token) as c:
        r = c.request(method, path, json=body)
    assert r.status_code == 401, r.text
    assert r.headers["www-authenticate"] == "Bearer"
    err = r.json()
    assert err["error"] == "unauthorized" and err["field"] == "Authorization"
    assert ("required" if token is None else "wrong") in err["message"]
    # Nothing happened to the robot.
    assert agent.server.app.state.route_book.route is None


def test_bad_scheme_and_bad_body_without_token_are_401_not_422(idle_agent) -> None:
    agent = idle_agent
    with httpx.Client(base_url=agent.base_url + "/v1") as c:
        assert (
            c.get("/status", headers={"Authorization": f"Basic {agent.token}"}).status_code == 401
        )
        r = c.put("/route", content=b"{not json", headers={"Content-Type": "application/json"})
        assert r.status_code == 401


def test_right_token_works_and_the_schema_is_public(idle_agent) -> None:
    agent = idle_agent
    with client(agent) as c:
        st = c.get("/status").json()
    assert st["state"] == "idle" and st["route_id"] is None and st["backend"] == "sim"
    assert st["api_version"] == 1 and st["robot_id"] == "spot"
    with httpx.Client(base_url=agent.base_url) as anon:
        schema = anon.get("/v1/openapi.json").json()
    assert set(schema["paths"]) == {
        "/v1/route",
        "/v1/status",
        "/v1/hold",
        "/v1/resume",
        "/v1/frame",
    }
    assert "HTTPBearer" in schema["components"]["securitySchemes"]


# -- malformed routes -----------------------------------------------------------------------
def wp(i: int, **fields: Any) -> dict[str, Any]:
    body = wire_route()
    body["waypoints"][i] = {**body["waypoints"][i], **fields}
    return body


def without(key: str) -> dict[str, Any]:
    body = wire_route()
    del body[key]
    return body


VIEWPOINT = 2  # patrol(): waypoints 0 and 1 are via points, 2 is the first viewpoint
MALFORMED = {
    "latitude out of range": (wp(0, lat_deg=95.0), "waypoints[0].lat_deg", "less than"),
    "longitude out of range": (wp(1, lon_deg=-200.0), "waypoints[1].lon_deg", "greater than"),
    "latitude as a string": (wp(0, lat_deg="47.39"), "waypoints[0].lat_deg", "number"),
    "latitude as a boolean": (wp(0, lat_deg=True), "waypoints[0].lat_deg", "number"),
    "latitude null": (wp(0, lat_deg=None), "waypoints[0].lat_deg", "number"),
    "heading out of range": (wp(VIEWPOINT, heading_deg=360.0), "heading_deg", "less than"),
    "negative hold": (wp(VIEWPOINT, hold_s=-1.0), "hold_s", "greater than"),
    "viewpoint without heading": (
        wp(VIEWPOINT, heading_deg=None),
        f"waypoints[{VIEWPOINT}]",
        "needs heading_deg",
    ),
    "via with a heading": (wp(0, heading_deg=10.0), "waypoints[0]", "via waypoint"),
    "unknown kind": (wp(0, kind="teleport"), "waypoints[0].kind", "viewpoint"),
    "unknown waypoint key": (wp(0, alt_m=3.0), "waypoints[0].alt_m", "not permitted"),
    "empty waypoint list": (wire_route(waypoints=[]), "waypoints", "at least 1"),
    "waypoints not a list": (wire_route(waypoints={"a": 1}), "waypoints", "list"),
    "too many waypoints": (
        wire_route(waypoints=wire_route()["waypoints"][:1] * (MAX_WAYPOINTS + 1)),
        "waypoints",
        "at most",
    ),
    "missing waypoints": (without("waypoints"), "waypoints", "required"),
    "missing route id": (without("route_id"), "route_id", "required"),
    "bad route id": (wire_route(route_id="has space"), "route_id", "pattern"),
    "negative revision": (wire_route(revision=-1), "revision", "greater than"),
    "fractional revision": (wire_route(revision=1.5), "revision", "integer"),
    "revision as a string": (wire_route(revision="2"), "revision", "integer"),
    "unknown top-level key": (wire_route(speed_m_s=9), "speed_m_s", "not permitted"),
    "start index past the end": (wire_route(start_index=10), "start_index", "past the last"),
    "another robot's route": (wire_route(robot_id="rover"), "robot_id", "drives 'spot'"),
    "not an object": ([1, 2, 3], "body", "object"),
}


@pytest.mark.parametrize(("body", "field", "words"), MALFORMED.values(), ids=MALFORMED.keys())
def test_malformed_route_is_refused_naming_the_field_and_changes_nothing(
    walking_agent, body, field, words
) -> None:
    a, c = walking_agent
    before = installed(a)
    targets = a.backend.kinematics.targets
    r = c.put("/route", json=body)
    assert r.status_code == 422, r.text
    err = r.json()
    assert err["error"] == "invalid_request" and not err["retryable"]
    assert field in err["field"], err
    assert field in err["message"] and words in err["message"], err["message"]
    assert installed(a) == before and a.backend.kinematics.targets is targets
    st = c.get("/status").json()
    assert (st["route_id"], st["revision"], st["state"]) == ("site-a/spot", 1, "walking")


@pytest.mark.parametrize(
    ("raw", "words"),
    [
        (b'{"route_id": "x", "revision": ', "not valid JSON"),
        (b"", "required"),
        (json.dumps(wp(0, lat_deg=float("nan"))).encode(), "finite"),
    ],
    ids=["truncated JSON", "empty body", "NaN latitude"],
)
def test_unparseable_bodies_are_refused_too(walking_agent, raw, words) -> None:
    a, c = walking_agent
    before = installed(a)
    r = c.put("/route", content=raw, headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and words in r.json()["message"], r.text
    assert installed(a) == before


def test_an_oversized_body_is_refused_before_parsing(walking_agent) -> None:
    a, c = walking_agent
    before = installed(a)
    r = c.put(
        "/route", content=b" " * (MAX_BODY_BYTES + 1), headers={"Content-Type": "application/json"}
    )
    assert r.status_code == 413 and r.json()["error"] == "body_too_large"
    assert installed(a) == before


def test_unknown_paths_and_methods_answer_in_the_error_format(walking_agent) -> None:
    _, c = walking_agent
    assert c.get("/nope").json()["error"] == "not_found"
    r = c.delete("/route")
    assert r.status_code == 405 and r.json()["error"] == "method_not_allowed"


# -- revisions ------------------------------------------------------------------------------
def test_route_puts_are_idempotent_and_revisions_only_go_forward(agent) -> None:
    with client(agent) as c:
        first = c.put("/route", json=patrol(2).to_wire())
        assert first.status_code == 200 and first.json()["result"] == "applied"
        again = c.put("/route", json=patrol(2).to_wire())
        assert again.status_code == 200 and again.json()["result"] == "unchanged"
        stale = c.put("/route", json=patrol(1).to_wire())
        assert stale.status_code == 409
        assert stale.json()["error"] == "stale_revision" and stale.json()["field"] == "revision"
        assert "older than the installed revision 2" in stale.json()["message"]
        clash = c.put("/route", json={**replan(2).to_wire()})
        assert clash.status_code == 409 and clash.json()["error"] == "revision_conflict"
        assert installed(agent)[:2] == ("site-a/spot", 2)
        newer = c.put("/route", json=replan(3).to_wire())
        assert newer.json()["result"] == "applied" and newer.json()["waypoint_count"] == len(
            replan(3)
        )
        other = c.put("/route", json=patrol(0, route_id="site-b/spot").to_wire())
        assert other.json()["result"] == "applied"
        assert installed(agent)[:2] == ("site-b/spot", 0)


def test_route_book_rules_directly() -> None:
    book = RouteBook()
    assert book.decide(patrol(5)) is RouteResult.APPLIED
    book.commit(patrol(5))
    assert book.decide(patrol(5)) is RouteResult.UNCHANGED
    assert book.decide(patrol(6)) is RouteResult.APPLIED
    with pytest.raises(UploadRejected, match="older") as exc:
        book.decide(patrol(4))
    assert exc.value.code == "stale_revision" and exc.value.field == "revision"
    with pytest.raises(UploadRejected, match="different waypoints"):
        book.decide(replan(5))


# -- frames ---------------------------------------------------------------------------------
def test_frame_comes_with_the_pose_it_was_taken_from() -> None:
    camera = RecordingCamera()
    a = start_sim_agent(
        frame=FRAME, camera=camera, start_en=(5.0, -3.0), start_heading_deg=30.0, time_scale=1.0
    )
    try:
        with client(a) as c:
            r = c.get("/frame")
            jpeg = c.get("/frame", params={"encoding": "jpeg", "quality": 80})
            bad = c.get("/frame", params={"encoding": "bmp"})
    finally:
        a.stop()
    assert r.status_code == 200, r.text
    f = r.json()
    pose = camera.poses[0]
    img = cv2.imdecode(np.frombuffer(base64.b64decode(f["data_b64"]), np.uint8), cv2.IMREAD_COLOR)
    expected = RecordingCamera()(pose)
    assert np.array_equal(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), expected)  # PNG is lossless
    assert (f["width"], f["height"]) == (32, 24) and f["encoding"] == "png"
    assert FRAME.to_en(f["lat_deg"], f["lon_deg"]) == pytest.approx((5.0, -3.0), abs=1e-6)
    assert f["heading_deg"] == 30.0 and f["camera_height_m"] == 0.5 and f["time_s"] == pose.time_s
    assert jpeg.status_code == 200 and base64.b64decode(jpeg.json()["data_b64"])[:2] == b"\xff\xd8"
    assert bad.status_code == 422 and bad.json()["field"] == "encoding"


def test_no_camera_is_a_clear_503_never_a_fake_image(idle_agent) -> None:
    agent = idle_agent
    with client(agent) as c:
        r = c.get("/frame")
    assert r.status_code == 503
    err = r.json()
    assert err["error"] == "no_camera" and not err["retryable"]
    assert "no camera is attached" in err["message"]


def test_a_broken_camera_is_a_500_and_the_agent_keeps_serving() -> None:
    a = start_sim_agent(frame=FRAME, camera=lambda pose: np.zeros((4, 4), np.float32))
    try:
        with client(a) as c:
            r = c.get("/frame")
            assert r.status_code == 500 and r.json()["error"] == "camera_error"
            assert "expected RGB uint8" in r.json()["message"]
            assert c.get("/status").status_code == 200
    finally:
        a.stop()


# -- serving rules ----------------------------------------------------------------------------
def test_no_token_is_refused_off_loopback() -> None:
    for host in ("127.0.0.1", "127.0.0.5", "::1", "localhost"):
        assert is_loopback(host)
        check_listen_address(host, None)
    for host in ("0.0.0.0", "192.168.1.20", "::", "robot.local"):
        assert not is_loopback(host)
        with pytest.raises(AgentConfigError, match="without a token"):
            check_listen_address(host, None)
        check_listen_address(host, "secret")
    with pytest.raises(AgentConfigError, match="without a token"):
        AgentServer(lambda: None, host="0.0.0.0", token=None)


def test_listen_addresses_parse() -> None:
    assert parse_listen("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_listen("[::1]:0") == ("::1", 0)
    for bad in ("8080", "host:", "host:99999", ":80"):
        with pytest.raises(AgentConfigError, match="--listen"):
            parse_listen(bad)


def test_token_files_and_tokens_are_checked(tmp_path) -> None:
    p = tmp_path / "token"
    p.write_text("  s3cret-token\n")
    p.chmod(0o600)
    assert read_token_file(p) == "s3cret-token"
    p.write_text("\n")
    with pytest.raises(AgentConfigError, match="empty"):
        read_token_file(p)
    with pytest.raises(AgentConfigError, match="cannot read"):
        read_token_file(tmp_path / "missing")
    with pytest.raises(AgentConfigError, match="printable ASCII"):
        create_app(SimQuadruped(frame=FRAME), token="two words")


def test_agent_without_token_on_loopback_serves_everyone() -> None:
    def factory() -> Any:
        return create_app(SimQuadruped(frame=FRAME), token=None)

    with AgentServer(factory, token=None) as server, httpx.Client(base_url=server.base_url) as c:
        assert c.get("/v1/status").status_code == 200
