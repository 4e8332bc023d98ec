"""Theorem 2 (eqs. variance, prob_bound_gap) by Monte Carlo on benchmark functions."""

import numpy as np
import pytest

from nmpc_gap import (
    GapCertificate,
    bound_gap,
    bound_gap_batch,
    percentile_minimize,
    percentile_minimize_batch,
)
from nmpc_gap.functions import get_benchmark
from nmpc_gap.gap import _variance_rows, subset_costs, variance


def test_variance_matches_brute_force():
    g = np.random.default_rng(0)
    d = np.sort(g.normal(size=17))
    v = g.normal(scale=2, size=500)
    brute = np.abs(v[:, None] - d[None, :]).min(axis=1)
    np.testing.assert_allclose(variance(v, d), brute, rtol=0, atol=0)
    D = np.sort(g.normal(size=(40, 9)), axis=1) * g.uniform(0.1, 100, size=(40, 1))
    V = g.normal(scale=50, size=(40, 300))
    brute = np.abs(V[:, :, None] - D[:, None, :]).min(axis=2)
    np.testing.assert_allclose(_variance_rows(V, D), brute, rtol=0, atol=1e-9)


@pytest.mark.parametrize("rule", ["best", "random", "all"])
def test_batch_bounds_equal_max_variance(rule):
    f = get_benchmark("levi13")
    batch = percentile_minimize_batch(f, f.space, 100, 300, rng=1)
    gaps = bound_gap_batch(f, f.space, batch, 100, subset_rule=rule, rng=2)
    np.testing.assert_array_equal(gaps.bounds, gaps.variances.max(axis=1))
    brute = np.abs(gaps.values[:, :, None] - gaps.subsets[:, None, :]).min(axis=2)
    np.testing.assert_allclose(gaps.variances, brute, rtol=0, atol=1e-12)


def test_subset_rules():
    costs = np.arange(100.0)[::-1]
    np.testing.assert_array_equal(subset_costs(costs, 0.1, "best"), np.arange(10.0))
    assert subset_costs(costs, 0.1, "random", 0).shape == (10,)
    assert subset_costs(costs, 0.1, "all").shape == (100,)
    assert subset_costs(costs, 0.001, "best").shape == (1,)  # at least one element
    with pytest.raises(ValueError, match="subset must be in"):
        subset_costs(costs, 1.5)
    with pytest.raises(ValueError, match="subset_rule must be one of"):
        subset_costs(costs, 0.1, "worst")


def test_certificate_fields_and_round_trip():
    f = get_benchmark("himmelblau")
    res = percentile_minimize(f, f.space, 300, rng=1)
    cert = bound_gap(f, f.space, res, 300, rng=2)
    assert cert.subset_size == 30 and cert.subset_rule == "best"
    assert cert.confidence == pytest.approx(1 - 0.99**300)
    assert cert.bound == cert.variances.max() and cert.samples.shape == (300, 2)
    assert cert.optimum_lower_bound == pytest.approx(res.cost - cert.bound)
    back = GapCertificate.from_json(cert.to_json())
    assert back.bound == cert.bound and back.subset_rule == "best" and back.samples is None


@pytest.mark.parametrize("name", ["rastrigin2", "ackley", "himmelblau", "levi13"])
def test_theorem2_coverage_best_subset(name, coverage_check):
    f = get_benchmark(name)
    g = np.random.default_rng(abs(hash(name)) % 2**32)
    batch = percentile_minimize_batch(f, f.space, 300, 2000, rng=g)
    gaps = bound_gap_batch(f, f.space, batch, 300, subset=0.1, subset_rule="best", rng=g)
    hits = int(np.sum(gaps.bounds >= batch.cost - f.minimum))
    assert coverage_check(hits, 2000, gaps.confidence)


def test_fairness_violation_is_detected(coverage_check):
    """A random 10 % subset on 10-D Rastrigin has p < epsilon: the coverage check must fail."""
    f = get_benchmark("rastrigin10")
    batch = percentile_minimize_batch(f, f.space, 300, 1000, rng=5)
    gaps = bound_gap_batch(f, f.space, batch, 300, subset_rule="random", rng=6)
    hits = int(np.sum(gaps.bounds >= batch.cost - f.minimum))
    assert not coverage_check(hits, 1000, gaps.confidence)


def test_bound_gap_errors():
    f = get_benchmark("beale")
    res = percentile_minimize(f, f.space, 50, rng=0)
    with pytest.raises(ValueError, match="subset must be in"):
        bound_gap(f, f.space, res, 50, subset=0.0)
    with pytest.raises(ValueError, match="epsilon must be in"):
        bound_gap(f, f.space, res, 50, epsilon=2.0)
    with pytest.raises(TypeError, match="result must be a PercentileResult"):
        bound_gap(f, f.space, res.x, 50)
    with pytest.raises(ValueError, match="n_samples must be >= 1, got 0"):
        bound_gap(f, f.space, res, 0)
