"""End to end: the demo mission on the embedded simulation, and its fault paths.

Each run is the real thing on loopback: the simulated world rendered by TinyRenderer,
the PX4-compatible vehicle talked to by MAVSDK over UDP, the quadruped agent talked to
over HTTP, the shipped ONNX models and calibrations. Assertions are read back from the
event log, the vehicle and the agent.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from coglance.mission.events import read_events
from coglance.mission.runner import RunParams
from coglance.mission.session import RunOptions, System, run_mission
from coglance.mission.spec import AerialRobotSpec, load_mission
from tests.conftest import MISSIONS

pytestmark = pytest.mark.slow

SPEEDUP = 25.0
SPEC = MISSIONS / "construction-site"


def _run(
    tmp_path: Path,
    hook: Any = None,
    people_per_ha: float | None = None,
    drone_endurance_s: float | None = None,
    **params: Any,
) -> tuple[Any, list[dict[str, Any]]]:
    spec = load_mission(SPEC)
    if people_per_ha is not None:  # the same site and seed, more people hidden in it
        spec = replace(spec, world=replace(spec.world, people_per_ha=people_per_ha))
    if drone_endurance_s is not None:
        robots = tuple(
            replace(r, endurance_s=drone_endurance_s) if isinstance(r, AerialRobotSpec) else r
            for r in spec.robots
        )
        spec = replace(spec, robots=robots)
    opts = RunOptions(
        system=System.COGLANCE,
        speedup=SPEEDUP,
        run_dir=tmp_path / "run",
        params=RunParams(**params),
    )
    res = run_mission(spec, opts, hook=hook)
    events = list(read_events(res.run_dir / "events.jsonl"))
    return res, events


def visits_by_task(events: list[dict[str, Any]]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = defaultdict(set)
    for e in events:
        if e["type"] == "visit":
            out[e["task_id"]].add(e["robot"])
    return out


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, list[dict[str, Any]]]:
    return _run(tmp_path_factory.mktemp("demo"))


def test_the_demo_mission_completes_and_lands(demo) -> None:
    res, events = demo
    assert res.data["final_state"] == "complete", res.data["reason"]
    assert [e for e in events if e["type"] == "landed"]
    assert events[-1]["type"] == "run_end" and events[-1]["state"] == "complete"
    states = [e["target"] for e in events if e["type"] == "transition"]
    assert states[:5] == ["survey", "perceive", "plan", "dispatch", "execute"]
    assert states[-2:] == ["return", "complete"]
    assert not [e for e in events if e["type"] == "abort"]
    # no fence breach: every drone position the run recorded is inside the fence
    spec = load_mission(SPEC)
    for _t, e, n in res.summary.drone_track:
        assert spec.geofence.distance_to_boundary((e, n)) > -0.5


def test_allocation_rules_hold_on_the_vehicles(demo) -> None:
    res, events = demo
    visits = visits_by_task(events)
    certs = {e["occlusion"]: e for e in events if e["type"] == "certification"}
    # which robot's route each occlusion node was planned into (the last plan that had it)
    robot_of: dict[str, str] = {}
    planned_for: dict[str, set[str]] = defaultdict(set)  # every robot any plan gave it to
    nodes_of: dict[str, set[str]] = defaultdict(set)
    unserved: set[str] = set()  # in the last plan that listed them: reported, not flown
    for p in (e for e in events if e["type"] == "plan"):
        for robot, tids in p["routes"].items():
            for tid in tids:
                if tid.startswith("occ-"):
                    robot_of[tid] = robot
                    planned_for[tid].add(robot)
                    nodes_of[tid[4:].split("/")[0]].add(tid)
                    unserved.discard(tid)
        for u in p["unserved"]:
            if u["task"].startswith("occ-"):
                nodes_of[u["task"][4:].split("/")[0]].add(u["task"])
                unserved.add(u["task"])
    unresolved = set(res.data["unresolved_tasks"])
    for tid in unresolved:  # e.g. the drone's half of an occlusion found after it went home
        if tid.startswith("occ-"):
            nodes_of[tid[4:].split("/")[0]].add(tid)
    checked = {"ground": 0, "both": 0}
    for oid, c in certs.items():
        nodes = nodes_of.get(oid, set())
        # every node is visited only by a robot it was planned for (an `either` node a
        # re-plan moved to the quadruped may still be finished by the drone, which flies
        # on through its old mission while the new one is uploaded)
        for tid in nodes:
            assert visits.get(tid, set()) <= planned_for[tid], (tid, visits.get(tid))
        if not any(visits.get(t) for t in nodes):
            continue  # never reached: reported unresolved
        if c["decision"] == "certified" and c["label"] == "ground":
            assert {robot_of.get(t) for t in nodes} == {"spot"}, (oid, nodes)
            checked["ground"] += 1
        if c["label"] == "both" or c["decision"] == "abstained":
            # one node per robot (the drone's may be unserved once it has gone home);
            # each visited by its robot, or reported unresolved or unserved
            assert nodes == {f"occ-{oid}/aerial", f"occ-{oid}/ground"}, (oid, nodes)
            for tid, robot in ((f"occ-{oid}/aerial", "uav"), (f"occ-{oid}/ground", "spot")):
                assert robot_of.get(tid, robot) == robot, (tid, robot_of.get(tid))
                assert visits.get(tid) == {robot} or tid in unresolved | unserved, (tid, visits)
            checked["both"] += 1
    assert checked["ground"] >= 1 and checked["both"] >= 1, checked


@pytest.fixture(scope="module")
def crowded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, list[dict[str, Any]]]:
    """The demo site with three times the people: with the shipped models the demo's
    8/ha give one or two uncertain aerial sightings a run, and now and then the drone
    itself settles them from a later frame before the quadruped gets there."""
    return _run(tmp_path_factory.mktemp("crowded"), people_per_ha=24.0)


def test_an_uncertain_sighting_sent_the_ground_robot_and_was_resolved(crowded) -> None:
    res, events = crowded
    raised = {e["ref"] for e in events if e["type"] == "request" and e.get("view") == "aerial"}
    assert raised, "no active-perception request was raised"
    # the quadruped was sent: a request task in its route
    req_tasks = {
        tid
        for p in events
        if p["type"] == "plan"
        for tid in p["routes"].get("spot", [])
        if tid.startswith("req-")
    }
    assert req_tasks, "no request task was planned for the quadruped"
    visited = visits_by_task(events)
    # and closed it from its own frames: a certified answer (found / clear), or unresolved
    # once its looks from the closer viewpoint were used up. Which of the two is up to the
    # detector (see docs/mission.md: a certified answer came in most runs, not all).
    closed = [
        e
        for e in events
        if e["type"] == "request_resolved" and e.get("robot") == "spot" and e["ref"] in raised
    ]
    assert closed, "no request was closed by the ground robot"
    assert all(str(e["detail"]).startswith(("found", "clear", "unresolved after")) for e in closed)
    # a certified answer may come from a frame on the way; giving up needs its visits
    for e in closed:
        if str(e["detail"]).startswith("unresolved after"):
            assert "spot" in visited.get(f"req-{e['ref']}", set()), e
            assert "looked from" in e["detail"], e  # where its camera stood is on record
    statuses = {r["id"]: r["status"] for r in res.data["requests"]}
    assert all(statuses[e["ref"]] in ("found", "clear", "unresolved") for e in closed)


def test_a_spent_drone_goes_home_and_the_ground_robot_carries_on(tmp_path) -> None:
    # 700 s of endurance (the demo's 1200 s outlast its work with the shipped models):
    # spent, less the 25 % reserve, about 5 minutes into the sweeps
    res, events = _run(tmp_path, drone_endurance_s=700.0)
    assert res.data["final_state"] == "complete", res.data["reason"]
    spent = [e for e in events if e["type"] == "budget_spent"]
    assert spent, "the drone was not sent home on its endurance"
    t = spent[0]["t_s"]
    assert spent[0]["flown_s"] >= 0.75 * spent[0]["endurance_s"] - 1.0
    rtl = [e for e in events if e["type"] == "command" and e.get("command") == "return_to_launch"]
    assert rtl and rtl[0]["t_s"] >= t
    home = [e for e in events if e["type"] == "drone_home"]
    assert home
    assert not [e for e in events if e["type"] == "visit" and e["robot"] == "uav" and e["t_s"] > t]
    assert [e for e in events if e["type"] == "visit" and e["robot"] == "spot" and e["t_s"] > t]
    # the hand-over plan reached the quadruped (a newer route revision, not refused) and
    # the run ended on its work, not on the mission time limit
    pushes = [e for e in events if e["type"] == "route_push"]
    assert all(e["ok"] for e in pushes), [e.get("error") for e in pushes if not e["ok"]]
    if home[0]["ground_takes"]:
        after = [e for e in pushes if e["t_s"] >= home[0]["t_s"]]
        before = [e for e in pushes if e["t_s"] < home[0]["t_s"]]
        assert after and (not before or after[0]["revision"] > before[-1]["revision"])
    assert not [e for e in events if e["type"] == "timeout"]
    assert "time limit" not in res.data["reason"]


def test_every_in_flight_replacement_continued_with_nothing_skipped(demo) -> None:
    """Nothing is ever skipped. A viewpoint is flown twice only in the one race the
    runner corrects: the drone entered a stop during an upload that the new mission
    flies in another order, and reached one of its flown viewpoints again before the
    correcting replacement (the same revision, sent at once) landed; it is
    photographed once."""
    res, events = demo
    repl = [e for e in events if e["type"] == "upload" and e.get("kind") == "replace_in_flight"]
    assert repl and all(e["ok"] for e in repl)
    outcomes = res.data["in_flight_replacements"]
    assert len(outcomes) == len(repl)
    assert res.data["skipped_viewpoints"] == 0
    assert all(p["skipped"] == 0 for p in outcomes), outcomes
    for i, p in enumerate(outcomes):
        if p["reflown"]:
            nxt = outcomes[i + 1] if i + 1 < len(outcomes) else None
            assert nxt is not None and nxt["revision"] == p["revision"], (p, nxt)
    assert res.data["reflown_viewpoints"] == sum(p["reflown"] for p in outcomes)
    # each one reached again is logged as such, and no second frame is taken there
    again = [e for e in events if e["type"] == "viewpoint_again"]
    assert len(again) == res.data["reflown_viewpoints"]
    # each went on where it was sent: the flagged item's first position item, or past
    # what the vehicle flew during the upload
    for p in outcomes:
        assert p["continued_index"] >= p["intended_index"]
        assert p["corrected"] or p["reported_index"] == p["continued_index"]


def test_the_run_directory_matches_the_log(demo) -> None:
    res, events = demo
    d = res.run_dir
    for name in ("events.jsonl", "report.md", "map.png", "mission.plan", "summary.json"):
        assert (d / name).is_file(), name
    summary = json.loads((d / "summary.json").read_text())
    assert summary["plan_revisions"] == sum(e["type"] == "plan" for e in events)
    assert len(summary["finds"]) == sum(e["type"] == "find" for e in events)
    # in simulation each reported find is scored by what it was put on in the world
    sc = summary["score"]
    standing = [f for f in summary["finds"] if f["standing"]]
    assert all("in_world" in f for f in standing)
    people = {f["in_world"] for f in standing if str(f["in_world"]).startswith("person-")}
    assert sc["people_found"] == len(people)
    assert sc["false_finds"] == sum(not str(f["in_world"]).startswith("person-") for f in standing)
    assert 0 <= sc["false_finds_near_people"] <= sc["false_finds"]
    assert len(summary["requests"]) == len({e["ref"] for e in events if e["type"] == "request"})
    plan = json.loads((d / "mission.plan").read_text())
    assert plan["fileType"] == "Plan" and plan["mission"]["items"]
    report = (d / "report.md").read_text()
    assert "Active-perception requests" in report and "Against the simulated world" in report


def _after_dispatch(delay_s: float, action: Any) -> Any:
    state: dict[str, float | bool] = {}

    def hook(status: dict[str, Any], sim: Any) -> None:
        if status["state"] == "execute" and "t0" not in state:
            state["t0"] = status["t_s"]
        if "t0" in state and not state.get("done") and status["t_s"] - state["t0"] > delay_s:
            state["done"] = True
            action(sim)

    return hook


def test_ground_agent_killed_mid_mission(tmp_path) -> None:
    res, events = _run(tmp_path, hook=_after_dispatch(60.0, lambda sim: sim.agent.kill()))
    types = [e["type"] for e in events]
    assert "ground_lost" in types and "degraded" in types
    assert res.data["final_state"] == "complete" and res.data["ground_degraded"]
    assert res.data["unresolved_tasks"]  # its ground tasks are reported, not dropped
    assert events[-1]["type"] == "run_end"


def test_drone_link_cut_mid_mission_aborts(tmp_path) -> None:
    res, events = _run(
        tmp_path,
        hook=_after_dispatch(30.0, lambda sim: sim.vehicle.cut_link()),
        drone_timeout_s=2.0,
    )
    assert res.data["final_state"] == "abort"
    abort = next(e for e in events if e["type"] == "abort")
    assert abort["trigger"] == "drone_lost"
    holds = [e for e in events if e["type"] == "command" and e.get("command") == "hold"]
    assert holds and holds[-1].get("state") == "held"  # the ground robot was stopped
    assert events[-1]["type"] == "run_end"


def test_fence_breach_aborts_and_returns(tmp_path) -> None:
    res, events = _run(
        tmp_path, hook=_after_dispatch(30.0, lambda sim: sim.vehicle.inject_breach(4.0))
    )
    assert res.data["final_state"] == "abort"
    abort = next(e for e in events if e["type"] == "abort")
    assert abort["trigger"] == "fence_breach"
    cmds = [e for e in events if e["type"] == "command"]
    assert any(c.get("command") == "return_to_launch" and c.get("ok", True) for c in cmds)
    assert any(c.get("command") == "hold" for c in cmds)


def test_a_route_push_lost_on_the_link_is_sent_again_when_it_recovers(
    tmp_path, monkeypatch
) -> None:
    from coglance.errors import LinkTimeout
    from coglance.fleet.ground_link import GroundLink

    real_push = GroundLink.push_route
    calls = {"n": 0}

    async def flaky_push(self, route, *, start_index=0):
        calls["n"] += 1
        if calls["n"] == 2:  # the first re-plan's route: the WiFi drops during the PUT
            raise LinkTimeout(f"PUT route ({route.route_id} rev {route.revision}): simulated drop")
        return await real_push(self, route, start_index=start_index)

    monkeypatch.setattr(GroundLink, "push_route", flaky_push)
    res, events = _run(tmp_path)
    assert res.data["final_state"] == "complete", res.data["reason"]
    pushes = [e for e in events if e["type"] == "route_push"]
    failed = [i for i, e in enumerate(pushes) if not e["ok"]]
    assert len(failed) == 1 and "simulated drop" in pushes[failed[0]]["error"]
    # the next push is that same plan's route, sent at the next status poll that answered
    lost, again = pushes[failed[0]], pushes[failed[0] + 1]
    assert again["ok"] and again["revision"] == lost["revision"]
    recovered = [e for e in events if e["type"] == "link" and e.get("recovered")]
    assert recovered and lost["t_s"] <= recovered[0]["t_s"] <= again["t_s"]
    assert not res.data["ground_degraded"]
    assert not [e for e in events if e["type"] == "timeout"]


def test_a_route_the_agent_refuses_is_reported_unresolved_not_waited_for(
    tmp_path, monkeypatch
) -> None:
    from coglance.errors import UploadRejected
    from coglance.fleet.ground_link import GroundLink

    real_push = GroundLink.push_route
    calls = {"n": 0}

    async def refusing_push(self, route, *, start_index=0):
        calls["n"] += 1
        if calls["n"] >= 2:  # every re-planned route: 422 from the agent
            raise UploadRejected(f"PUT route ({route.route_id}): simulated 422", result=422)
        return await real_push(self, route, start_index=start_index)

    monkeypatch.setattr(GroundLink, "push_route", refusing_push)
    res, events = _run(tmp_path)
    assert res.data["final_state"] == "complete", res.data["reason"]
    refused = [e for e in events if e["type"] == "route_push" and e.get("refused")]
    assert refused and all("simulated 422" in e["error"] for e in refused)
    # the refused routes' open tasks are reported, and the run did not wait for them
    lost = set().union(*(e["unresolved"] for e in refused))
    assert lost and lost <= set(res.data["unresolved_tasks"])
    assert not [e for e in events if e["type"] == "timeout"]
    assert not res.data["ground_degraded"]  # the agent answered: its link is fine


def test_a_request_no_ground_viewpoint_sees_is_closed_not_waited_for(tmp_path, monkeypatch) -> None:
    """A request on a spot no robot can look at (walled in, say) is closed as
    unresolved once nothing else is left: a compare run waited for one until the time
    limit. Here every request's 0.5 m disc gets no ground viewpoint."""
    import coglance.fleet.routing_costs as rc
    from coglance.fleet.viewpoints import GroundView

    real = rc.ground_viewpoint

    def no_view_on_requests(footprint, target_en, robot, **kw):
        if footprint.area < 1.0:  # a request's disc (occlusion footprints are larger)
            return GroundView(viewpoint=None, reason="test: the spot is walled in")
        return real(footprint, target_en, robot, **kw)

    monkeypatch.setattr(rc, "ground_viewpoint", no_view_on_requests)
    res, events = _run(tmp_path, people_per_ha=24.0)
    assert res.data["final_state"] == "complete", res.data["reason"]
    assert not [e for e in events if e["type"] == "timeout"]
    raised = {e["ref"] for e in events if e["type"] == "request"}
    assert raised, "no request was raised: the test shows nothing"
    closed = {e["ref"]: e["detail"] for e in events if e["type"] == "request_resolved"}
    walled = {r for r, d in closed.items() if "not planned" in d and "walled in" in d}
    assert walled, sorted(closed.items())
    # every request ends settled or closed; none is left open
    assert all(r["status"] != "open" for r in res.data["requests"])
    assert not [e for e in events if e["type"] == "visit" and e["task_id"].startswith("req-")]
