"""``coglance ground-agent``: a real agent process a client can drive."""

from __future__ import annotations

import asyncio
import os
import selectors
import signal
import subprocess
import sys
import time

import pytest

from coglance.fleet.ground_api import RobotState
from coglance.fleet.ground_link import GroundLink
from coglance.mission.cli import main
from coglance.mission.spec import load_mission
from tests.conftest import MISSIONS, REPO
from tests.fleet.ground_scenarios import patrol


def read_line(proc: subprocess.Popen, timeout_s: float) -> str:
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if sel.select(timeout=0.1):
            return proc.stdout.readline()
        if proc.poll() is not None:
            break
    raise AssertionError(f"no output from the agent; stderr: {proc.stderr.read()}")


def test_ground_agent_serves_the_mission_robot_until_sigterm(tmp_path) -> None:
    token_file = tmp_path / "token"
    token_file.write_text("cli-test-token\n")
    token_file.chmod(0o600)
    mission = MISSIONS / "construction-site"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "coglance.mission.cli", "ground-agent", "--backend", "sim",
            "--listen", "127.0.0.1:0", "--token-file", str(token_file),
            "--mission", str(mission), "--speedup", "50",
        ],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    try:
        line = read_line(proc, 30.0)
        assert line.startswith("ground agent (sim) serving http://127.0.0.1:"), line
        url = line.split()[4].removesuffix("/v1")
        spec = load_mission(mission)

        async def drive() -> tuple:
            async with GroundLink(url, token="cli-test-token", frame=spec.frame) as link:
                first = await link.status()
                route = patrol(1)
                route = type(route)(
                    route_id="cli", revision=1, robot_id="spot", waypoints=route.waypoints
                )
                await link.push_route(route)
                walking = await link.wait_for(lambda s: s.state is RobotState.WALKING, timeout_s=10)
                return first, walking

        first, walking = asyncio.run(drive())
        assert first.robot_id == "spot" and first.state is RobotState.IDLE
        ground = next(r for r in spec.robots if r.robot_id == "spot")
        assert (first.e_m, first.n_m) == pytest.approx(
            (ground.start_e_m, ground.start_n_m), abs=1e-3
        )
        assert walking.route_id == "cli"
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(timeout=15)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert rc == 0, proc.stderr.read()


def test_no_token_off_loopback_is_a_one_line_error(capsys) -> None:
    assert main(["ground-agent", "--listen", "0.0.0.0:0", "--start", "47.4,8.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "without a token" in err[0] and "--token-file" in err[0]


def test_sim_backend_needs_a_start(capsys) -> None:
    assert main(["ground-agent", "--listen", "127.0.0.1:0"]) == 2
    assert "--mission MISSION_DIR or --start" in capsys.readouterr().err
