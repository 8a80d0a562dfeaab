"""Stage 1: the exact binomial bound, the risk curve and fixed-sequence testing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from coglance.errors import CalibrationError
from coglance.uq.risk import (
    RiskCalibration,
    calibrate_risk,
    clopper_pearson_upper,
    default_grid,
    fixed_sequence_select,
    make_grid,
    risk_curve,
)


# -- the bound ---------------------------------------------------------------------
@pytest.mark.parametrize("delta", [0.01, 0.05, 0.1, 0.2, 0.5])
def test_bound_equals_scipy_beta_ppf_across_a_sweep_of_counts(delta: float) -> None:
    n = np.concatenate([np.repeat(np.arange(1, 121), np.arange(1, 121)), [1274, 5000, 10**5]])
    k = np.concatenate([np.concatenate([np.arange(m) for m in range(1, 121)]), [235, 17, 20_000]])
    ours = clopper_pearson_upper(k, n, delta)
    ref = stats.beta.ppf(1 - delta, k + 1, n - k)
    assert np.max(np.abs(ours - ref)) <= 1e-9


def test_bound_is_the_sup_of_r_with_binomial_cdf_at_least_delta() -> None:
    k, n, delta = np.array([0, 3, 40, 235]), np.array([30, 50, 400, 1274]), 0.1
    ub = clopper_pearson_upper(k, n, delta)
    assert np.allclose(stats.binom.cdf(k, n, ub), delta, atol=1e-9)
    assert (stats.binom.cdf(k, n, ub + 1e-6) < delta).all()


def test_bound_reproduces_the_papers_tables() -> None:
    # CIFAR-10 example: 235 errors among 1274 retained, delta = 0.1 -> 0.1991 (the table
    # prints 0.1990, truncated).
    assert clopper_pearson_upper(235, 1274, 0.1) == pytest.approx(0.19914, abs=5e-5)
    # Occlusion allocation table: R̂ = 0.1322, R̂⁺ = 0.1496 is 97 errors among 734.
    assert round(97 / 734, 4) == 0.1322
    assert round(float(clopper_pearson_upper(97, 734, 0.1)), 4) == 0.1496


def test_bound_refuses_floating_error_counts() -> None:
    # (235/1274)*1274 is 234.99999999999997, and binom.cdf floors it to 234: a bound
    # computed from R̂·n would be for the wrong count.
    k_float = (235 / 1274) * 1274
    assert k_float != 235
    assert stats.binom.cdf(k_float, 1274, 0.2) == stats.binom.cdf(234, 1274, 0.2)
    with pytest.raises(CalibrationError, match="integer counts"):
        clopper_pearson_upper(k_float, 1274, 0.1)


def test_bound_edge_cases() -> None:
    assert clopper_pearson_upper(0, 0, 0.1) == 1.0  # nothing retained bounds nothing
    assert clopper_pearson_upper(7, 7, 0.1) == 1.0  # every retained sample wrong
    assert clopper_pearson_upper(0, 25, 0.1) == pytest.approx(1 - 0.1 ** (1 / 25))
    with pytest.raises(CalibrationError):
        clopper_pearson_upper(5, 4, 0.1)
    with pytest.raises(CalibrationError, match="delta"):
        clopper_pearson_upper(1, 4, 1.0)


def test_bound_deduplicates_large_inputs_without_changing_them() -> None:
    rng = np.random.default_rng(3)
    n = rng.integers(1, 300, size=20_000)
    k = (rng.random(20_000) * n).astype(np.int64)
    assert np.array_equal(
        clopper_pearson_upper(k, n, 0.1), clopper_pearson_upper(k[:, None], n[:, None], 0.1)[:, 0]
    )
    assert (
        np.max(np.abs(clopper_pearson_upper(k, n, 0.1) - stats.beta.ppf(0.9, k + 1, n - k))) < 1e-9
    )


# -- the curve ---------------------------------------------------------------------
def _brute_curve(c, ok, grid):
    n = np.array([(c >= g).sum() for g in grid])
    k = np.array([((c >= g) & ~ok).sum() for g in grid])
    return n, k


def test_curve_counts_match_brute_force_with_ties_on_grid_points() -> None:
    rng = np.random.default_rng(0)
    c = np.round(rng.uniform(0.1, 1.0, 3000), 2)  # every confidence sits on a grid point
    ok = rng.random(3000) < c
    grid = default_grid(0.01)
    curve = risk_curve(c, ok, grid)
    n, k = _brute_curve(c, ok, grid)
    assert np.array_equal(curve.n_retained, n)
    assert np.array_equal(curve.n_errors, k)
    assert curve.n_retained.dtype == np.int64 and curve.n_errors.dtype == np.int64


def test_curve_batch_equals_one_set_at_a_time() -> None:
    rng = np.random.default_rng(1)
    c = rng.uniform(0, 1, (7, 500))
    ok = rng.random((7, 500)) < c
    grid = default_grid(0.001)
    batch = risk_curve(c, ok, grid)
    for d in range(7):
        one = risk_curve(c[d], ok[d], grid)
        assert np.array_equal(batch.n_retained[d], one.n_retained)
        assert np.array_equal(batch.n_errors[d], one.n_errors)


def test_sample_at_exactly_the_threshold_is_retained() -> None:
    curve = risk_curve(
        np.array([0.5, 0.5, 0.7]), np.array([True, False, True]), [0.0, 0.5, 0.7, 1.0]
    )
    assert curve.n_retained.tolist() == [3, 3, 1, 0]
    assert curve.n_errors.tolist() == [1, 1, 0, 0]
    assert curve.empirical_risk().tolist() == [1 / 3, 1 / 3, 0.0, 0.0]  # n(λ)=0 reads as 0


def test_grid_specs() -> None:
    g = default_grid()
    assert g.size == 1001 and g[0] == 0.0 and g[-1] == 1.0 and g[300] == 0.3
    assert make_grid("unique", np.array([0.3, 0.1, 0.3])).tolist() == [0.1, 0.3]
    assert make_grid([0.5, 0.2, 0.5]).tolist() == [0.2, 0.5]
    with pytest.raises(CalibrationError):
        default_grid(0.3)
    with pytest.raises(CalibrationError):
        make_grid("everything")


# -- fixed-sequence testing ----------------------------------------------------------
def test_scan_stops_at_the_first_failure_from_the_top_even_if_lower_points_pass() -> None:
    ub = np.array([0.05, 0.30, 0.10, 0.12, 0.02])  # λ increasing
    n = np.full(5, 100)
    sel, fail = fixed_sequence_select(ub, n, alpha=0.15, min_support=25)
    assert (int(sel), int(fail)) == (2, 1)  # 0.05 at λ_0 is never reached


def test_sparse_top_of_the_grid_is_skipped_not_failed() -> None:
    ub = np.array([0.30, 0.12, 0.90, 1.0])
    n = np.array([500, 200, 3, 0])
    sel, fail = fixed_sequence_select(ub, n, alpha=0.15, min_support=25)
    assert (int(sel), int(fail)) == (1, 0)
    # Without the minimum support the first point tested (n=0) fails at once.
    assert int(fixed_sequence_select(ub, n, alpha=0.15, min_support=1)[0]) == -1


def test_scan_batch_shape() -> None:
    ub = np.array([[0.1, 0.1], [0.3, 0.1], [0.3, 0.3]])
    sel, fail = fixed_sequence_select(ub, np.full((3, 2), 50), alpha=0.2, min_support=25)
    assert sel.tolist() == [0, 1, -1] and fail.tolist() == [-1, 0, 1]


def _reference_scan(c, ok, grid, alpha, delta, min_support):
    """A plain loop over thresholds, highest first."""
    best = None
    for lam in sorted(grid, reverse=True):
        keep = c >= lam
        n = int(keep.sum())
        if n < min_support:
            continue
        k = int((keep & ~ok).sum())
        ub = 1.0 if k == n else stats.beta.ppf(1 - delta, k + 1, n - k)
        if ub > alpha:
            break
        best = lam
    return best


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    n=st.integers(25, 400),
    alpha=st.sampled_from([0.05, 0.1, 0.2, 0.3]),
    delta=st.sampled_from([0.05, 0.1, 0.2]),
    min_support=st.sampled_from([1, 10, 25]),
    step=st.sampled_from([0.05, 0.01]),
)
def test_calibration_agrees_with_a_plain_loop(seed, n, alpha, delta, min_support, step) -> None:
    rng = np.random.default_rng(seed)
    c = np.round(rng.uniform(0.2, 1.0, n), 3)
    ok = rng.random(n) < c**0.5
    grid = default_grid(step)
    cal = calibrate_risk(c, ok, alpha=alpha, delta=delta, grid=grid, min_support=min_support)
    expected = _reference_scan(c, ok, grid, alpha, delta, min_support)
    assert cal.lambda_hat == expected
    if expected is not None:
        keep = c >= expected
        assert cal.n_retained == keep.sum() and cal.n_errors == (keep & ~ok).sum()
        assert cal.risk_upper_bound <= alpha


# -- calibrate_risk ------------------------------------------------------------------
def test_calibration_reports_its_operating_point() -> None:
    rng = np.random.default_rng(5)
    c = rng.uniform(0.3, 1.0, 4000)
    ok = rng.random(4000) < c
    cal = calibrate_risk(c, ok, alpha=0.2, delta=0.1)
    assert cal.certifies and cal.lambda_hat is not None
    keep = c >= cal.lambda_hat
    assert cal.n_retained == keep.sum() and cal.n_abstained == (~keep).sum()
    assert cal.empirical_risk == (keep & ~ok).sum() / keep.sum()
    assert cal.risk_upper_bound == pytest.approx(
        stats.beta.ppf(0.9, cal.n_errors + 1, cal.n_retained - cal.n_errors), abs=1e-12
    )
    assert cal.risk_upper_bound <= 0.2 < cal.upper_bounds[cal.first_failure_index]
    assert np.array_equal(cal.retains(c), keep)
    assert "λ̂=" in cal.explain()


def test_no_passing_threshold_means_everything_abstains_and_says_so() -> None:
    c = np.linspace(0.4, 1.0, 200)
    cal = calibrate_risk(c, np.zeros(200, bool), alpha=0.1, delta=0.1)
    assert not cal.certifies
    assert cal.lambda_hat is None and cal.empirical_risk is None and cal.risk_upper_bound is None
    assert cal.n_retained == 0 and cal.n_abstained == 200
    assert not cal.retains(c).any()
    assert "every prediction abstains" in cal.explain()


def test_all_correct_certifies_down_to_the_bottom_of_the_grid() -> None:
    c = np.linspace(0.4, 1.0, 200)
    cal = calibrate_risk(c, np.ones(200, bool), alpha=0.1, delta=0.1)
    assert cal.lambda_hat == 0.0 and cal.first_failure_index is None
    assert cal.n_retained == 200 and "bottom of the grid" in cal.explain()


def test_unique_grid_is_recorded() -> None:
    rng = np.random.default_rng(2)
    c = rng.uniform(0.3, 1.0, 300)
    cal = calibrate_risk(c, rng.random(300) < c, alpha=0.3, delta=0.1, grid="unique")
    assert cal.grid_kind == "unique" and cal.curve.grid.size == np.unique(c).size
    assert cal.lambda_hat is None or cal.lambda_hat in set(c.tolist())


def test_from_curve_rebuilds_the_same_calibration() -> None:
    rng = np.random.default_rng(4)
    c = rng.uniform(0.3, 1.0, 2000)
    cal = calibrate_risk(c, rng.random(2000) < c, alpha=0.2, delta=0.1)
    again = RiskCalibration.from_curve(cal.curve, alpha=0.2, delta=0.1)
    assert again.lambda_hat == cal.lambda_hat and again.risk_upper_bound == cal.risk_upper_bound


@pytest.mark.parametrize(
    ("conf", "correct", "kwargs", "match"),
    [
        ([0.5] * 10, [True] * 10, {}, "min_support=25"),
        ([0.5, np.nan] * 20, [True] * 40, {}, "row 1"),
        ([0.5, 1.2] * 20, [True] * 40, {}, "row 1"),
        ([0.5] * 40, [True] * 39, {}, r"shape \(40,\)"),
        ([0.5] * 40, [2] * 40, {}, "0/1"),
        ([0.5] * 40, [True] * 40, {"alpha": 0.0}, "alpha"),
        ([0.5] * 40, [True] * 40, {"min_support": 0}, "min_support"),
    ],
)
def test_bad_inputs_are_refused_with_the_reason(conf, correct, kwargs, match) -> None:
    args = {"alpha": 0.2, "delta": 0.1, **kwargs}
    with pytest.raises(CalibrationError, match=match):
        calibrate_risk(np.array(conf), np.array(correct), **args)
