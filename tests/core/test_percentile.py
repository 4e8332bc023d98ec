"""Theorem 1 (eq. percent_opt): the reported decision's true percentile, by Monte Carlo."""

import numpy as np
import pytest

from nmpc_gap import (
    Box,
    Finite,
    confidence,
    percentile_minimize,
    percentile_minimize_batch,
    samples_needed,
)


def _disc_cdf(t):
    # f(x) = ||x||^2 on [-1, 1]^2: P[f < t] = pi t / 4 for t <= 1
    return np.pi * np.asarray(t) / 4


def sq_norm(X):
    return np.sum(X * X, axis=1)


def test_result_fields():
    res = percentile_minimize(sq_norm, Box([-1, -1], [1, 1]), 100, rng=0)
    assert res.samples.shape == (100, 2) and res.costs.shape == (100,)
    assert res.cost == res.costs.min() == sq_norm(res.x[None])[0]
    np.testing.assert_array_equal(res.samples[res.index], res.x)
    assert res.confidence(0.01) == pytest.approx(1 - 0.99**100)
    assert res.epsilon(0.99) == pytest.approx(1 - 0.01 ** (1 / 100))


@pytest.mark.parametrize(("epsilon", "n"), [(0.05, 50), (0.01, 459)])
def test_theorem1_coverage(epsilon, n, coverage_check):
    space = Box([-1, -1], [1, 1])
    batch = percentile_minimize_batch(sq_norm, space, n, 3000, rng=np.random.default_rng(11))
    true_fraction_better = _disc_cdf(batch.cost)  # V(F(s*)) exactly, from the known CDF
    hits = int(np.sum(true_fraction_better <= epsilon))
    assert coverage_check(hits, 3000, confidence(n, epsilon))
    # the statement is tight for a continuous cost: coverage is not far above nominal either
    assert hits / 3000 < confidence(n, epsilon) + 0.03


def test_too_small_sample_size_is_caught(coverage_check):
    """The coverage check can fail: half the needed samples misses a 0.99 claim."""
    eps, claimed = 0.05, 0.99
    n = samples_needed(eps, claimed) // 2
    batch = percentile_minimize_batch(sq_norm, Box([-1, -1], [1, 1]), n, 3000, rng=12)
    hits = int(np.sum(_disc_cdf(batch.cost) <= eps))
    assert not coverage_check(hits, 3000, claimed)


def test_batch_rows_are_independent_minimisers():
    b = percentile_minimize_batch(sq_norm, Box([-1, -1], [1, 1]), 20, 50, rng=3)
    assert b.samples.shape == (50, 20, 2)
    np.testing.assert_array_equal(b.cost, b.costs.min(axis=1))
    r = b[7]
    assert r.cost == b.cost[7] and r.n_samples == 20
    assert len(b) == 50


def test_discrete_space_and_tie_break():
    space = Finite([[0.0], [1.0], [2.0], [3.0]])
    cost = lambda X: np.where(X[:, 0] >= 2, 0.0, 1.0)  # noqa: E731 - plateau at 2 and 3
    res = percentile_minimize(cost, space, 200, rng=0, tie_break=lambda X: -X[:, 0])
    assert res.x[0] == 3.0  # among the tied optimal samples, the highest score wins


def test_cost_shape_and_nan_errors():
    space = Box([0], [1])
    with pytest.raises(ValueError, match=r"shape \(10,\)"):
        percentile_minimize(lambda X: X, space, 10, rng=0)
    with pytest.raises(ValueError, match="3 non-finite value"):
        percentile_minimize(
            lambda X: np.where(np.arange(10) < 3, np.nan, X[:, 0]), space, 10, rng=0
        )
    res = percentile_minimize(
        lambda X: np.where(np.arange(10) < 3, np.nan, X[:, 0]), space, 10, rng=0, nan_policy="worst"
    )
    assert np.isfinite(res.costs).all() and res.index >= 3
    with pytest.raises(ValueError, match="nan_policy must be one of"):
        percentile_minimize(lambda X: X[:, 0], space, 10, rng=0, nan_policy="ignore")
    with pytest.raises(TypeError, match="n_samples must be an integer, got 10.0"):
        percentile_minimize(lambda X: X[:, 0], space, 10.0, rng=0)


def _minus_inf_below(X):
    """The issue's cost: x on [0, 1], but -inf (the best possible value) on x < 0.2."""
    x = np.asarray(X, dtype=float)[:, 0]
    return np.where(x < 0.2, -np.inf, x)


def test_worst_policy_refuses_minus_inf():
    """-inf used to become the worst cost: the 99th percentile was claimed while 20 % of the
    space was better."""
    space = Box([0], [1])
    with pytest.raises(ValueError, match=r"cost returned -inf \(the best possible value\) for "
                       r"\d+ of 459 samples; it cannot be ranked"):
        percentile_minimize(_minus_inf_below, space, 459, rng=0, nan_policy="worst")
    with pytest.raises(ValueError, match="-inf, which no nan_policy can rank"):
        percentile_minimize(_minus_inf_below, space, 459, rng=0)
    with pytest.raises(ValueError, match="cannot be ranked"):
        percentile_minimize_batch(_minus_inf_below, space, 50, 4, rng=0, nan_policy="worst")


def test_worst_policy_still_maps_nan_and_plus_inf_to_the_worst():
    space = Box([0], [1])

    def holes(X):
        x = X[:, 0]
        return np.where(x > 0.7, np.inf, np.where(x > 0.5, np.nan, x))

    res = percentile_minimize(holes, space, 200, rng=1, nan_policy="worst")
    finite = res.samples[:, 0] <= 0.5
    assert np.all(res.costs[~finite] == res.samples[finite, 0].max())
    assert res.x[0] == res.samples[:, 0].min()


@pytest.mark.parametrize("where", ["cost", "tie_break"])
def test_complex_costs_are_refused(where):
    """numpy only warned (ComplexWarning) and ranked by the real part."""
    space = Finite([[0.0], [1.0], [2.0]])
    real = lambda X: np.zeros(len(X))  # noqa: E731
    cplx = lambda X: X[:, 0] + 1j  # noqa: E731
    cost, tie = (cplx, None) if where == "cost" else (real, cplx)
    with pytest.raises(TypeError, match=f"{where} returned complex values"):
        percentile_minimize(cost, space, 20, rng=0, tie_break=tie)


def test_complex_costs_are_refused_in_the_batch():
    with pytest.raises(TypeError, match="cost returned complex values"):
        percentile_minimize_batch(lambda X: X[:, 0] * (1 + 0j), Box([0], [1]), 5, 3, rng=0)
    with pytest.raises(TypeError, match="cost returned values that are not real numbers"):
        percentile_minimize(lambda X: np.array(["a"] * len(X)), Box([0], [1]), 5, rng=0)
