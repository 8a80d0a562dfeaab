"""Whole missions against real PX4 SITL: ``coglance run`` of each example mission.

PX4 (SIH quadrotor) boots at the mission's drone start and runs at
:data:`tests.vehicles.PX4_SPEED` times real time (or less, when the machine cannot keep
up); the mission clock and the simulated quadruped follow the vehicle's clock, and the
drone's camera renders the mission's seeded world at the pose PX4's telemetry gives
(``--camera sim``). Skipped with a one-line reason when ``$COGLANCE_PX4_SIH`` is unset.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from coglance.mission.events import read_events
from coglance.mission.session import RunOptions, System, run_mission
from coglance.mission.spec import load_mission
from coglance.sim.px4_sitl import Px4Sitl
from tests.conftest import example_missions
from tests.vehicles import PX4_SPEED, needs_px4, px4_script

pytestmark = [pytest.mark.slow, pytest.mark.px4, needs_px4, pytest.mark.timeout(1200)]


@pytest.mark.parametrize("mission_dir", example_missions(), ids=lambda p: p.name)
def test_the_example_mission_flies_to_completion_on_px4_sitl(
    mission_dir: Path, tmp_path: Path
) -> None:
    spec = load_mission(mission_dir)
    uav = spec.aerial[0]
    home = (uav.start_lat_deg, uav.start_lon_deg, spec.frame.origin_alt_m)
    with Px4Sitl(px4_script(), home=home, speed=PX4_SPEED) as px4:
        opts = RunOptions(
            system=System.COGLANCE,
            speedup=PX4_SPEED,
            drone_url=px4.url,
            camera="sim",
            run_dir=tmp_path / "run",
        )
        res = run_mission(spec, opts)
    d = res.data
    assert d["final_state"] == "complete", d["reason"]
    events = list(read_events(res.run_dir / "events.jsonl"))
    clock = [e for e in events if e["type"] == "vehicle_clock"]
    # lockstep PX4 runs at its factor or, on a busy machine, slower (never faster); the
    # mission clock follows it
    assert clock and 0 < clock[0]["rate"] <= PX4_SPEED * 1.05
    assert clock[0]["asked"] == PX4_SPEED
    assert [e for e in events if e["type"] == "landed"]
    # every in-flight replacement went on as intended: nothing flown twice or skipped
    repl = d["in_flight_replacements"]
    assert repl, "no in-flight replacement happened"
    assert all(p["continued"] for p in repl), repl
    assert d["reflown_viewpoints"] == 0 and d["skipped_viewpoints"] == 0
    # the survey's takeoff is where the vehicle stood: no leg before the climb
    texts = [e["text"] for e in events if e["type"] == "vehicle_text"]
    assert any("Executing Mission" in t for t in texts)
    assert not [e for e in events if e["type"] == "abort"]
