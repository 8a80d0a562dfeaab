"""Fitting noise settings to a target teacher quality (measured, not by construction)."""

from __future__ import annotations

import numpy as np
import pytest

from coglance.labels import PLATFORM_LABELS
from coglance.perception.teacher.noise_fit import fit_noise, measure_noise
from coglance.perception.teacher.presets import PRESETS, TARGETS
from coglance.perception.teacher.quality import QualityTargets
from coglance.perception.teacher.simulated import NoiseSettings, TruthFrame, TruthObject

H, W = 48, 64


def synthetic_frames(n: int, seed: int = 0) -> list[TruthFrame]:
    """Frames of 3–5 rectangles (random labels, some touching) and 2 small negatives."""
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(n):
        occ, neg = [], []
        for j in range(int(rng.integers(3, 6))):
            m = np.zeros((H, W), bool)
            x, y = int(rng.integers(0, W - 14)), int(rng.integers(0, H - 12))
            m[y : y + int(rng.integers(6, 12)), x : x + int(rng.integers(6, 14))] = True
            occ.append(TruthObject(key=f"s{k // 4}/o{j}", mask=m, label=PLATFORM_LABELS[j % 3]))
        for j in range(2):
            m = np.zeros((H, W), bool)
            x, y = int(rng.integers(0, W - 5)), int(rng.integers(0, H - 5))
            m[y : y + 5, x : x + 5] = True
            neg.append(TruthObject(key=f"s{k // 4}/n{j}", mask=m, label=None))
        frames.append(
            TruthFrame(
                name=f"f{k}", height_px=H, width_px=W, occlusions=tuple(occ), negatives=tuple(neg)
            )
        )
    return frames


def test_the_exact_teacher_measures_perfect() -> None:
    report, spurious = measure_noise(synthetic_frames(10), NoiseSettings.exact(), seed=0)
    assert report["precision"] == report["recall"] == report["allocation_accuracy"] == 1.0
    assert sum(spurious.values()) == 0


def test_fit_reaches_overall_targets_on_its_frames() -> None:
    frames = synthetic_frames(80)
    target = QualityTargets(
        name="t",
        precision=0.6,
        recall=0.7,
        allocation=0.8,
        per_class={c.value: (0.6, 0.7, 0.8) for c in PLATFORM_LABELS},
    )
    start = PRESETS["self-review"].with_(persistence=0.0, misalign_prob=0.1, merge_prob=0.1)
    res = fit_noise(frames, target, start, seed=0, rounds=9)
    r = res.report
    assert r["precision"] == pytest.approx(0.6, abs=0.05)
    assert r["recall"] == pytest.approx(0.7, abs=0.05)
    assert r["allocation_accuracy"] == pytest.approx(0.8, abs=0.05)
    assert len(res.rounds) == 10
    # the assumptions of the setting are kept, the fitted fields moved
    assert res.settings.misalign_prob == 0.1 and res.settings.persistence == 0.0
    assert res.settings.miss_prob != start.miss_prob
    # and the same measurement on the same frames gives the same report (deterministic)
    again, _ = measure_noise(frames, res.settings, seed=0)
    assert again["precision"] == r["precision"] and again["recall"] == r["recall"]


def test_targets_of_the_presets_are_the_papers() -> None:
    assert (TARGETS["no-review"].precision, TARGETS["no-review"].recall) == (0.458, 0.543)
    assert TARGETS["self-review"].allocation == 0.850
    assert set(TARGETS) == set(PRESETS)
