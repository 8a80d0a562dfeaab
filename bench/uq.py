"""Benchmark of the two-stage calibration (``uq/``): 10⁶ samples, 1001-point grid.

Prints a table of wall-clock times (best of ``--repeat`` runs) for

* stage 1 alone (``calibrate_risk``: counts, bounds, fixed-sequence scan),
* both stages from softmax scores (``calibrate``: validation, hashing, stage 1,
  stage 2 on the abstained samples),
* certifying the 10⁶ samples (``TwoStage.certify_batch``),
* a baseline measured in the same run: stage 1's counts computed the straightforward
  way, one boolean mask per grid point (``O(n·G)``), with the same bounds and scan,

and the ratio of the baseline to stage 1. Target: full calibration under 1 s.

Run: ``python bench/uq.py [--n 1000000] [--classes 10] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

# This file is named like the package it measures: take bench/ off the import path
# (Python puts the script's directory first) and make sure the repository is on it.
import numpy as np

from coglance.uq.risk import RiskCalibration, RiskCurve, calibrate_risk, default_grid
from coglance.uq.synthetic import cifar_like
from coglance.uq.two_stage import calibrate


def best_of(repeat: int, fn: Callable[[], object]) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def masks_baseline(conf: np.ndarray, correct: np.ndarray, grid: np.ndarray) -> RiskCalibration:
    wrong = ~correct
    n_ret = np.empty(grid.size, dtype=np.int64)
    n_err = np.empty(grid.size, dtype=np.int64)
    for j, lam in enumerate(grid):
        keep = conf >= lam
        n_ret[j] = np.count_nonzero(keep)
        n_err[j] = np.count_nonzero(keep & wrong)
    curve = RiskCurve(grid=grid, n_retained=n_ret, n_errors=n_err, n_total=conf.size)
    return RiskCalibration.from_curve(curve, alpha=0.2, delta=0.1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--classes", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    probs, labels = cifar_like(args.n, seed=0, n_classes=args.classes)
    top = probs.argmax(axis=1)
    conf = probs[np.arange(args.n), top]
    correct = top == labels
    grid = default_grid(0.001)

    t_stage1, r1 = best_of(
        args.repeat, lambda: calibrate_risk(conf, correct, alpha=0.2, delta=0.1, grid=grid)
    )
    t_full, model = best_of(
        args.repeat, lambda: calibrate(probs, labels, alpha=0.2, delta=0.1, epsilon=0.2)
    )
    t_cert, _ = best_of(args.repeat, lambda: model.certify_batch(probs))  # type: ignore[union-attr]
    t_base, rb = best_of(1, lambda: masks_baseline(conf, correct, grid))
    assert rb.lambda_hat == r1.lambda_hat  # type: ignore[union-attr]

    rows = [
        ("stage 1 (calibrate_risk)", t_stage1),
        ("both stages (calibrate)", t_full),
        ("certify_batch", t_cert),
        ("baseline: one mask per grid point", t_base),
    ]
    print(f"uq bench: n={args.n:,} samples, K={args.classes}, grid={grid.size} points")
    print(f"{'step':<36}{'seconds':>10}")
    for name, t in rows:
        print(f"{name:<36}{t:>10.3f}")
    print(f"baseline / stage 1 = {t_base / t_stage1:.1f}x")
    print(f"full calibration under 1 s: {'yes' if t_full < 1.0 else 'NO'}")
    print(f"lambda_hat={model.lambda_hat}  q_hat={model.conformal.q_hat:.4f}")  # type: ignore[union-attr]


if __name__ == "__main__":
    main()
