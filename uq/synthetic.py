"""Seeded synthetic softmax outputs for examples, benchmarks and tests.

:func:`cifar_like` imitates a small 10-class image classifier (the paper's CIFAR-10
illustration of the two-stage scheme): each sample has a true class, a random
difficulty, Gaussian logit noise, and an over-confident temperature, so the accuracy
is moderate (≈ 50 %) and the confidence spread wide — enough structure for both
stages to have something to do. It is not CIFAR-10 and claims nothing about it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["CIFAR10_CLASSES", "cifar_like", "softmax"]

CIFAR10_CLASSES: tuple[str, ...] = (
    "airplane",
    "automobile",
    "bird",
    "cat",
    "deer",
    "dog",
    "frog",
    "horse",
    "ship",
    "truck",
)


def softmax(logits: npt.ArrayLike, axis: int = -1) -> npt.NDArray[np.float64]:
    """Numerically stable softmax along ``axis``."""
    z = np.asarray(logits, dtype=np.float64)
    z = z - z.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


def cifar_like(
    n: int,
    *,
    seed: int,
    n_classes: int = 10,
    signal: float = 1.6,
    temperature: float = 0.45,
    difficulty_shape: float = 3.0,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """``n`` synthetic softmax vectors and their true labels.

    Logits are standard normal noise plus ``signal · d`` on the true class, with a
    per-sample ease ``d ~ Gamma(shape, 1/shape)`` (mean 1), divided by
    ``temperature``.

    Returns
    -------
    probs : ndarray, shape ``(n, n_classes)``
    labels : ndarray of int64, shape ``(n,)``
    """
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, n_classes, size=n)
    ease = rng.gamma(difficulty_shape, 1.0 / difficulty_shape, size=n)
    logits = rng.normal(size=(n, n_classes))
    logits[np.arange(n), labels] += signal * ease
    return softmax(logits / temperature), labels.astype(np.int64)
