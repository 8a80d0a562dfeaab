"""The simulated PX4 against real PX4 SITL, on the one scripted session of sim.fidelity.

With real PX4 available (``$COGLANCE_PX4_SIH``) the session runs against both and no
exact observable may differ (timings are printed, not asserted). Without it, the
simulated vehicle is compared with the record of a real PX4 SITL session kept in
``px4_reference.json`` (written by ``coglance sim fidelity --speed 5 --save``), on every
exact observable.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest

from coglance.sim.fidelity import Kind, Observations, compare, observe, render, side_by_side
from coglance.sim.px4 import SimulatedPX4
from coglance.sim.px4_sitl import Px4Sitl
from tests.vehicles import PX4_SPEED, needs_px4, px4_script

REFERENCE = Path(__file__).with_name("px4_reference.json")
HOME = (47.397742, 8.545594, 488.0)


def test_compare_marks_exact_differences_and_timings_beyond_the_factor() -> None:
    a, b = Observations(vehicle="a"), Observations(vehicle="b")
    a.add("result", "SUCCESS")
    b.add("result", "DENIED")
    a.add("upload, s", 0.30, Kind.TIMING)
    b.add("upload, s", 0.50, Kind.TIMING)
    a.add("slow, s", 0.10, Kind.TIMING)
    b.add("slow, s", 0.25, Kind.TIMING)
    a.add("machine", 1, Kind.INFO)
    b.add("only in b", [1, 2])
    rows = {r.name: r for r in compare(a, b, timing_factor=2.0)}
    assert not rows["result"].same
    assert rows["upload, s"].same and not rows["slow, s"].same
    assert rows["machine"].same  # info: printed, not compared
    assert not rows["only in b"].same and rows["only in b"].a is None
    table = render(list(rows.values()), "a", "b")
    assert table.count("DIFF") == 3 and "(info)" in table
    again = Observations.from_json(json.loads(json.dumps(a.to_json())))
    assert again.items == a.items


@pytest.mark.slow
def test_the_simulated_vehicle_matches_the_recorded_px4_session() -> None:
    data = json.loads(REFERENCE.read_text())
    px4 = Observations.from_json(data["px4"])
    speed = float(data["speed"])
    vehicle, url = SimulatedPX4.on_loopback(
        home_lat_deg=HOME[0], home_lon_deg=HOME[1], home_alt_amsl_m=HOME[2], speedup=speed
    )
    try:
        sim = asyncio.run(observe(url, speed=speed, name="sim", origin=HOME[:2]))
    finally:
        vehicle.stop()
    rows = compare(px4, sim)
    exact = [r for r in rows if r.kind is Kind.EXACT]
    assert len(exact) >= 32
    assert all(r.same for r in exact), render(rows, "PX4 SITL (recorded)", "simulated PX4")


@pytest.mark.px4
@needs_px4
def test_the_simulated_vehicle_matches_px4_sitl_side_by_side() -> None:
    with Px4Sitl(px4_script(), home=HOME, speed=PX4_SPEED) as px4:
        result = side_by_side(px4.url, speed=PX4_SPEED, home=HOME)
    table = render(result.rows, "PX4 SITL", "simulated PX4")
    # behaviour must match; wall-clock rows depend on how busy the machine is and are
    # printed here and measured by `coglance sim fidelity`, not asserted
    exact = [r for r in result.differences if r.kind is Kind.EXACT]
    assert len([r for r in result.rows if r.kind is Kind.EXACT]) >= 32
    assert not exact, table
