"""Small named calibrations shared by the uq tests."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest

from coglance.uq.synthetic import CIFAR10_CLASSES, cifar_like
from coglance.uq.two_stage import TwoStage, calibrate

FIXED_TIME = datetime(2025, 3, 1, 12, 0, tzinfo=UTC)
ALLOCATION = ("ground", "either", "both")


@pytest.fixture(scope="session")
def cifar_scores() -> tuple[np.ndarray, np.ndarray]:
    """10 000 synthetic CIFAR-like softmax rows and labels (seed 0)."""
    return cifar_like(10_000, seed=0)


@pytest.fixture(scope="session")
def cifar_model(cifar_scores) -> TwoStage:
    """Calibrated on the first 4000 rows at α = ε = 0.2, δ = 0.1."""
    p, y = cifar_scores
    return calibrate(
        p[:4000], y[:4000], alpha=0.2, delta=0.1, class_names=CIFAR10_CLASSES, now=FIXED_TIME
    )


@pytest.fixture(scope="session")
def allocation_scores() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Three-class allocation-like scores with an explicit correctness flag.

    Labels follow the paper's mix (either 54.7 %, ground 32.2 %, both 13.1 %); the flag
    also fails when the (imaginary) mask misses, more often at low confidence.
    """
    rng = np.random.default_rng(42)
    n = 1500
    y = rng.choice(3, size=n, p=[0.322, 0.547, 0.131])
    logits = rng.normal(size=(n, 3))
    logits[np.arange(n), y] += rng.gamma(2.0, 1.0, n)
    p = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    mask_ok = rng.random(n) > 0.3 * (1 - p.max(axis=1))
    correct = mask_ok & (p.argmax(axis=1) == y)
    return p, y, correct
