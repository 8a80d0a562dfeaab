"""Stage 1: selective abstention with a risk guarantee (Learn-then-Test).

Given calibration confidences ``P̂ = max softmax`` and correctness flags, for every
threshold ``λ`` of a grid:

* ``n(λ)`` = how many calibration samples have ``P̂ ≥ λ`` (the *retained* ones),
* ``k(λ)`` = how many of those are wrong (an integer count, never ``R̂·n`` in floating
  point: ``(235/1274)·1274`` is ``234.99999999999997`` and ``binom.cdf`` would floor it),
* ``R̂(λ) = k(λ) / n(λ)``, and the exact binomial (one-sided Clopper–Pearson) upper
  confidence bound ``R̂⁺(λ) = sup{r : BinomCDF(k; n, r) ≥ δ} = Beta⁻¹(1-δ; k+1, n-k)``.

Fixed-sequence testing scans the grid from the highest ``λ`` downwards and stops at the
first ``λ`` with ``R̂⁺(λ) > α``; ``λ̂`` is the last threshold before that failure. Then,
with probability at least ``1 - δ`` over the calibration draw, a test prediction with
``P̂ ≥ λ̂`` is wrong with probability at most ``α`` (Angelopoulos et al., "Learn then
Test", 2022; the paper's §UQ, stage 1). Grid points with ``n(λ) <`` ``min_support`` are
skipped rather than tested: otherwise the sparsely populated top of the grid would fail
at once and everything would abstain.

Every count for every grid point comes from one ``searchsorted`` and one ``bincount``;
there is no Python loop over samples or grid points, and the same functions accept a
leading batch axis (many calibration draws at once) for the statistical tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy import special

from coglance.errors import CalibrationError
from coglance.uq.inputs import check_confidences, check_correct, check_level

__all__ = [
    "DEFAULT_GRID_STEP",
    "DEFAULT_MIN_SUPPORT",
    "GridSpec",
    "RiskCalibration",
    "RiskCurve",
    "calibrate_risk",
    "clopper_pearson_upper",
    "default_grid",
    "fixed_sequence_select",
    "make_grid",
    "risk_curve",
]

#: Spacing of the default threshold grid over [0, 1] (1001 points).
DEFAULT_GRID_STEP = 0.001
#: Grid points retaining fewer calibration samples than this are not tested.
DEFAULT_MIN_SUPPORT = 25

#: What a caller may pass as ``grid``: ``None`` (the default grid), ``"unique"`` (the
#: distinct calibration confidences) or explicit thresholds.
GridSpec = Sequence[float] | npt.NDArray[np.float64] | Literal["unique"] | None

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


def default_grid(step: float = DEFAULT_GRID_STEP) -> FloatArray:
    """Thresholds ``0, step, 2·step, …, 1`` computed as ``i / m`` (correctly rounded).

    ``step`` must divide 1 into a whole number ``m`` of steps (0.01, 0.001, 1e-4 …).
    """
    if not (isinstance(step, int | float) and 0.0 < step <= 0.5):
        raise CalibrationError(f"grid step must be in (0, 0.5], got {step!r}")
    m = round(1.0 / step)
    if abs(m * step - 1.0) > 1e-9:
        raise CalibrationError(f"grid step {step!r} does not divide [0, 1] into whole steps")
    return np.arange(m + 1, dtype=np.float64) / m


def make_grid(grid: GridSpec, confidences: FloatArray | None = None) -> FloatArray:
    """Turn a :data:`GridSpec` into sorted, distinct, finite thresholds, shape ``(G,)``."""
    if grid is None:
        return default_grid()
    if isinstance(grid, str):
        if grid != "unique":
            raise CalibrationError(f"grid must be thresholds, None or 'unique', got {grid!r}")
        if confidences is None:
            raise CalibrationError("grid='unique' needs the calibration confidences")
        return np.unique(np.asarray(confidences, dtype=np.float64))
    g = np.asarray(grid, dtype=np.float64)
    if g.ndim != 1 or g.size == 0:
        raise CalibrationError(f"grid must be a non-empty 1-D list of thresholds, got {g.shape}")
    if not np.isfinite(g).all():
        raise CalibrationError("grid thresholds must be finite")
    return np.unique(g)


def clopper_pearson_upper(
    k: npt.ArrayLike, n: npt.ArrayLike, delta: float
) -> npt.NDArray[np.float64]:
    """Exact one-sided binomial upper confidence bound on an error rate.

    ``sup{r : BinomCDF(k; n, r) ≥ δ}``, which equals ``Beta⁻¹(1 - δ; k + 1, n - k)``
    (``scipy.stats.beta.ppf(1 - delta, k + 1, n - k)``); 1 when ``k = n`` (including
    ``n = 0``: nothing observed bounds nothing).

    Parameters
    ----------
    k, n
        Integer error counts and sample counts, broadcastable, ``0 ≤ k ≤ n``.
    delta
        Failure probability, in (0, 1).

    Returns
    -------
    ndarray of float64
        The bound, in [0, 1], with the broadcast shape of ``k`` and ``n``.
    """
    delta = check_level(delta, "delta")
    k_a = np.asarray(k)
    n_a = np.asarray(n)
    for name, a in (("k", k_a), ("n", n_a)):
        if a.dtype.kind not in "iu":
            raise CalibrationError(
                f"{name} must be integer counts (got dtype {a.dtype}); pass the error count, "
                "not R̂·n, which floating point does not keep whole"
            )
    k_b, n_b = np.broadcast_arrays(k_a.astype(np.int64), n_a.astype(np.int64))
    if ((k_b < 0) | (k_b > n_b)).any():
        raise CalibrationError("error counts must satisfy 0 <= k <= n")
    out = np.ones(k_b.shape, dtype=np.float64)
    live = k_b < n_b
    if live.any():
        kk = k_b[live]
        nn = n_b[live]
        if kk.size > 4096:
            # Calibration curves repeat (k, n) pairs a lot (plateaus between samples,
            # many draws in a batch): invert each distinct pair once.
            key = kk * (int(nn.max()) + 1) + nn
            uniq, inverse = np.unique(key, return_inverse=True)
            uk = uniq // (int(nn.max()) + 1)
            un = uniq % (int(nn.max()) + 1)
            out[live] = special.betaincinv(uk + 1, un - uk, 1.0 - delta)[inverse]
        else:
            out[live] = special.betaincinv(kk + 1, nn - kk, 1.0 - delta)
    return out


@dataclass(frozen=True, kw_only=True, eq=False)
class RiskCurve:
    """Counts at every threshold of a grid, for one calibration set or a batch of them.

    Attributes
    ----------
    grid
        Thresholds ``λ``, shape ``(G,)``, strictly increasing.
    n_retained
        ``n(λ)``: samples with ``P̂ ≥ λ``, int64, shape ``(..., G)``.
    n_errors
        ``k(λ)``: wrong samples among them, int64, shape ``(..., G)``.
    n_total
        Calibration samples per set.
    """

    grid: FloatArray
    n_retained: IntArray
    n_errors: IntArray
    n_total: int

    def empirical_risk(self) -> FloatArray:
        """``R̂(λ) = k/n``; reported as 0 where ``n(λ) = 0`` (no errors among no samples)."""
        n = self.n_retained
        return np.where(n > 0, self.n_errors / np.maximum(n, 1), 0.0)

    def upper_bound(self, delta: float) -> FloatArray:
        """``R̂⁺(λ)`` for every grid point (1 where ``n(λ) = 0``)."""
        return clopper_pearson_upper(self.n_errors, self.n_retained, delta)

    def fraction_retained(self) -> FloatArray:
        return self.n_retained / max(self.n_total, 1)


def risk_curve(
    confidences: npt.ArrayLike, correct: npt.ArrayLike, grid: npt.ArrayLike
) -> RiskCurve:
    """``n(λ)`` and ``k(λ)`` at every grid point, exactly, ties included.

    Parameters
    ----------
    confidences
        ``P̂``, shape ``(n,)`` or ``(D, n)`` for ``D`` calibration sets at once.
    correct
        Correctness flags, same shape (bool).
    grid
        Sorted distinct thresholds, shape ``(G,)``.

    Notes
    -----
    A sample with ``P̂ = c`` is retained at every ``λ_j ≤ c``, i.e. for ``j ≤ b(c)``
    with ``b(c) = searchsorted(grid, c, "right") - 1``. Counting samples per ``b`` with
    ``bincount`` and summing from the top gives ``n(λ)`` in ``O(n log G + G)``.
    """
    c = np.asarray(confidences, dtype=np.float64)
    ok = np.asarray(correct, dtype=bool)
    g = np.array(grid, dtype=np.float64)  # a copy: calibrations freeze their arrays
    if c.shape != ok.shape or c.ndim not in (1, 2):
        raise CalibrationError(
            f"confidences and correct must share a shape (n,) or (D, n); got {c.shape} "
            f"and {ok.shape}"
        )
    if g.ndim != 1 or g.size == 0 or (g.size > 1 and not (np.diff(g) > 0).all()):
        raise CalibrationError("grid must be a non-empty strictly increasing 1-D array")
    batch = c.reshape(-1, c.shape[-1])
    wrong = ~ok.reshape(batch.shape)
    d, n = batch.shape
    size = g.size
    # bin b + 1 in 0..G: 0 means "below every threshold".
    bins = np.searchsorted(g, batch.ravel(), side="right").reshape(d, n)
    keys = bins + (np.arange(d, dtype=np.int64) * (size + 1))[:, None]
    per_bin = np.bincount(keys.ravel(), minlength=d * (size + 1)).reshape(d, size + 1)
    err_bin = np.bincount(keys[wrong], minlength=d * (size + 1)).reshape(d, size + 1)
    # n(λ_j) = samples in bins j+1..G  (reverse cumulative sum, dropping bin 0).
    n_ret = np.cumsum(per_bin[:, :0:-1], axis=1)[:, ::-1].astype(np.int64)
    n_err = np.cumsum(err_bin[:, :0:-1], axis=1)[:, ::-1].astype(np.int64)
    shape = (*c.shape[:-1], size)
    return RiskCurve(
        grid=g, n_retained=n_ret.reshape(shape), n_errors=n_err.reshape(shape), n_total=n
    )


def fixed_sequence_select(
    upper_bounds: npt.ArrayLike,
    n_retained: npt.ArrayLike,
    *,
    alpha: float,
    min_support: int,
) -> tuple[IntArray, IntArray]:
    """Fixed-sequence testing from the highest threshold down.

    Parameters
    ----------
    upper_bounds
        ``R̂⁺(λ)`` on an increasing grid, shape ``(..., G)``.
    n_retained
        ``n(λ)``, same shape; points with ``n(λ) < min_support`` are skipped.
    alpha
        Risk tolerance; a point passes when ``R̂⁺(λ) ≤ α``.
    min_support
        Smallest ``n(λ)`` a tested grid point must have.

    Returns
    -------
    (selected, first_failure)
        Grid indices, shape ``(...)``: ``selected`` is ``λ̂``'s index (the lowest
        threshold passing before the first failure, scanning down), ``first_failure``
        the index where the scan stopped; ``-1`` where there is none.
    """
    ub = np.asarray(upper_bounds, dtype=np.float64)
    nr = np.asarray(n_retained)
    if ub.shape != nr.shape or ub.ndim == 0:
        raise CalibrationError("upper_bounds and n_retained must share a shape (..., G)")
    size = ub.shape[-1]
    tested = nr >= min_support
    fail = tested & (ub > alpha)
    any_fail = fail.any(axis=-1)
    # Highest failing index (the scan meets it first), -1 if the scan never fails.
    first_fail = np.where(any_fail, size - 1 - np.argmax(fail[..., ::-1], axis=-1), -1)
    above = np.arange(size) > first_fail[..., None]
    passing = tested & ~fail & above
    any_pass = passing.any(axis=-1)
    selected = np.where(any_pass, np.argmax(passing, axis=-1), -1)
    return selected.astype(np.int64), first_fail.astype(np.int64)


@dataclass(frozen=True, kw_only=True, eq=False)
class RiskCalibration:
    """A calibrated stage 1: the whole curve, the levels and the chosen threshold.

    Attributes
    ----------
    alpha, delta
        Risk tolerance and failure probability the threshold was chosen for.
    min_support
        Smallest ``n(λ)`` a tested grid point had to have.
    grid_kind
        ``"fixed"`` (a grid chosen before seeing the data, as the theory assumes) or
        ``"unique"`` (the distinct calibration confidences).
    curve
        ``n(λ)``, ``k(λ)`` on the grid (1-D).
    upper_bounds
        ``R̂⁺(λ)`` on the grid, shape ``(G,)``.
    index
        Grid index of ``λ̂``, or ``None`` when no threshold passed (everything abstains).
    first_failure_index
        Grid index where the downward scan stopped, or ``None`` if it never failed.
    """

    alpha: float
    delta: float
    min_support: int
    grid_kind: str
    curve: RiskCurve
    upper_bounds: FloatArray
    index: int | None
    first_failure_index: int | None

    @classmethod
    def from_curve(
        cls,
        curve: RiskCurve,
        *,
        alpha: float,
        delta: float,
        min_support: int = DEFAULT_MIN_SUPPORT,
        grid_kind: str = "fixed",
    ) -> RiskCalibration:
        """Bound every grid point and run fixed-sequence testing on ``curve``."""
        alpha = check_level(alpha, "alpha")
        delta = check_level(delta, "delta")
        min_support = _check_min_support(min_support)
        if curve.n_retained.ndim != 1:
            raise CalibrationError("a RiskCalibration holds one calibration set, not a batch")
        ub = curve.upper_bound(delta)
        sel, fail = fixed_sequence_select(
            ub, curve.n_retained, alpha=alpha, min_support=min_support
        )
        for a in (curve.grid, curve.n_retained, curve.n_errors, ub):
            a.flags.writeable = False
        return cls(
            alpha=alpha,
            delta=delta,
            min_support=min_support,
            grid_kind=grid_kind,
            curve=curve,
            upper_bounds=ub,
            index=None if int(sel) < 0 else int(sel),
            first_failure_index=None if int(fail) < 0 else int(fail),
        )

    # -- the chosen operating point ------------------------------------------------
    @property
    def certifies(self) -> bool:
        """Whether any threshold passed; ``False`` means every prediction abstains."""
        return self.index is not None

    @property
    def lambda_hat(self) -> float | None:
        """``λ̂``, or ``None`` when no threshold passed."""
        return None if self.index is None else float(self.curve.grid[self.index])

    @property
    def n_calibration(self) -> int:
        return self.curve.n_total

    @property
    def n_retained(self) -> int:
        """Calibration samples with ``P̂ ≥ λ̂`` (0 when nothing is certified)."""
        return 0 if self.index is None else int(self.curve.n_retained[self.index])

    @property
    def n_errors(self) -> int:
        return 0 if self.index is None else int(self.curve.n_errors[self.index])

    @property
    def n_abstained(self) -> int:
        return self.n_calibration - self.n_retained

    @property
    def empirical_risk(self) -> float | None:
        """``R̂(λ̂)``, or ``None`` when no threshold passed."""
        if self.index is None:
            return None
        return self.n_errors / self.n_retained

    @property
    def risk_upper_bound(self) -> float | None:
        """``R̂⁺(λ̂)`` (≤ α by construction), or ``None`` when no threshold passed."""
        return None if self.index is None else float(self.upper_bounds[self.index])

    @property
    def first_failure_lambda(self) -> float | None:
        if self.first_failure_index is None:
            return None
        return float(self.curve.grid[self.first_failure_index])

    def retains(self, confidences: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """``P̂ ≥ λ̂`` for each confidence (all ``False`` when nothing is certified)."""
        c = np.asarray(confidences, dtype=np.float64)
        if self.index is None:
            return np.zeros(c.shape, dtype=bool)
        return c >= self.curve.grid[self.index]

    def explain(self) -> str:
        """One sentence on the outcome, for logs and reports."""
        if self.index is None:
            if not (self.curve.n_retained >= self.min_support).any():
                why = f"no grid point retains at least min_support={self.min_support} samples"
            else:
                assert self.first_failure_lambda is not None
                j = self.first_failure_index
                assert j is not None
                why = (
                    f"the first tested threshold λ={self.first_failure_lambda:.4g} already "
                    f"has R̂⁺={self.upper_bounds[j]:.4f} > α={self.alpha:g} "
                    f"(n={int(self.curve.n_retained[j])}, k={int(self.curve.n_errors[j])})"
                )
            return f"no threshold certifies: {why}; every prediction abstains"
        stop = (
            "the scan reached the bottom of the grid"
            if self.first_failure_lambda is None
            else f"the scan stopped at λ={self.first_failure_lambda:.4g} "
            f"(R̂⁺={self.upper_bounds[self.first_failure_index]:.4f} > α)"
        )
        return (
            f"λ̂={self.lambda_hat:.4g}: R̂={self.empirical_risk:.4f}, "
            f"R̂⁺={self.risk_upper_bound:.4f} ≤ α={self.alpha:g} on "
            f"{self.n_retained}/{self.n_calibration} retained; {stop}"
        )


def _check_min_support(min_support: object) -> int:
    if isinstance(min_support, bool) or not isinstance(min_support, int | np.integer):
        raise CalibrationError(f"min_support must be a positive integer, got {min_support!r}")
    if int(min_support) < 1:
        raise CalibrationError(f"min_support must be >= 1, got {min_support}")
    return int(min_support)


def calibrate_risk(
    confidences: npt.ArrayLike,
    correct: npt.ArrayLike,
    *,
    alpha: float,
    delta: float,
    grid: GridSpec = None,
    min_support: int = DEFAULT_MIN_SUPPORT,
) -> RiskCalibration:
    """Calibrate stage 1 on confidences and correctness flags.

    Parameters
    ----------
    confidences
        ``P̂ = max softmax`` of each calibration sample, shape ``(n,)``, in [0, 1].
    correct
        Whether each prediction is correct, shape ``(n,)`` (for occlusions: mask
        IoU ≥ 0.5 *and* label correct).
    alpha
        Risk tolerance of certified predictions, in (0, 1).
    delta
        Probability over calibration that the guarantee fails, in (0, 1).
    grid
        Thresholds to scan: ``None`` for :func:`default_grid` (step 0.001), ``"unique"``
        for the distinct confidences, or explicit values.
    min_support
        Grid points retaining fewer samples are skipped, not tested.

    Returns
    -------
    RiskCalibration

    Raises
    ------
    CalibrationError
        Bad inputs, or fewer than ``min_support`` calibration samples (no threshold
        could ever be tested).
    """
    c = check_confidences(confidences)
    ok = check_correct(correct, c.size)
    min_support = _check_min_support(min_support)
    if c.size < min_support:
        raise CalibrationError(
            f"{c.size} calibration samples, but stage 1 tests only thresholds retaining at "
            f"least min_support={min_support}; give at least {min_support} samples or lower "
            "min_support"
        )
    g = make_grid(grid, c)
    kind = "unique" if isinstance(grid, str) else "fixed"
    return RiskCalibration.from_curve(
        risk_curve(c, ok, g), alpha=alpha, delta=delta, min_support=min_support, grid_kind=kind
    )
