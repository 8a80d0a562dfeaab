"""``coglance teach`` end to end: a scripted chat-completions server on loopback, a
scripted segmenter, real files; malformed answers, a timeout, a failed frame, resume."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from coglance.mission.cli import main
from coglance.perception.teacher.errors import TeacherError
from coglance.perception.teacher.run import assign_split, discover_frames
from tests.perception.teacher.scripted import (
    Reply,
    ScriptedVlmServer,
    initial,
    review,
    scene_image,
    single,
)

SEGMENTER = "tests.perception.teacher.scripted:make_segmenter"
KEY = "sk-loopback-test-key"


@pytest.fixture
def frames(tmp_path: Path) -> Path:
    d = tmp_path / "frames"
    d.mkdir()
    for i in range(1, 5):
        cv2.imwrite(str(d / f"f{i}.png"), scene_image(seed=i))
    return d


def teach(server: ScriptedVlmServer, frames: Path, out: Path, *extra: str) -> int:
    return main(
        [
            "teach",
            "--frames",
            str(frames),
            "--out",
            str(out),
            "--endpoint",
            server.base_url,
            "--model",
            "scripted-vlm",
            "--api-key-env",
            "TEST_VLM_KEY",
            "--segmenter",
            SEGMENTER,
            "--timeout",
            "0.4",
            "--retries",
            "1",
            "--retry-backoff",
            "0.01",
            "--val-fraction",
            "0",
            "--no-progress",
            "--json",
            *extra,
        ]
    )


def provenance(out: Path, stem: str) -> dict:
    return json.loads((out / "provenance" / f"{stem}.json").read_text())


def label_classes(out: Path, stem: str) -> list[int]:
    text = (out / "labels" / "train" / f"{stem}.txt").read_text()
    return [int(line.split()[0]) for line in text.splitlines()]


def test_review_run_end_to_end(frames, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("TEST_VLM_KEY", KEY)
    malformed = review(["keep", "remove bad", "remove wrong"], ["ground"]).replace(
        ', "remove wrong - because of mask c"', ""
    )  # REVIEW one entry short
    script = [
        # f1: keywords; a malformed review, corrected; a second turn on the new masks
        initial("tree canopy", "concrete wall", "dark patch"),
        malformed,
        review(["keep", "remove bad", "remove wrong"], ["ground"], ["brick wall"], ["tall grass"]),
        review(["keep", "keep"], ["either", "both"]),
        # f2: the first request times out and is retried; no occlusion in the frame
        Reply(initial(), delay_s=1.2),
        initial(),
        # f3: malformed twice → the frame fails and is not written
        initial("tree canopy"),
        "KEEP = np.array(['a'])",
        "Mask a is a tree canopy; I would keep it.",
        # f4
        initial("tree canopy"),
        review(["keep"], ["both"]),
    ]
    out = tmp_path / "dataset"
    with ScriptedVlmServer(script) as srv:
        status = teach(srv, frames, out)
    report = json.loads(capsys.readouterr().out)
    assert status == 1  # one frame failed
    assert (report["labelled"], report["failed"], report["reused"]) == (3, 1, 0)
    assert report["failures"][0]["frame"] == "f3.png"
    assert report["instances"] == {"ground": 1, "either": 1, "both": 2}

    # the wire: every request authenticated with the key from the environment
    assert len(srv.requests) == len(script)
    assert all(r.headers["Authorization"] == f"Bearer {KEY}" for r in srv.requests)
    assert all(r.body["model"] == "scripted-vlm" for r in srv.requests)

    # dataset: data.yaml, images and YOLO labels for the labelled frames only
    yaml_text = (out / "data.yaml").read_text()
    assert "train: images/train" in yaml_text and "  2: both" in yaml_text
    assert sorted(p.name for p in (out / "images/train").iterdir()) == [
        "f1.png",
        "f2.png",
        "f4.png",
    ]
    assert label_classes(out, "f1") == [0, 1, 2]  # canopy ground, wall either, grass both
    assert label_classes(out, "f2") == []  # labelled: nothing there
    assert label_classes(out, "f4") == [2]
    assert not (out / "labels/train/f3.txt").exists()
    coco = json.loads((out / "annotations/instances_train.json").read_text())
    assert [i["file_name"] for i in coco["images"]] == ["f1.png", "f2.png", "f4.png"]
    assert sorted(a["category_id"] for a in coco["annotations"]) == [1, 2, 3, 3]

    # provenance: prompts, answers, the re-ask, the retry, tokens that match the server
    p1 = provenance(out, "f1")
    assert p1["status"] == "labelled" and p1["mode"] == "review"
    assert [c["stage"] for c in p1["calls"]] == ["initial", "review", "review", "review"]
    assert [c["corrective"] for c in p1["calls"]] == [False, False, True, False]
    assert p1["calls"][1]["problem"] == "length mismatch"
    assert p1["calls"][1]["answer"] == malformed
    assert "There are 3 lettered masks" in p1["calls"][1]["prompt"]
    assert (
        p1["calls"][0]["image"]["width_px"] == 160 and len(p1["calls"][0]["image"]["sha256"]) == 64
    )
    assert [s["keywords"] for s in p1["segmenter_calls"]] == [
        ["tree canopy", "concrete wall", "dark patch"],
        ["brick wall", "tall grass"],
    ]
    assert p1["cost"]["review_turns"] == 2 and p1["cost"]["corrective_asks"] == 1
    reported = srv.reported
    f1_tokens = sum(p + c for p, c in reported[:4])
    assert p1["cost"]["total_tokens"] == f1_tokens
    assert [i["label"] for i in p1["instances"]] == ["ground", "either", "both"]
    assert p1["platform_context"] == {
        "drone_alt_m": 10.0,
        "camera_pitch_down_deg": 45.0,
        "ground_camera_height_m": 0.5,
    }
    assert p1["prompts"]["version"] == "v1" and p1["vlm"]["model"] == "scripted-vlm"
    p2 = provenance(out, "f2")
    assert p2["calls"][0]["attempts"] == 2 and p2["instances"] == []
    p3 = provenance(out, "f3")
    assert p3["status"] == "failed" and "malformed twice" in p3["error"]
    assert [c["problem"] for c in p3["calls"]] == [None, "missing variable", "stray text"]
    assert report["cost"]["total_tokens"] == sum(p + c for p, c in reported)
    assert report["cost"]["frames_sent"] == 4 and report["cost"]["corrective_asks"] == 2
    for f in (out / "provenance").iterdir():
        assert KEY not in f.read_text()
    assert KEY not in (out / "teach_report.json").read_text()

    # resume: only the failed frame is sent again
    with ScriptedVlmServer([initial("tree canopy"), review(["keep"], ["ground"])]) as srv2:
        status2 = teach(srv2, frames, out)
    report2 = json.loads(capsys.readouterr().out)
    assert status2 == 0 and len(srv2.requests) == 2
    assert (report2["labelled"], report2["reused"], report2["failed"]) == (1, 3, 0)
    assert label_classes(out, "f3") == [0] and label_classes(out, "f1") == [0, 1, 2]
    coco2 = json.loads((out / "annotations/instances_train.json").read_text())
    assert len(coco2["images"]) == 4 and len(coco2["annotations"]) == 5


def test_single_pass_run_with_the_platform_context_from_a_mission(
    frames, tmp_path, monkeypatch, capsys, mission_copy
) -> None:
    monkeypatch.setenv("TEST_VLM_KEY", KEY)
    mission = mission_copy("brush-area")
    toml = mission / "mission.toml"
    toml.write_text(toml.read_text().replace("survey_alt_m = 10.0", "survey_alt_m = 14.5"))
    answer = single(("tree canopy", "ground"), ("concrete wall", "either"))
    out = tmp_path / "ds"
    with ScriptedVlmServer([answer] * 4) as srv:
        status = teach(srv, frames, out, "--no-review", "--mission", str(mission))
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    assert report["instances"] == {"ground": 4, "either": 4, "both": 0}
    assert report["cost"]["vlm_calls_per_frame"] == 1.0
    prompt = srv.requests[0].body["messages"][0]["content"][0]["text"]
    assert "14.5 m" in prompt and "45 degrees" in prompt and "REQUIRED_PLATFORM" in prompt
    assert provenance(out, "f1")["mode"] == "single_pass"
    assert label_classes(out, "f1") == [0, 1]


def test_a_refused_key_stops_the_run_with_one_line(frames, tmp_path, capsys) -> None:
    out = tmp_path / "ds"
    with ScriptedVlmServer([Reply(status=401)] * 4) as srv:
        status = teach(srv, frames, out)
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(srv.requests) == 1
    assert err[-1].startswith("coglance: error: stopped after f1.png") and "401" in err[-1]
    assert provenance(out, "f1")["status"] == "failed"
    assert json.loads((out / "teach_report.json").read_text())["stopped"]


def test_configuration_errors_are_one_line_and_touch_nothing(
    frames, tmp_path, capsys, monkeypatch
) -> None:
    monkeypatch.delenv("COGLANCE_VLM_ENDPOINT", raising=False)
    out = tmp_path / "ds"
    args = [
        "teach",
        "--frames",
        str(frames),
        "--out",
        str(out),
        "--model",
        "m",
        "--segmenter",
        SEGMENTER,
    ]
    assert main(args) == 2
    assert "COGLANCE_VLM_ENDPOINT" in capsys.readouterr().err
    assert main([*args, "--endpoint", "http://127.0.0.1:9/v1", "--segmenter", "grounded-sam2"]) == 2
    assert "--segmenter-weights" in capsys.readouterr().err
    weights = tmp_path / "no-weights"
    assert (
        main(
            [*args[:-2], "--endpoint", "http://127.0.0.1:9/v1", "--segmenter-weights", str(weights)]
        )
        == 2
    )
    assert "does not exist" in capsys.readouterr().err
    assert main(["teach", "--frames", str(tmp_path / "none"), "--out", str(out)]) == 2
    assert not out.exists()


def test_frame_discovery_and_splits(tmp_path) -> None:
    d = tmp_path / "frames"
    (d / "val").mkdir(parents=True)
    img = np.zeros((8, 8, 3), np.uint8)
    for name in ("a.jpg", "b.png", "notes.txt"):
        cv2.imwrite(str(d / name), img) if name != "notes.txt" else (d / name).write_text("x")
    cv2.imwrite(str(d / "val" / "c.jpg"), img)
    found = discover_frames(d, val_fraction=0.0)
    assert [(f.path.name, f.split) for f in found] == [
        ("a.jpg", "train"),
        ("b.png", "train"),
        ("c.jpg", "val"),
    ]
    names = [f"frame{i:04d}.jpg" for i in range(2000)]
    splits = [assign_split(n, val_fraction=0.2, test_fraction=0.1, seed=3) for n in names]
    assert (
        abs(splits.count("val") / 2000 - 0.2) < 0.03
        and abs(splits.count("test") / 2000 - 0.1) < 0.03
    )
    assert splits == [assign_split(n, val_fraction=0.2, test_fraction=0.1, seed=3) for n in names]
    cv2.imwrite(str(d / "a.png"), img)
    with pytest.raises(TeacherError, match="share the name"):
        discover_frames(d)
