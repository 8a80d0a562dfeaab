"""The shipped models and calibrations: they load, they are what the manifest says, and
they work on freshly rendered held-out frames. Nothing here trains anything.

Tolerances: a handful of frames is a small sample, so the bounds sit well below the
figures measured on the 640-frame held-out test split (docs/perception.md): they catch
a broken, mismatched or mis-exported model, not a few points of accuracy.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from coglance.labels import PLATFORM_LABELS
from coglance.perception.evaluation import DetectionEvaluator, OcclusionEvaluator
from coglance.perception.predictors import load_model
from coglance.perception.types import View
from coglance.perception.weights import (
    ALLOCATION_LEVELS,
    DETECTION_LEVELS,
    default_detector,
    default_paths,
    default_segmenter,
    manifest,
)
from coglance.sim.frames import held_out_frames
from coglance.uq import Abstained, Certified, load

NAMES = tuple(lab.value for lab in PLATFORM_LABELS)


@pytest.fixture(scope="module")
def aerial():
    return list(held_out_frames(4, 4, seed=93_000))


@pytest.fixture(scope="module")
def ground():
    return list(held_out_frames(3, 4, ground_fraction=1.0, seed=94_000))


@pytest.fixture(scope="module")
def seg():
    return default_segmenter(threads=1)


@pytest.fixture(scope="module")
def det():
    return default_detector(threads=1)


def test_every_shipped_file_is_there_small_and_in_the_manifest() -> None:
    paths = default_paths()
    doc = manifest()
    for name, p in paths.files().items():
        if name == "manifest":
            continue
        entry = doc["files"][name]
        assert entry["bytes"] == p.stat().st_size
        assert entry["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest()
    for p in (paths.occlusion_onnx, paths.detector_onnx, paths.occlusion_checkpoint):
        assert p.stat().st_size <= 10 * 2**20
    assert doc["models"]["occlusion"]["class_names"] == list(NAMES)
    assert doc["models"]["detector"]["class_names"][0] == "person"
    assert doc["calibration"]["allocation"]["levels"] == ALLOCATION_LEVELS
    assert doc["calibration"]["detection"]["levels"] == DETECTION_LEVELS


def test_shipped_occlusion_model_on_fresh_aerial_frames(seg, aerial) -> None:
    assert seg.class_names == NAMES
    ev = OcclusionEvaluator(NAMES)
    footprints = total = 0
    for sf in aerial:
        preds = seg.predict(sf.frame)
        truths = [o for o in sf.truth.occlusions if o.pixels >= 40 and o.label is not None]
        raw = seg.predict_raw(sf.frame.image_bgr)
        ev.add(
            raw,
            gt_class_ids=np.array([NAMES.index(o.label.value) for o in truths], np.int64),
            gt_boxes=np.array([o.box_px for o in truths], float).reshape(-1, 4),
            gt_masks=np.array([o.mask for o in truths], bool).reshape(-1, 240, 320),
        )
        total += len(preds)
        footprints += sum(p.footprint_enu is not None for p in preds)
    r = ev.report(seg.conf_threshold)
    assert r["n_true"] >= 40
    assert r["precision"] >= 0.6 and r["recall"] >= 0.5
    assert r["allocation_accuracy"] >= 0.6
    assert footprints >= 0.9 * total > 0  # aerial masks lie below the horizon


def test_shipped_detector_finds_people_from_both_views(det, aerial, ground) -> None:
    names = det.class_names
    ev = DetectionEvaluator(names)
    for sf in aerial + ground:
        targets = [t for t in sf.truth.targets if t.box_px is not None and t.visible_px >= 12]
        ev.add(
            det.predict_raw(sf.frame.image_bgr),
            gt_class_ids=np.array([names.index(t.category) for t in targets], np.int64),
            gt_boxes=np.array([t.box_px for t in targets], float).reshape(-1, 4),
            view=sf.frame.view,
            gt_visible=np.array([t.visible_fraction for t in targets]),
        )
    vis = ev.report(det.conf_threshold)["visibility"]
    people = vis["per_class"]["person"]
    assert people["n_true"] >= 10
    assert people["recall"] >= 0.6
    dets = det.predict(ground[0].frame)
    assert all(d.class_names == names for d in dets)
    assert ground[0].frame.view is View.GROUND


def test_calibrations_load_for_the_shipped_models_and_certify(seg, det, aerial) -> None:
    paths = default_paths()
    alloc = load(paths.allocation_calibration, class_names=seg.class_names)
    person = load(paths.detection_calibration, class_names=det.class_names)
    assert (alloc.alpha, alloc.delta, alloc.epsilon) == (0.15, 0.1, 0.15)
    assert (person.alpha, person.delta, person.epsilon) == (0.2, 0.1, 0.2)
    # stage 1 thresholds the model's objectness × max softmax, as calibrated
    assert alloc.score == person.score == "objectness_x_max_prob"
    preds = [p for sf in aerial for p in seg.predict(sf.frame)]
    probs = np.array([p.probs for p in preds])
    outcomes = alloc.certify(probs, np.array([p.confidence for p in preds]))
    assert len(outcomes) == len(probs) > 0
    assert all(isinstance(o, Certified | Abstained) for o in outcomes)
    assert any(isinstance(o, Certified) for o in outcomes)
    assert paths.allocation_report.is_file() and paths.detection_report.is_file()


def test_the_shipped_checkpoints_are_the_onnx_models(aerial) -> None:
    paths = default_paths()
    img = aerial[0].frame.image_bgr
    for pt, onnx in (
        (paths.occlusion_checkpoint, paths.occlusion_onnx),
        (paths.detector_checkpoint, paths.detector_onnx),
    ):
        a = load_model(pt).predict_raw(img, threshold=0.2)
        b = load_model(onnx, threads=1).predict_raw(img, threshold=0.2)
        assert len(a) == len(b)
        assert np.allclose(a.scores, b.scores, atol=1e-3)
        assert np.allclose(a.boxes, b.boxes, atol=0.5)
