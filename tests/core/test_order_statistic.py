"""Order-statistic (Wilks) form of Theorems 1/3: the r-th largest of R samples.

The r-th largest of R i.i.d. gaps bounds the (1 - epsilon) quantile with confidence
P[Bin(R, epsilon) >= r]; r = 1 is the paper's 1 - (1 - epsilon)^R.
"""

import math

import numpy as np
import pytest
from scipy import stats

from nmpc_gap import RepeatedGapCertificate, confidence, epsilon_for, samples_needed


@pytest.mark.parametrize("n", [1, 7, 59, 300, 2000])
@pytest.mark.parametrize("eps", [1e-4, 0.01, 0.05, 0.3, 1.0])
def test_confidence_equals_binomial_tail(n, eps):
    for r in sorted({1, min(2, n), min(5, n), n}):
        expected = float(stats.binom.sf(r - 1, n, eps))
        assert confidence(n, eps, rank=r) == pytest.approx(expected, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize(("n", "eps"), [(1, 0.5), (299, 0.01), (459, 0.01), (10**6, 1e-7)])
def test_rank_one_is_the_paper_formula(n, eps):
    assert confidence(n, eps, rank=1) == pytest.approx(1 - (1 - eps) ** n, rel=1e-9)
    assert confidence(n, eps) == confidence(n, eps, rank=1)
    assert epsilon_for(n, 0.95, rank=1) == pytest.approx(1 - 0.05 ** (1 / n), rel=1e-9)


@pytest.mark.parametrize("r", [1, 2, 3, 5, 10])
@pytest.mark.parametrize(("eps", "conf"), [(0.05, 0.95), (0.01, 0.99), (0.1, 0.7)])
def test_samples_needed_is_minimal(r, eps, conf):
    n = samples_needed(eps, conf, rank=r)
    assert stats.binom.sf(r - 1, n, eps) >= conf
    assert n == r or stats.binom.sf(r - 1, n - 1, eps) < conf
    if r == 1:
        assert n == math.ceil(math.log(1 - conf) / math.log(1 - eps) - 1e-12)


@pytest.mark.parametrize("r", [1, 2, 4])
def test_epsilon_for_inverts_confidence(r):
    for n in (20, 100, 1000):
        e = epsilon_for(n, 0.9, rank=r)
        assert confidence(n, e, rank=r) == pytest.approx(0.9, abs=1e-9)


def test_from_gaps_picks_the_rth_largest():
    gaps = np.random.default_rng(0).exponential(size=100)
    srt = np.sort(gaps)[::-1]
    for r in (1, 2, 5, 100):
        cert = RepeatedGapCertificate.from_gaps(gaps, 0.05, rank=r)
        assert cert.bound == srt[r - 1] and cert.rank == r
        assert cert.confidence == pytest.approx(stats.binom.sf(r - 1, 100, 0.05))
        assert RepeatedGapCertificate.from_json(cert.to_json()) == cert
    with pytest.raises(ValueError, match="rank must be <="):
        RepeatedGapCertificate.from_gaps(gaps, 0.05, rank=101)


def _wilks_hits(R, r, eps, trials, rng):
    """Trials whose r-th largest of R Exp(1) gaps is >= the true (1 - eps) quantile."""
    gaps = rng.exponential(size=(trials, R))
    bound = -np.partition(-gaps, r - 1, axis=1)[:, r - 1]
    return int(np.sum(bound >= -math.log(eps)))  # quantile of Exp(1): -ln(eps)


@pytest.mark.parametrize(("R", "r", "eps"), [(100, 3, 0.05), (59, 1, 0.05), (400, 10, 0.04)])
def test_wilks_coverage_is_exact(R, r, eps, coverage_check):
    """For a continuous gap law the confidence P[Bin(R, eps) >= r] is exact, not just a bound."""
    trials = 6000
    hits = _wilks_hits(R, r, eps, trials, np.random.default_rng(R + r))
    nominal = confidence(R, eps, rank=r)
    assert coverage_check(hits, trials, nominal)
    sigma = math.sqrt(nominal * (1 - nominal) / trials)
    assert abs(hits / trials - nominal) < 4 * sigma  # and not needlessly conservative


def test_wilks_samples_needed_coverage(coverage_check):
    R = samples_needed(0.05, 0.95, rank=4)
    hits = _wilks_hits(R, 4, 0.05, 4000, np.random.default_rng(11))
    assert coverage_check(hits, 4000, 0.95)


def test_claiming_rank_one_confidence_for_a_lower_order_statistic_is_caught(coverage_check):
    """Using the 3rd largest gap but the paper's max-formula confidence must fail the check."""
    R, r, eps = 100, 3, 0.05
    hits = _wilks_hits(R, r, eps, 4000, np.random.default_rng(3))
    wrong_claim = confidence(R, eps, rank=1)  # 0.994 instead of 0.882
    assert not coverage_check(hits, 4000, wrong_claim)
    assert coverage_check(hits, 4000, confidence(R, eps, rank=r))


def test_too_few_problems_for_the_rank_is_caught(coverage_check):
    R = samples_needed(0.05, 0.95, rank=5) // 2  # half the samples the rank-5 form needs
    hits = _wilks_hits(R, 5, 0.05, 4000, np.random.default_rng(4))
    assert not coverage_check(hits, 4000, 0.95)
