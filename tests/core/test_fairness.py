"""Fairness diagnostic (Assumption fairness, eq. min_prob): held-out estimate of p."""

import warnings

import numpy as np
import pytest
from scipy import stats

from nmpc_gap import (
    CertificateError,
    GapCertificate,
    bound_gap,
    bound_gap_batch,
    percentile_minimize,
    percentile_minimize_batch,
)
from nmpc_gap.certify.fairness import (
    FairnessEstimate,
    FairnessWarning,
    check_fairness,
    clopper_pearson_lower,
    estimate_p,
    estimate_p_batch,
)
from nmpc_gap.certify.subsets import subset_costs, variance
from nmpc_gap.experiments.functions import get_benchmark


def test_clopper_pearson_lower_values():
    for k, n in [(1, 10), (30, 300), (299, 300), (300, 300)]:
        assert clopper_pearson_lower(k, n, 0.95) == pytest.approx(
            stats.beta.ppf(0.05, k, n - k + 1), rel=1e-12)
    assert clopper_pearson_lower(0, 300, 0.95) == 0.0
    assert clopper_pearson_lower(300, 300, 0.95) == pytest.approx(0.05 ** (1 / 300))
    np.testing.assert_allclose(clopper_pearson_lower(np.array([0, 5]), 50, 0.9),
                               [0.0, stats.beta.ppf(0.1, 5, 46)])
    with pytest.raises(ValueError, match="n_exceed <= n_samples"):
        clopper_pearson_lower(5, 4, 0.95)


@pytest.mark.parametrize(("p", "n"), [(0.02, 300), (0.3, 50), (0.9, 20)])
def test_clopper_pearson_lower_coverage(p, n, coverage_check):
    k = np.random.default_rng(int(p * 100) + n).binomial(n, p, size=4000)
    hits = int(np.sum(clopper_pearson_lower(k, n, 0.95) <= p))
    assert coverage_check(hits, 4000, 0.95)


def _true_p(f, res, rule, g, n=200_000):
    """p of eq. min_prob for this run, by a large independent sample (best/all: deterministic D)."""
    d = subset_costs(res.costs, 0.1, rule, g)
    values = f(f.space.sample(n, g))
    return float(np.mean(variance(values, d) > res.cost - f.minimum))


def test_estimate_p_lower_bound_coverage(coverage_check):
    """For a fixed run, p_lower <= the true p in >= 95 % of independent held-out estimates."""
    f = get_benchmark("himmelblau")
    res = percentile_minimize(f, f.space, 300, rng=7)
    p_true = _true_p(f, res, "all", np.random.default_rng(8))
    assert 0.05 < p_true < 0.95  # a non-trivial p, so the test can fail
    g = np.random.default_rng(9)
    ests = [estimate_p(f, f.space, res, 0.0, 200, subset_rule="all", rng=g) for _ in range(600)]
    hits = sum(e.p_lower <= p_true for e in ests)
    assert coverage_check(hits, 600, 0.95)
    assert np.mean([e.p_hat for e in ests]) == pytest.approx(p_true, abs=0.01)


def test_no_warning_when_epsilon_is_below_p():
    """Best-10 % subset on Ackley: p is large, no FairnessWarning (warnings are errors here)."""
    f = get_benchmark("ackley")
    res = percentile_minimize(f, f.space, 300, rng=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FairnessWarning)
        cert = bound_gap(f, f.space, res, 300, rng=2, reference_value=f.minimum)
    assert cert.p_hat > 0.5 and cert.p_lower > cert.epsilon and cert.fairness_supported
    assert cert.fairness_samples == 300 and cert.p_confidence == 0.95
    assert cert.reference_value == 0.0


def test_warning_when_epsilon_is_above_p():
    """Random 10 % subset on Ackley: p < epsilon = 0.01 for this run, so bound_gap warns."""
    f = get_benchmark("ackley")
    res = percentile_minimize(f, f.space, 300, rng=1)
    with pytest.warns(FairnessWarning, match="epsilon=0.01 is not below") as rec:
        cert = bound_gap(f, f.space, res, 300, subset_rule="random", rng=2,
                         reference_value=f.minimum)
    assert rec[0].filename == __file__  # points at the caller of bound_gap
    assert cert.fairness_supported is False and cert.p_lower <= 0.01


def test_bound_unchanged_by_the_diagnostic():
    f = get_benchmark("levi13")
    res = percentile_minimize(f, f.space, 300, rng=3)
    plain = bound_gap(f, f.space, res, 300, rng=4)
    diag = bound_gap(f, f.space, res, 300, rng=4, reference_value=0.0, fairness_samples=500)
    assert diag.bound == plain.bound and plain.p_hat is None and plain.fairness_supported is None
    assert diag.fairness_samples == 500


