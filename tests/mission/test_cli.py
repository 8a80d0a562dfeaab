"""The ``coglance`` CLI conventions, through the installed entry point."""

from __future__ import annotations

import json
import re
import subprocess
import sys

from coglance.mission.cli import main
from tests.conftest import MISSIONS, example_missions


def test_validate_prints_a_summary(capsys) -> None:
    assert main(["validate", str(MISSIONS / "construction-site")]) == 0
    out = capsys.readouterr().out
    assert "construction-site' OK" in out
    assert "geofence.plan" in out and "ha" in out
    assert "robot       uav (aerial" in out and "robot       spot (ground" in out
    # the obstacle layer is the simulated world's (coglance sim obstacles): its count
    # follows the world generator, so only its presence is checked here
    assert "alpha=0.15" in out and re.search(r"obstacles   \d+ \(\d+ m²\)", out)


def test_validate_json_is_machine_readable(capsys) -> None:
    dirs = [str(d) for d in example_missions()]
    assert main(["validate", "--json", *dirs]) == 0
    data = json.loads(capsys.readouterr().out)
    assert isinstance(data, list) and len(data) == len(dirs)
    for s in data:
        assert s["geofence"]["area_m2"] > 1000
        assert {r["kind"] for r in s["robots"]} == {"aerial", "ground"}
        assert s["uq"]["allocation"]["alpha"] == 0.15


def test_user_error_is_one_line_and_status_2(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "coglance.mission.cli", "validate", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("coglance: error: ")
    assert "Traceback" not in proc.stderr and "mission.toml" in lines[0]


def test_help_lists_commands() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "coglance.mission.cli", "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "validate" in proc.stdout and "--log-level" in proc.stdout


def test_console_script_is_installed() -> None:
    import shutil

    exe = shutil.which("coglance") or str(
        __import__("pathlib").Path(sys.executable).parent / "coglance"
    )
    proc = subprocess.run(
        [exe, "validate", str(MISSIONS / "brush-area")], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert "brush-area' OK" in proc.stdout
