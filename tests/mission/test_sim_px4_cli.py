"""``coglance sim px4`` and ``coglance sim fidelity``: real PX4 SITL from the command line."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from coglance.mission.cli import main
from coglance.mission.session import RunOptions, System, run_mission
from coglance.mission.spec import load_mission
from coglance.sim.px4_sitl import Px4Sitl
from tests.conftest import MISSIONS
from tests.vehicles import PX4_SPEED, needs_px4, px4_script


def _cli(*argv: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "COGLANCE_PX4_SIH"}
    return subprocess.run(
        [sys.executable, "-m", "coglance.mission.cli", *argv],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )


def test_without_px4_both_commands_say_what_to_give() -> None:
    for argv in (("sim", "fidelity"), ("sim", "px4", "--duration", "1")):
        proc = _cli(*argv)
        assert proc.returncode == 2, proc.stderr
        assert "--px4-sih SCRIPT" in proc.stderr and "COGLANCE_PX4_SIH" in proc.stderr
        assert "Traceback" not in proc.stderr
    proc = _cli("sim", "px4", "--px4-sih", "/no/such/px4-sih", "--duration", "1")
    assert proc.returncode == 2 and "px4-sih" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.px4
@needs_px4
def test_sim_px4_boots_at_the_missions_drone_start_and_prints_its_url(capsys) -> None:  # type: ignore[no-untyped-def]
    argv = [
        "sim", "px4", "--px4-sih", str(px4_script()), "--mission",
        str(MISSIONS / "construction-site"), "--duration", "1", "--json",
    ]  # fmt: skip
    assert main(argv) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["url"].startswith("udpin://127.0.0.1:1454")
    assert info["home"][:2] == pytest.approx([47.3975172, 8.5451966])


@pytest.mark.px4
@needs_px4
def test_a_run_whose_speedup_is_not_the_vehicles_is_refused_in_preflight(tmp_path) -> None:  # type: ignore[no-untyped-def]
    spec = load_mission(MISSIONS / "construction-site")
    uav = spec.aerial[0]
    home = (uav.start_lat_deg, uav.start_lon_deg, spec.frame.origin_alt_m)
    with Px4Sitl(px4_script(), home=home, speed=PX4_SPEED) as px4:
        opts = RunOptions(
            system=System.COGLANCE,
            drone_url=px4.url,
            camera="sim",
            run_dir=tmp_path / "run",
        )  # no --speedup: 1, the vehicle runs at PX4_SPEED
        res = run_mission(spec, opts)
    assert res.data["final_state"] == "abort"
    reason = res.data["reason"]
    m = re.search(r"run with --speedup ([0-9.]+)", reason)
    assert "the vehicle's clock runs at" in reason and m, reason
    # what to give instead: the vehicle's own pace (its factor, or less on a busy machine)
    assert PX4_SPEED / 2 <= float(m.group(1)) <= PX4_SPEED * 1.05
