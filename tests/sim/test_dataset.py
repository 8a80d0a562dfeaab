"""The dataset generator: formats other tools read, splits by scene, identical bytes."""

from __future__ import annotations

import hashlib
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from coglance.errors import SimulationError
from coglance.mission.spec import Scenario
from coglance.sim.dataset import DatasetConfig, generate_dataset, plan_scenes

CFG = DatasetConfig(scenario=None, frames=12, seed=7, frames_per_scene=4, ground_fraction=0.25)


def digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "a"
    generate_dataset(CFG, out, workers=1, progress=False)
    return out


def test_the_same_seed_gives_byte_identical_files_with_any_number_of_workers(
    dataset: Path, tmp_path: Path
) -> None:
    generate_dataset(CFG, tmp_path / "b", workers=2, progress=False)
    a, b = digest(dataset), digest(tmp_path / "b")
    assert len(a) > 12 * 4
    assert a == b


def test_scenes_not_frames_are_split(dataset: Path) -> None:
    scenes_of = defaultdict(set)
    for meta in (dataset / "meta").rglob("*.json"):
        m = json.loads(meta.read_text())
        scenes_of[m["split"]].add(m["scene"])
        assert meta.parent.name == m["split"]
    assert set(scenes_of) == {"train", "val", "test"}
    assert not (
        scenes_of["train"] & scenes_of["val"]
        or scenes_of["train"] & scenes_of["test"]
        or scenes_of["val"] & scenes_of["test"]
    )


def test_plan_gives_every_split_a_scene_and_keeps_the_frame_count() -> None:
    jobs = plan_scenes(DatasetConfig(scenario=Scenario.BRUSH, frames=2000, seed=1))
    assert sum(j.frames for j in jobs) == 2000
    counts = {s: sum(j.split == s for j in jobs) for s in ("train", "val", "test")}
    assert counts["train"] > 5 * counts["val"] > 0 and counts["test"] > 0
    assert len({j.seed for j in jobs}) == len(jobs)


def test_yolo_segmentation_labels_are_well_formed(dataset: Path) -> None:
    n = 0
    for txt in (dataset / "labels").rglob("*.txt"):
        assert (dataset / "images" / txt.parent.name / f"{txt.stem}.png").exists()
        for line in txt.read_text().splitlines():
            v = line.split()
            assert v[0] in ("0", "1", "2")
            xy = np.asarray(v[1:], float)
            assert len(xy) >= 6 and len(xy) % 2 == 0
            assert xy.min() >= 0 and xy.max() <= 1
            n += 1
    assert n > 12  # several occlusions per frame


def test_coco_matches_the_yolo_labels(dataset: Path) -> None:
    for split in ("train", "val", "test"):
        doc = json.loads((dataset / "annotations" / f"instances_{split}.json").read_text())
        assert [c["name"] for c in doc["categories"]] == ["ground", "either", "both"]
        images = {im["id"]: im for im in doc["images"]}
        per_image = defaultdict(list)
        for ann in doc["annotations"]:
            im = images[ann["image_id"]]
            x, y, w, h = ann["bbox"]
            assert (
                ann["area"] > 0
                and w > 0
                and h > 0
                and x + w <= im["width"]
                and y + h <= im["height"]
            )
            per_image[im["file_name"]].append(ann["category_id"] - 1)
        for im in images.values():
            stem = Path(im["file_name"]).stem
            yolo = [
                int(line.split()[0])
                for line in (dataset / "labels" / split / f"{stem}.txt").read_text().splitlines()
            ]
            assert sorted(yolo) == sorted(per_image[im["file_name"]])


def test_detection_labels_and_metadata_agree(dataset: Path) -> None:
    boxes = 0
    for meta in (dataset / "meta").rglob("*.json"):
        m = json.loads(meta.read_text())
        k = m["camera"]["intrinsics"]
        assert (k["width_px"], k["height_px"]) == (320, 240)
        assert set(m["camera"]["pose"]) == {
            "east_m",
            "north_m",
            "up_m",
            "yaw_deg",
            "pitch_deg",
            "roll_deg",
        }
        assert m["view"] in ("aerial", "ground")
        for o in m["occluders"]:
            assert len(o["footprint_enu"]) >= 3 and o["pixels"] > 0
        labelled = [
            t for t in m["targets"] if t["box_px"] is not None and t["visible_px"] >= CFG.min_box_px
        ]
        lines = (
            (dataset / "labels_detect" / m["split"] / f"{meta.stem}.txt").read_text().splitlines()
        )
        assert len(lines) == len(labelled)
        for t, line in zip(labelled, lines, strict=True):
            assert int(line.split()[0]) == (0 if t["category"] == "person" else 1)
            assert 0 < t["visible_fraction"] <= 1
        boxes += len(lines)
    assert boxes > 0
    summary = json.loads((dataset / "summary.json").read_text())
    assert sum(s["boxes"] for s in summary["splits"].values()) == boxes
    assert sum(s["frames"] for s in summary["splits"].values()) == 12
    assert (dataset / "scenes" / "s00000.json").exists()
    assert "names:" in (dataset / "dataset.yaml").read_text()


def test_a_non_empty_output_directory_is_refused(dataset: Path) -> None:
    with pytest.raises(SimulationError, match="not empty"):
        generate_dataset(CFG, dataset, workers=1, progress=False)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(frames=0),
        dict(frames_per_scene=0),
        dict(ground_fraction=1.5),
        dict(split=(0.5, 0.2, 0.2)),
        dict(width_px=8),
    ],
)
def test_bad_configurations_are_refused(kwargs: dict) -> None:
    base = dict(scenario=None, frames=10, seed=0)
    with pytest.raises(SimulationError):
        DatasetConfig(**{**base, **kwargs})


def test_people_density_adds_people_and_keeps_the_rest_of_the_scene() -> None:
    from dataclasses import replace

    from coglance.sim.dataset import scene_world

    job = plan_scenes(DatasetConfig(scenario=Scenario.BRUSH, frames=16, seed=3))[0]
    base = scene_world(job)
    dense = scene_world(replace(job, people_per_ha=90.0))
    assert len(dense.people) > 2 * len(base.people) > 0
    assert [o.occluder_id for o in dense.occluders] == [o.occluder_id for o in base.occluders]
    assert [d.distractor_id for d in dense.distractors] == [
        d.distractor_id for d in base.distractors
    ]
    with pytest.raises(SimulationError, match="people_per_ha"):
        DatasetConfig(scenario=None, frames=4, seed=0, people_per_ha=0.0)
