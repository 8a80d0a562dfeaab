"""``coglance sim dataset`` and ``coglance sim preview`` through the real CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import pytest

from coglance.mission.cli import main


def test_sim_dataset_writes_a_dataset_and_reports_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ds"
    rc = main(
        [
            "sim",
            "dataset",
            "--scenario",
            "construction",
            "--frames",
            "3",
            "--frames-per-scene",
            "3",
            "--out",
            str(out),
            "--seed",
            "4",
            "--workers",
            "1",
            "--no-progress",
            "--json",
        ]
    )
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert report["config"]["scenario"] == "construction"
    assert sum(s["frames"] for s in report["splits"].values()) == 3
    assert len(list((out / "images").rglob("*.png"))) == 3
    # a second run into the same directory is a user error, one line, exit 2
    assert main(["sim", "dataset", "--frames", "1", "--out", str(out), "--no-progress"]) == 2
    assert "not empty" in capsys.readouterr().err

    sheet = tmp_path / "sheet.png"
    assert (
        main(["sim", "preview", "--dataset", str(out), "--out", str(sheet), "--frames", "3"]) == 0
    )
    img = cv2.imread(str(sheet))
    assert img is not None and img.shape[0] > 240 and img.shape[1] >= 640


def test_sim_preview_renders_a_contact_sheet(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sheet = tmp_path / "p.png"
    assert (
        main(
            [
                "sim",
                "preview",
                "--frames",
                "2",
                "--frames-per-scene",
                "2",
                "--ground-fraction",
                "0.5",
                "--size",
                "160x120",
                "--out",
                str(sheet),
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["out"] == str(sheet)
    img = cv2.imread(str(sheet))
    # two 160×120 frames drawn at twice their size in a four-column grid, legend on top
    assert img.shape == (24 + 240, 4 * 320, 3)


def test_a_bad_size_is_an_argument_error() -> None:
    with pytest.raises(SystemExit) as exc:
        main(["sim", "dataset", "--frames", "1", "--out", "x", "--size", "big"])
    assert exc.value.code == 2
