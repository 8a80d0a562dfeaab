"""Fuzzing the ground agent: no 5xx, no crash, and no rejected request changes the route.

Two generators, both seeded (``derandomize``) and bounded in examples:

* schemathesis, driven by the agent's own OpenAPI schema, against a live agent over
  HTTP (positive and negative cases for every operation);
* hypothesis bodies aimed at ``PUT /v1/route``: valid routes with one targeted
  corruption each, and arbitrary bytes.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coglance.fleet.ground import MAX_WAYPOINTS, ROUTE_ID_PATTERN
from coglance.fleet.ground_agent import create_app
from coglance.sim.quadruped import SimAgent, SimQuadruped, start_sim_agent
from tests.fleet.ground_scenarios import FRAME, RecordingCamera, patrol

SCHEMA = schemathesis.openapi.from_dict(
    create_app(SimQuadruped(frame=FRAME), token="schema-only").openapi()
)
STATUSES: list[tuple[str, str, int]] = []
FUZZ = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,
    suppress_health_check=list(HealthCheck),
    database=None,
)


@pytest.fixture(scope="module")
def live() -> Iterator[tuple[SimAgent, httpx.Client]]:
    # No robot id: schema-generated routes for any robot are taken, so positive cases
    # really change the route (and must still never 5xx).
    agent = start_sim_agent(frame=FRAME, camera=RecordingCamera())
    c = httpx.Client(
        base_url=agent.base_url + "/v1",
        headers={"Authorization": f"Bearer {agent.token}"},
        timeout=10.0,
    )
    assert c.put("/route", json=patrol(1).to_wire()).status_code == 200
    yield agent, c
    c.close()
    agent.stop()


def route_state(agent: SimAgent) -> tuple[Any, ...]:
    """Everything a request could change about the robot's route."""
    book = agent.server.app.state.route_book
    k = agent.backend.kinematics
    route = book.route
    return (
        None if route is None else (route.route_id, route.revision, route.digest()),
        id(k.targets),
    )


@SCHEMA.parametrize()
@FUZZ
def test_schema_driven_fuzz(case, live) -> None:
    agent, _ = live
    before = route_state(agent)
    response = case.call(
        base_url=agent.base_url, headers={"Authorization": f"Bearer {agent.token}"}, timeout=10
    )
    STATUSES.append((case.method, case.path, response.status_code))
    assert response.status_code < 500, (case.method, case.path, response.text)
    if response.status_code >= 400:
        assert route_state(agent) == before, (case.method, case.path, case.body)
        body = response.json()
        assert set(body) >= {"error", "message"} and body["message"]
    assert agent.server.running


def test_the_schema_fuzz_reached_both_acceptance_and_refusal() -> None:
    """Guards the fuzz against generating only one kind of request (runs after it)."""
    if not STATUSES:
        pytest.skip("needs test_schema_driven_fuzz to run first in this session")
    codes = {(m, p, s) for m, p, s in STATUSES if p == "/v1/route" and m == "PUT"}
    assert {s for _, _, s in codes} >= {200, 401, 422}, sorted(codes)


# -- targeted route bodies ---------------------------------------------------------------------
_lat = st.floats(-90, 90, allow_nan=False)
_lon = st.floats(-180, 180, allow_nan=False)
_ids = st.from_regex(ROUTE_ID_PATTERN, fullmatch=True)
_via = st.fixed_dictionaries({"lat_deg": _lat, "lon_deg": _lon, "kind": st.just("via")})
_viewpoint = st.fixed_dictionaries(
    {
        "lat_deg": _lat,
        "lon_deg": _lon,
        "kind": st.just("viewpoint"),
        "heading_deg": st.floats(0, 360, exclude_max=True, allow_nan=False),
        "hold_s": st.floats(0, 3600, allow_nan=False),
        "task_id": _ids,
    }
)
_routes = st.fixed_dictionaries(
    {
        "route_id": _ids,
        "revision": st.integers(0, 2**31 - 1),
        "robot_id": st.just("spot"),
        "waypoints": st.lists(st.one_of(_via, _viewpoint), min_size=1, max_size=12),
    }
)
_junk = st.one_of(
    st.none(),
    st.booleans(),
    st.text(max_size=5),
    st.lists(st.integers(), max_size=2),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.sampled_from([float("nan"), float("inf"), -1e308, 1e308, -1, 2**63]),
)
_TOP_KEYS = ["route_id", "revision", "robot_id", "waypoints", "start_index"]
_WP_KEYS = ["lat_deg", "lon_deg", "kind", "heading_deg", "hold_s", "task_id"]


