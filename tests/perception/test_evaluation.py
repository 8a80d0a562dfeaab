"""Metrics on hand-made predictions with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from coglance.perception.decode import RawPredictions
from coglance.perception.evaluation import DetectionEvaluator, OcclusionEvaluator
from coglance.perception.types import View

H, W = 40, 60


def box_mask(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


def onehot(k: int, n: int = 3, p: float = 0.8) -> np.ndarray:
    v = np.full(n, (1 - p) / (n - 1))
    v[k] = p
    return v


@pytest.fixture
def occ() -> OcclusionEvaluator:
    gt = np.stack([box_mask(0, 0, 10, 10), box_mask(20, 0, 30, 10), box_mask(40, 20, 50, 30)])
    pred_masks = np.stack(
        [
            box_mask(0, 0, 10, 10),  # A: GT0 exactly, right label
            box_mask(20, 0, 30, 6),  # B: GT1 at IoU 0.6, wrong label
            box_mask(0, 0, 10, 10),  # C: duplicate of GT0
            box_mask(0, 30, 5, 35),  # D: on nothing
        ]
    )
    ev = OcclusionEvaluator(("ground", "either", "both"))
    ev.add(
        RawPredictions(
            boxes=np.zeros((4, 4)),
            scores=np.array([0.9, 0.8, 0.7, 0.3]),
            probs=np.stack([onehot(0), onehot(2), onehot(0), onehot(1)]),
            masks=pred_masks,
        ),
        gt_class_ids=np.array([0, 1, 2]),
        gt_boxes=np.zeros((3, 4)),
        gt_masks=gt,
    )
    return ev


def test_occlusion_precision_recall_allocation(occ: OcclusionEvaluator) -> None:
    r = occ.report(0.5)
    assert (r["n_predictions"], r["n_true"], r["n_matched"]) == (3, 3, 2)
    assert r["precision"] == pytest.approx(2 / 3) and r["recall"] == pytest.approx(2 / 3)
    assert r["f1"] == pytest.approx(2 / 3)
    assert r["allocation_accuracy"] == pytest.approx(1 / 2)
    assert r["joint_precision"] == pytest.approx(1 / 3) and r["joint_f1"] == pytest.approx(1 / 3)
    assert r["mean_matched_iou"] == pytest.approx((1.0 + 0.6) / 2)
    low = occ.report(0.1)
    assert low["precision"] == pytest.approx(2 / 4) and low["recall"] == pytest.approx(2 / 3)
    assert occ.report(0.95)["precision"] is None  # no predictions: undefined, not 0 or NaN


def test_occlusion_per_class_table(occ: OcclusionEvaluator) -> None:
    pc = occ.report(0.5)["per_class"]
    assert pc["ground"]["precision"] == pytest.approx(1 / 2)  # A matched, C a duplicate
    assert pc["ground"]["recall"] == 1.0 and pc["ground"]["allocation_accuracy"] == 1.0
    assert pc["either"]["precision"] is None and pc["either"]["recall"] == 1.0
    assert pc["either"]["allocation_accuracy"] == 0.0  # GT1 found, labelled "both"
    assert pc["both"]["precision"] == 1.0 and pc["both"]["recall"] == 0.0
    assert pc["both"]["allocation_accuracy"] is None


def test_score_units_for_calibration(occ: OcclusionEvaluator) -> None:
    u = occ.score_units(0.5)
    # A and B matched (their truths' labels); C, a duplicate of GT0, is a false positive.
    assert u["labels"].tolist() == [0, 1, -1]
    assert u["correct"].tolist() == [True, False, False]
    assert u["nearest_label"].tolist() == [0, 1, 0]  # C lies on GT0
    assert np.allclose(u["probs"].sum(1), 1.0) and u["probs"].shape == (3, 3)
    assert u["class_names"].tolist() == ["ground", "either", "both"]
    low = occ.score_units(0.1)  # every prediction is a unit; D (on nothing) too
    assert low["labels"].tolist() == [0, 1, -1, -1] and low["nearest_label"][3] == -1
    assert occ.report(0.1)["score_units_no_true_class"] == 2


def test_score_units_are_what_calibrate_reads(occ: OcclusionEvaluator, tmp_path) -> None:
    from coglance.uq.scores import load_scores

    path = tmp_path / "u.npz"
    np.savez(path, **occ.score_units(0.1))
    s = load_scores(path)
    assert s.labels.tolist() == [0, 1, -1, -1] and s.correct is not None
    assert s.class_names == ("ground", "either", "both")


def test_best_threshold_maximises_joint_f1(occ: OcclusionEvaluator) -> None:
    t, v = occ.best_threshold("joint_f1")
    # Only A is jointly right; keeping just A (t in (0.8, 0.9]) gives P=1, R=1/3.
    assert 0.8 < t <= 0.9 and v == pytest.approx(0.5)


def test_thresholding_after_matching_equals_matching_after_thresholding() -> None:
    rng = np.random.default_rng(3)
    names = ("person", "post", "crate")
    for _ in range(20):
        gt = rng.uniform(0, 50, (6, 2))
        gt_boxes = np.column_stack([gt, gt + rng.uniform(5, 15, (6, 2))])
        n = 12
        jitter = rng.normal(0, 3, (n, 4))
        boxes = gt_boxes[rng.integers(0, 6, n)] + jitter
        boxes[:, 2:] = np.maximum(boxes[:, 2:], boxes[:, :2] + 1)
        scores = rng.uniform(0, 1, n)
        probs = rng.dirichlet(np.ones(3), n)
        cls = rng.integers(0, 3, 6)
        full = DetectionEvaluator(names)
        full.add(
            RawPredictions(boxes=boxes, scores=scores, probs=probs),
            gt_class_ids=cls,
            gt_boxes=gt_boxes,
        )
        for t in (0.2, 0.5, 0.8):
            keep = scores >= t
            part = DetectionEvaluator(names)
            part.add(
                RawPredictions(boxes=boxes[keep], scores=scores[keep], probs=probs[keep]),
                gt_class_ids=cls,
                gt_boxes=gt_boxes,
            )
            a, b = full.report(t), part.report(t)
            for key in ("precision", "recall", "accuracy", "joint_f1"):
                assert a[key] == b[key]
            assert a["per_class"] == b["per_class"]


def test_detection_per_class_and_by_view() -> None:
    names = ("person", "post")
    ev = DetectionEvaluator(names)
    gt = np.array([[0, 0, 10, 20], [30, 0, 34, 20]], float)
    # Aerial frame: person found but called a post; post missed.
    ev.add(
        RawPredictions(boxes=gt[:1], scores=np.array([0.9]), probs=np.array([[0.3, 0.7]])),
        gt_class_ids=np.array([0, 1]),
        gt_boxes=gt,
        view=View.AERIAL,
    )
    # Ground frame: both found, both right.
    ev.add(
        RawPredictions(
            boxes=gt, scores=np.array([0.9, 0.8]), probs=np.array([[0.9, 0.1], [0.2, 0.8]])
        ),
        gt_class_ids=np.array([0, 1]),
        gt_boxes=gt,
        view=View.GROUND,
    )
    r = ev.report(0.5)
    assert r["accuracy"] == pytest.approx(2 / 3)
    assert r["per_class"]["person"]["recall"] == pytest.approx(1 / 2)  # class-aware
    assert r["per_class"]["person"]["precision"] == 1.0
    assert r["per_class"]["post"]["precision"] == pytest.approx(1 / 2)
    assert r["by_view"]["aerial"]["accuracy"] == 0.0 and r["by_view"]["aerial"]["recall"] == 0.5
    assert r["by_view"]["ground"]["accuracy"] == 1.0 and r["by_view"]["ground"]["recall"] == 1.0
    assert "unknown" not in r["by_view"]
    u = ev.score_units(0.5)
    assert u["view"].tolist() == [0, 1, 1] and u["correct"].tolist() == [False, True, True]
    assert r["visibility"] is None  # no visible fractions given


def test_person_recall_counts_only_people_at_least_30_percent_visible() -> None:
    ev = DetectionEvaluator(("person", "distractor"))
    gt = np.array([[0, 0, 10, 20], [30, 0, 34, 20], [50, 0, 56, 20]], float)
    ev.add(  # the two well-visible people are found (one mislabelled), the hidden one not
        RawPredictions(
            boxes=gt[:2], scores=np.array([0.9, 0.8]), probs=np.array([[0.9, 0.1], [0.4, 0.6]])
        ),
        gt_class_ids=np.array([0, 0, 0]),
        gt_boxes=gt,
        view=View.GROUND,
        gt_visible=np.array([1.0, 0.45, 0.1]),
    )
    v = ev.report(0.5)["visibility"]
    assert v["min_fraction"] == 0.3 and v["n_unknown"] == 0
    assert v["per_class"]["person"] == {"n_true": 2, "recall": 0.5, "recall_any_label": 1.0}
    assert v["by_view"]["ground"]["person"]["n_true"] == 2 and "aerial" not in v["by_view"]
    assert ev.report(0.5)["per_class"]["person"]["recall"] == pytest.approx(1 / 3)


def test_recall_by_size_bands_uses_mask_area_else_box_area() -> None:
    # Occlusions: the band comes from the mask's pixel count, not its box.
    ev = OcclusionEvaluator(("ground", "either", "both"))
    small = box_mask(0, 0, 5, 5)  # 25 px → √ 5
    mid = box_mask(20, 0, 35, 15)  # 225 px → √ 15
    ring = box_mask(40, 0, 60, 40) & ~box_mask(41, 1, 59, 39)  # box 20×40, mask 116 px
    gt = np.stack([small, mid, ring])
    ev.add(
        RawPredictions(
            boxes=np.array([[20, 0, 35, 15]], float),
            scores=np.array([0.9]),
            probs=np.array([onehot(1)]),
            masks=mid[None],
        ),
        gt_class_ids=np.array([0, 1, 2]),
        gt_boxes=np.array([[0, 0, 5, 5], [20, 0, 35, 15], [40, 0, 60, 40]], float),
        gt_masks=gt,
    )
    b = ev.report(0.5)["by_size"]
    assert list(b) == ["<10", "10-20", "20-40", ">=40"]
    assert b["<10"] == {"n_true": 1, "recall": 0.0, "recall_right_label": 0.0}
    assert b["10-20"] == {"n_true": 2, "recall": 0.5, "recall_right_label": 0.5}  # mid + ring
    assert b["20-40"]["n_true"] == 0 and b["20-40"]["recall"] is None

    # Detections: box area; the visible people also get their own bands.
    det = DetectionEvaluator(("person", "distractor"))
    boxes = np.array([[0, 0, 4, 9], [10, 0, 40, 30], [50, 0, 52, 2]], float)  # √36, √900, √4
    det.add(
        RawPredictions(
            boxes=boxes[:2], scores=np.array([0.9, 0.8]), probs=np.array([[0.9, 0.1], [0.2, 0.8]])
        ),
        gt_class_ids=np.array([0, 0, 0]),
        gt_boxes=boxes,
        view=View.AERIAL,
        gt_visible=np.array([1.0, 1.0, 0.1]),
    )
    r = det.report(0.5)
    assert r["by_size"]["<10"] == {"n_true": 2, "recall": 0.5, "recall_right_label": 0.5}
    assert r["by_size"]["20-40"] == {"n_true": 1, "recall": 1.0, "recall_right_label": 0.0}
    people = r["visibility"]["by_size"]["person"]
    assert people["<10"]["n_true"] == 1 and people["<10"]["recall"] == 1.0  # the hidden one out
    assert r["visibility"]["by_view_size"]["aerial"]["person"]["20-40"]["recall"] == 1.0
