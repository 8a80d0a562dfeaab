"""``coglance sim drone``: a simulated PX4 a ground station can talk to."""

from __future__ import annotations

import json
import subprocess
import sys

from coglance.mission.cli import main
from tests.conftest import MISSIONS
from tests.sim.mav_client import MavClient


def test_sim_drone_sends_heartbeats_to_the_client_and_reports_json(capsys) -> None:  # type: ignore[no-untyped-def]
    client = MavClient()
    try:
        argv = [
            "sim", "drone", "--mavlink", f"udpout:127.0.0.1:{client.port}", "--bind-port", "0",
            "--speedup", "20", "--mission", str(MISSIONS / "construction-site"),
            "--duration", "1.5", "--json",
        ]  # fmt: skip
        assert main(argv) == 0
        hb = client.wait("HEARTBEAT", since=0.0, timeout_s=0.1)
        assert hb.autopilot == 12 and hb.type == 2
        pos = client.wait("GLOBAL_POSITION_INT", since=0.0, timeout_s=0.1)
        assert abs(pos.lat / 1e7 - 47.3975172) < 1e-6  # the mission's aerial start
    finally:
        client.close()
    summary = json.loads(capsys.readouterr().out)
    assert summary["mode"] == "AUTO_LOITER" and summary["armed"] is False
    assert summary["sim_s"] > 20.0  # 1.5 s at 20x


def test_a_bad_home_is_a_usage_error() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "coglance.mission.cli", "sim", "drone", "--home", "91,0,0"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and "WGS84" in proc.stderr