@st.composite
def corrupted_routes(draw: st.DrawFn) -> dict[str, Any]:
    """A valid route with exactly one thing made wrong."""
    body = draw(_routes)
    how = draw(st.sampled_from(["top", "waypoint", "drop", "extra", "count", "range"]))
    if how == "top":
        key = draw(st.sampled_from(_TOP_KEYS))
        value = draw(_junk.filter(lambda v: not (key == "start_index" and type(v) is int)))
        body[key] = value
    elif how == "waypoint":
        i = draw(st.integers(0, len(body["waypoints"]) - 1))
        key = draw(st.sampled_from(_WP_KEYS))
        wp = dict(body["waypoints"][i])
        wp[key] = draw(
            _junk.filter(lambda v: v is not None or key in ("lat_deg", "lon_deg", "kind"))
        )
        if wp == body["waypoints"][i]:
            wp["kind"] = "teleport"
        body["waypoints"][i] = wp
    elif how == "drop":
        del body[draw(st.sampled_from(["route_id", "revision", "robot_id", "waypoints"]))]
    elif how == "extra":
        body[draw(st.sampled_from(["speed", "alt_m", "token"]))] = 1
    elif how == "count":
        body["waypoints"] = draw(st.sampled_from([[], body["waypoints"][:1] * (MAX_WAYPOINTS + 1)]))
    else:
        i = draw(st.integers(0, len(body["waypoints"]) - 1))
        key, bad = draw(
            st.sampled_from(
                [("lat_deg", 90.0001), ("lat_deg", -91.0), ("lon_deg", 180.5), ("lon_deg", -181.0)]
            )
        )
        body["waypoints"][i] = {**body["waypoints"][i], key: bad}
    return body


@given(body=corrupted_routes())
@FUZZ
def test_corrupted_routes_are_refused_and_change_nothing(live, body) -> None:
    agent, c = live
    before = route_state(agent)
    raw = json.dumps(body, allow_nan=True).encode()  # NaN/Infinity as JSON5-ish tokens
    r = c.put("/route", content=raw, headers={"Content-Type": "application/json"})
    assert 400 <= r.status_code < 500, (r.status_code, r.text[:300])
    err = r.json()
    assert err["error"] in ("invalid_request", "body_too_large") and err["field"], err
    assert err["field"].split("[")[0].split(".")[0] in err["message"]
    assert route_state(agent) == before


@given(body=_routes)
@FUZZ
def test_valid_routes_are_taken_or_refused_by_revision_only(live, body) -> None:
    agent, c = live
    r = c.put("/route", json=body)
    assert r.status_code in (200, 409), r.text[:300]
    if r.status_code == 200:
        book = agent.server.app.state.route_book
        assert (book.route.route_id, book.route.revision) == (body["route_id"], body["revision"])
    else:
        assert r.json()["field"] == "revision"


@given(raw=st.binary(max_size=300))
@FUZZ
def test_arbitrary_bytes_are_refused_and_change_nothing(live, raw) -> None:
    agent, c = live
    before = route_state(agent)
    r = c.put("/route", content=raw, headers={"Content-Type": "application/json"})
    assert 400 <= r.status_code < 500, (raw, r.status_code, r.text[:300])
    assert route_state(agent) == before
