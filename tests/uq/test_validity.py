"""Seeded statistical checks of the guarantees, against models with known answers.

Every check runs many independent calibration draws at once (vectorised over draws)
and compares with a tolerance stated next to it. Each also shows that it *can* fail:
a procedure that is known to be invalid (no upper bound; a conformal rank one off)
is rejected by the same check.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special, stats

from coglance.uq.conformal import conformal_quantile, conformal_rank
from coglance.uq.risk import clopper_pearson_upper, default_grid, fixed_sequence_select, risk_curve
from coglance.uq.synthetic import cifar_like
from coglance.uq.two_stage import calibrate

pytestmark = pytest.mark.slow


class KnownRiskModel:
    """Confidence ``c = lo + (1 - lo)·X`` with ``X ~ Beta(a, b)``; correct w.p. ``c**power``.

    ``power = 1`` is a calibrated model, ``power = 2`` an over-confident one. The true
    selective risk ``R(λ) = E[1 - c**power | c ≥ λ]`` has a closed form through the
    incomplete beta function (moments of a truncated beta).
    """

    def __init__(self, *, a: float = 3.0, b: float = 1.5, lo: float = 0.1, power: int = 1):
        self.a, self.b, self.lo, self.power = a, b, lo, power

    def sample(self, rng: np.random.Generator, shape: tuple[int, ...]):
        c = self.lo + (1 - self.lo) * rng.beta(self.a, self.b, size=shape)
        return c, rng.random(shape) < c**self.power

    def _tail_moment(self, j: int, t: np.ndarray) -> np.ndarray:
        """E[X**j | X ≥ t] for X ~ Beta(a, b)."""
        a, b = self.a, self.b
        raw = np.prod([(a + i) / (a + b + i) for i in range(j)]) if j else 1.0
        return raw * special.betaincc(a + j, b, t) / special.betaincc(a, b, t)

    def selective_risk(self, lam: np.ndarray) -> np.ndarray:
        t = np.clip((np.asarray(lam) - self.lo) / (1 - self.lo), 0.0, 1 - 1e-12)
        lo, s = self.lo, 1 - self.lo
        if self.power == 1:
            ec = lo + s * self._tail_moment(1, t)
        else:
            ec = lo**2 + 2 * lo * s * self._tail_moment(1, t) + s**2 * self._tail_moment(2, t)
        return 1.0 - ec


def _violation_rate(model, *, alpha, delta, n, draws, seed, use_bound=True):
    rng = np.random.default_rng(seed)
    c, ok = model.sample(rng, (draws, n))
    grid = default_grid()
    curve = risk_curve(c, ok, grid)
    if use_bound:
        score = clopper_pearson_upper(curve.n_errors, curve.n_retained, delta)
    else:  # the naive rule: trust the empirical risk itself
        score = curve.empirical_risk()
    sel, _ = fixed_sequence_select(score, curve.n_retained, alpha=alpha, min_support=25)
    true_risk = np.where(sel >= 0, model.selective_risk(grid[np.maximum(sel, 0)]), 0.0)
    return float(np.mean(true_risk > alpha)), float(np.mean(sel >= 0))


@pytest.mark.parametrize("power", [1, 2])
@pytest.mark.parametrize(("alpha", "n"), [(0.15, 1000), (0.25, 300)])
def test_selective_risk_exceeds_alpha_in_at_most_delta_of_draws(power, alpha, n) -> None:
    """P(R(λ̂) > α) ≤ δ over 2000 calibration draws.

    ``R(λ̂)`` is the exact test-time selective risk at the chosen threshold (the error
    rate on unlimited fresh data). Tolerance: 3 binomial standard errors of a rate δ
    over 2000 draws (≈ 0.020).
    """
    delta, draws = 0.1, 2000
    model = KnownRiskModel(power=power)
    assert model.selective_risk(np.array([0.0]))[0] > alpha  # abstention is needed
    rate, certified = _violation_rate(model, alpha=alpha, delta=delta, n=n, draws=draws, seed=7)
    tol = 3 * np.sqrt(delta * (1 - delta) / draws)
    assert rate <= delta + tol, f"guarantee violated in {rate:.3f} of draws"
    # Not vacuous: most draws certify. (Some certify nothing: the scan starts at the
    # sparse top of the grid, where 2 errors among ~25 samples already fail.)
    assert certified > 0.7
    naive, _ = _violation_rate(
        model, alpha=alpha, delta=delta, n=n, draws=draws, seed=7, use_bound=False
    )
    assert naive > delta + tol  # the same check catches a rule without the bound


def test_true_risk_model_matches_monte_carlo() -> None:
    """The closed form used above agrees with simulation (±4 standard errors)."""
    model = KnownRiskModel(power=2)
    c, ok = model.sample(np.random.default_rng(0), (400_000,))
    for lam in (0.0, 0.5, 0.8):
        keep = c >= lam
        mc = 1 - ok[keep].mean()
        se = np.sqrt(mc * (1 - mc) / keep.sum())
        assert abs(model.selective_risk(np.array([lam]))[0] - mc) < 4 * se


@pytest.mark.parametrize(("n", "eps"), [(100, 0.1), (500, 0.2), (1000, 0.1)])
def test_conformal_marginal_coverage_and_its_distribution(n, eps) -> None:
    """Coverage ≥ 1 − ε, ≤ 1 − ε + 1/(n+1), and Beta(n+1−l, l) given the calibration.

    Scores are ``Beta(2, 5)`` (continuous, CDF ``F`` known), so the coverage of one
    calibration set on unlimited fresh data is exactly ``F(q̂)``; over 4000 draws its
    law is Beta(n + 1 − l, l) with l = ⌊(n + 1)ε⌋. Tolerances: 4 standard errors of the
    mean; KS p-value > 0.001 for the right law.
    """
    draws = 4000
    rng = np.random.default_rng(n)
    s = rng.beta(2.0, 5.0, size=(draws, n))
    q = conformal_quantile(s, eps)
    coverage = stats.beta.cdf(q, 2.0, 5.0)
    l_ = int(np.floor((n + 1) * eps))
    assert conformal_rank(n, eps) == n + 1 - l_
    law = stats.beta(n + 1 - l_, l_)
    tol = 4 * law.std() / np.sqrt(draws)
    assert coverage.mean() >= 1 - eps - tol
    assert coverage.mean() <= 1 - eps + 1 / (n + 1) + tol
    assert stats.kstest(coverage, law.cdf).pvalue > 1e-3
    # Exact bands: the 5 % and 95 % quantiles of the law hold 5 % of draws each side.
    band = 3 * np.sqrt(0.05 * 0.95 / draws)
    assert abs(np.mean(coverage < law.ppf(0.05)) - 0.05) < band
    assert abs(np.mean(coverage > law.ppf(0.95)) - 0.05) < band
    # Fresh samples (200 per draw) agree with F(q̂) on average.
    fresh = rng.beta(2.0, 5.0, size=(draws, 200))
    empirical = (fresh <= q[:, None]).mean()
    assert abs(empirical - coverage.mean()) < 4 * np.sqrt(0.25 / (draws * 200)) + tol
    # One rank off (numpy's method="higher", or a floor instead of a ceiling) is caught.
    if n <= 500:
        for wrong in (stats.beta(n - l_ + 2, l_ - 1), stats.beta(n - l_, l_ + 1)):
            assert stats.kstest(coverage, wrong.cdf).pvalue < 1e-3


def test_two_stage_end_to_end_on_synthetic_cifar_like_data() -> None:
    """200 calibration draws (n = 2000) of the synthetic 10-class model, α = ε = 0.2.

    Judged on one fresh set of 60 000 samples: the certified error exceeds α in at
    most δ of draws (+3 binomial standard errors), and the mean coverage of the
    abstentions' sets is at least 1 − ε (−4 standard errors across draws). Stage 2's
    coverage is only approximately guaranteed here (λ̂ comes from the same samples).
    """
    alpha = eps = 0.2
    delta, draws = 0.1, 200
    fresh_p, fresh_y = cifar_like(60_000, seed=10**6)
    errors, coverages = [], []
    for d in range(draws):
        p, y = cifar_like(2000, seed=d)
        m = calibrate(p, y, alpha=alpha, delta=delta, epsilon=eps)
        b = m.certify_batch(fresh_p)
        errors.append(np.mean(b.top[b.certified] != fresh_y[b.certified]))
        abst = ~b.certified
        coverages.append(np.mean(b.sets[abst, fresh_y[abst]]))
    errors_a, cov = np.array(errors), np.array(coverages)
    assert np.mean(errors_a > alpha) <= delta + 3 * np.sqrt(delta * (1 - delta) / draws)
    assert cov.mean() >= 1 - eps - 4 * cov.std() / np.sqrt(draws)