def test_warnings_flag_the_runs_where_theorem2_fails(coverage_check):
    """Over many runs: random subset on 10-D Rastrigin is always warned and fails; the best
    subset on Himmelblau is never warned and holds; the best subset on 10-D Rastrigin (p of a
    few per cent) is supported in most runs."""
    cases = (("rastrigin10", "random", False, 0.0, 0.0),
             ("himmelblau", "best", True, 1.0, 1.0),
             ("rastrigin10", "best", True, 0.6, 1.0))
    for name, rule, holds, lo, hi in cases:
        f = get_benchmark(name)
        batch = percentile_minimize_batch(f, f.space, 300, 300, rng=5)
        fb = estimate_p_batch(f, f.space, batch, 0.0, 300, subset_rule=rule, rng=6)
        gaps = bound_gap_batch(f, f.space, batch, 300, subset_rule=rule, rng=7)
        hits = int(np.sum(gaps.bounds >= batch.cost))
        assert coverage_check(hits, 300, gaps.confidence) is holds, name
        assert lo <= fb.supports(0.01).mean() <= hi, name


def test_batch_matches_single_for_deterministic_subsets():
    f = get_benchmark("beale")
    batch = percentile_minimize_batch(f, f.space, 100, 4, rng=0)
    fb = estimate_p_batch(f, f.space, batch, 0.0, 50, subset_rule="best", rng=1)
    g = np.random.default_rng(1)
    flat = f.space.sample(200, g).reshape(4, 50, 2)
    for i in range(4):
        d = subset_costs(batch.costs[i], 0.1, "best")
        k = int(np.sum(variance(f(flat[i]), d) > batch.cost[i]))
        assert fb.n_exceed[i] == k and fb.p_hat[i] == k / 50


def test_check_fairness_and_round_trip():
    f = get_benchmark("himmelblau")
    res = percentile_minimize(f, f.space, 300, rng=1)
    est = estimate_p(f, f.space, res, 0.0, 300, rng=2)
    assert isinstance(est, FairnessEstimate) and 0 < est.p_lower <= est.p_hat <= 1
    assert est.n_exceed == round(est.p_hat * 300) and est.subset_size == 30
    assert check_fairness(0.01, est)
    with pytest.warns(FairnessWarning):  # a deliberately too optimistic epsilon is caught
        assert not check_fairness(min(1.0, est.p_lower + 0.01), est)
    assert FairnessEstimate.from_json(est.to_json()).to_dict() == est.to_dict()
    cert = bound_gap(f, f.space, res, 300, rng=3, reference_value=0.0)
    back = GapCertificate.from_json(cert.to_json())
    assert back.p_hat == cert.p_hat and back.p_lower == cert.p_lower
    plain = bound_gap(f, f.space, res, 300, rng=3)
    assert GapCertificate.from_json(plain.to_json()).p_hat is None  # no reference, no estimate
    with pytest.raises(CertificateError, match="field 'p_hat' must be float"):
        GapCertificate.from_dict(dict(cert.to_dict(), p_hat="high"))


def test_too_few_held_out_samples_are_caught():
    """With 5 held-out samples nothing supports epsilon = 0.5: the diagnostic warns."""
    f = get_benchmark("himmelblau")
    res = percentile_minimize(f, f.space, 300, rng=1)
    with pytest.warns(FairnessWarning):
        cert = bound_gap(f, f.space, res, 300, epsilon=0.5, rng=2, reference_value=0.0,
                         fairness_samples=5)
    assert cert.p_lower < 0.5


def test_errors():
    f = get_benchmark("himmelblau")
    res = percentile_minimize(f, f.space, 50, rng=0)
    with pytest.raises(ValueError, match="reference_value must be <= the percentile"):
        bound_gap(f, f.space, res, 50, reference_value=res.cost + 1.0)
    with pytest.raises(TypeError, match="reference_value must be a real number"):
        estimate_p(f, f.space, res, "0", 50)
    with pytest.raises(ValueError, match="reference_value must be finite"):
        estimate_p(f, f.space, res, float("nan"), 50)
    with pytest.raises(ValueError, match="need reference_value"):
        bound_gap(f, f.space, res, 50, fairness_samples=10)
    with pytest.raises(ValueError, match="fairness_confidence must be in"):
        bound_gap(f, f.space, res, 50, reference_value=0.0, fairness_confidence=1.0)
    with pytest.raises(ValueError, match="n_samples must be >= 1"):
        estimate_p(f, f.space, res, 0.0, 0)
    with pytest.raises(ValueError, match="subset_rule must be one of"):
        estimate_p(f, f.space, res, 0.0, 10, subset_rule="worst")
    with pytest.raises(TypeError, match="result must be a PercentileResult"):
        estimate_p(f, f.space, res.x, 0.0, 10)
