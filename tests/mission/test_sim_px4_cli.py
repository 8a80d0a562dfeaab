"""``coglance sim px4`` and ``coglance sim fidelity``: real PX4 SITL from the command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from coglance.mission.cli import main
from tests.conftest import MISSIONS
from tests.vehicles import needs_px4, px4_script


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
