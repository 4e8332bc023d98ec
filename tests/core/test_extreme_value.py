"""Asymptotic extreme-value interval for J* (de Haan 1981): where it holds, where it fails."""

import math

import numpy as np
import pytest

from nmpc_gap import Box, CertificateError, percentile_minimize, percentile_minimize_batch
from nmpc_gap.certify.extreme_value import (
    ExtremeValueGapCertificate,
    MinimumInterval,
    evt_bound_gap,
    evt_bound_gap_batch,
    evt_confidence,
    evt_factor,
    minimum_interval,
    minimum_lower_bounds,
    tail_index,
)
from nmpc_gap.experiments.functions import get_benchmark


def test_factor_formula_and_inverse():
    for k, a, c in [(2, 1.0, 0.95), (10, 1.0, 0.95), (10, 5.0, 0.99), (30, 2.0, 0.8)]:
        r = (1 - (1 - c) ** (1 / (k - 1))) ** (1 / a)
        assert evt_factor(k, a, c) == pytest.approx(r / (1 - r), rel=1e-12)
        assert evt_confidence(k, a, evt_factor(k, a, c)) == pytest.approx(c, rel=1e-12)
    assert evt_factor(10, 2.0, 0.95) > evt_factor(10, 1.0, 0.95)  # larger alpha: wider
    assert tail_index(10) == 5.0 and tail_index(10, "conservative") == 10.0


def _hits(lower, j_star):
    return int(np.sum(lower <= j_star))


@pytest.mark.parametrize(("alpha", "k"), [(1.0, 3), (1.0, 10), (5.0, 10), (2.0, 30)])
def test_exact_under_a_pure_power_tail(alpha, k, coverage_check):
    """F(J* + t) = t^alpha: the (k-1)-exponent formula is exact, not only asymptotic."""
    g = np.random.default_rng(int(alpha * 10 + k))
    trials = 4000
    costs = 2.5 + g.random((trials, 500)) ** (1 / alpha)
    hits = _hits(minimum_lower_bounds(costs, alpha=alpha, k=k, confidence=0.95), 2.5)
    assert coverage_check(hits, trials, 0.95)
    assert abs(hits / trials - 0.95) < 4 * math.sqrt(0.95 * 0.05 / trials)


def _quadratic(X):
    """Smooth non-isotropic minimum at x0 = (0.3, -0.2, ...): J* = 1, F(1 + t) ~ c t^(dim/2)."""
    X = np.asarray(X, dtype=float)
    Z = X - np.linspace(0.3, -0.2, X.shape[1])
    w = np.linspace(1.0, 4.0, X.shape[1])
    return 1.0 + np.sum(w * Z * Z, axis=1) + 0.5 * Z[:, 0] ** 3


@pytest.mark.parametrize("dim", [2, 4])
def test_valid_on_a_smooth_minimum(dim, coverage_check):
    """alpha = dim/2 (smooth rule) with enough samples: coverage at nominal (here N = 1000)."""
    space = Box([-1] * dim, [1] * dim)
    batch = percentile_minimize_batch(_quadratic, space, 500, 3000, rng=dim)
    bounds = evt_bound_gap_batch(_quadratic, space, batch, 500, alpha="smooth", k=10,
                                 confidence=0.95, rng=dim + 1)
    hits = int(np.sum(bounds >= batch.cost - 1.0))
    assert coverage_check(hits, 3000, 0.95)
    assert np.median(bounds / (batch.cost - 1.0)) < 4.0  # and informative


def _cone(X):
    return np.sqrt(np.sum(np.asarray(X, dtype=float) ** 2, axis=1))


def test_wrong_tail_index_is_caught(coverage_check):
    """A cone (Ackley-like) minimum in 2-D has alpha = dim = 2: the smooth rule dim/2 fails,
    the conservative rule holds."""
    space = Box([-1, -1], [1, 1])
    batch = percentile_minimize_batch(_cone, space, 300, 3000, rng=0)
    fresh = _cone(space.sample(300 * 3000, np.random.default_rng(1))).reshape(3000, 300)
    gaps = batch.cost
    smooth = evt_bound_gap_batch(_cone, space, batch, 300, alpha="smooth", fresh_costs=fresh)
    safe = evt_bound_gap_batch(_cone, space, batch, 300, alpha="conservative", fresh_costs=fresh)
    assert not coverage_check(int(np.sum(smooth >= gaps)), 3000, 0.95)
    assert coverage_check(int(np.sum(safe >= gaps)), 3000, 0.95)


def test_fails_before_the_asymptotic_regime_on_rastrigin(coverage_check):
    """2-D Rastrigin with 600 samples: the smallest costs come from several basins, so the
    smooth-rule interval under-covers badly (documented as asymptotic)."""
    f = get_benchmark("rastrigin2")
    batch = percentile_minimize_batch(f, f.space, 300, 2000, rng=3)
    bounds = evt_bound_gap_batch(f, f.space, batch, 300, alpha="smooth", rng=4)
    hits = int(np.sum(bounds >= batch.cost - f.minimum))
    assert not coverage_check(hits, 2000, 0.95)
    assert hits / 2000 < 0.8


def test_batch_equals_single_and_pooling():
    f = get_benchmark("himmelblau")
    batch = percentile_minimize_batch(f, f.space, 200, 3, rng=0)
    g = np.random.default_rng(1)
    fresh = f(f.space.sample(300, g)).reshape(3, 100)
    b = evt_bound_gap_batch(f, f.space, batch, 100, alpha=1.0, k=8, fresh_costs=fresh)
    for i in range(3):
        pooled = np.concatenate([batch.costs[i], fresh[i]])
        iv = minimum_interval(pooled, alpha=1.0, k=8)
        assert b[i] == pytest.approx(batch.cost[i] - iv.lower)
        assert iv.upper == pooled.min() and iv.kth_smallest == np.sort(pooled)[7]
    res = percentile_minimize(f, f.space, 300, rng=2)
    own = evt_bound_gap(f, f.space, res, 0, alpha="conservative")  # I_1 only, no extra cost
    assert own.n_fresh_samples == 0 and own.n_samples == 300 and own.alpha == 2.0
    assert own.bound == pytest.approx(res.cost - minimum_interval(res.costs, alpha=2.0).lower)
    pooled = evt_bound_gap(f, f.space, res, 300, rng=3)
    assert pooled.n_samples == 600 and pooled.holds(res.cost - f.minimum) == (
        pooled.bound >= res.cost)


def test_round_trip_and_errors():
    iv = minimum_interval(np.arange(20.0), alpha=1.0, k=5)
    assert iv.contains(-0.5) and not iv.contains(1.0) and MinimumInterval.asymptotic
    assert MinimumInterval.from_json(iv.to_json()).to_dict() == iv.to_dict()
    f = get_benchmark("beale")
    res = percentile_minimize(f, f.space, 100, rng=0)
    cert = evt_bound_gap(f, f.space, res, 50, rng=1)
    assert ExtremeValueGapCertificate.from_json(cert.to_json()).to_dict() == cert.to_dict()
    with pytest.raises(CertificateError, match="field 'k' must be int"):
        ExtremeValueGapCertificate.from_dict(dict(cert.to_dict(), k=2.5))
    with pytest.raises(ValueError, match="k must be >= 2"):
        minimum_interval(np.arange(20.0), alpha=1.0, k=1)
    with pytest.raises(ValueError, match="k must be <= the number of sampled costs"):
        minimum_interval(np.arange(5.0), alpha=1.0, k=6)
    with pytest.raises(ValueError, match="alpha must be finite and > 0"):
        minimum_interval(np.arange(20.0), alpha=-1.0)
    with pytest.raises(ValueError, match="needs the space dimension"):
        minimum_interval(np.arange(20.0), alpha="smooth")
    with pytest.raises(ValueError, match="rule must be one of"):
        evt_bound_gap(f, f.space, res, 10, alpha="sharp")
    with pytest.raises(ValueError, match="non-finite"):
        minimum_interval(np.array([0.0, np.inf, 1.0]), alpha=1.0, k=2)
    with pytest.raises(ValueError, match="confidence must be in"):
        evt_factor(10, 1.0, 1.0)


def _binomial_floor(trials: int, nominal: float, alpha: float = 1e-3) -> float:
    """Smallest coverage fraction a correct ``nominal`` claim shows with probability 1 - alpha."""
    from scipy import stats

    return float(stats.binom.ppf(alpha, trials, nominal)) / trials


def _cone_1d(X):
    return np.abs(np.asarray(X, dtype=float)[:, 0] - 0.3)


def test_default_alpha_covers_a_cone_shaped_minimum():
    """|x - 0.3| on [-1, 1]: the old default (smooth, alpha = dim/2) covered about half the
    time at a nominal 0.95; the default is now the conservative alpha = dim."""
    space = Box([-1], [1])
    g = np.random.default_rng(2024)
    runs = 400
    hits = 0
    for _ in range(runs):
        res = percentile_minimize(_cone_1d, space, 300, rng=g)
        cert = evt_bound_gap(_cone_1d, space, res, 300, rng=g)
        hits += cert.holds(res.cost)  # J* = 0, so the true gap is the solution's cost
    assert cert.alpha == 1.0
    # 0.95 minus the binomial tolerance (0.9125 for 400 runs); alpha = dim/2 gave 223 of 400
    assert hits / runs >= _binomial_floor(runs, 0.95)


def test_batch_default_alpha_covers_a_2d_cone():
    space = Box([-1, -1], [1, 1])
    batch = percentile_minimize_batch(_cone, space, 300, 400, rng=5)
    bounds = evt_bound_gap_batch(_cone, space, batch, 300, rng=6)
    assert np.mean(bounds >= batch.cost) >= _binomial_floor(400, 0.95)


def _plateau(X):
    """0.5 everywhere but a narrow dip to 0 (mass 0.001): the k smallest costs often tie."""
    x = np.asarray(X, dtype=float)[:, 0]
    return np.where(np.abs(x) < 0.001, np.abs(x), 0.5)


def test_ties_among_the_smallest_costs_give_no_zero_width_interval():
    """157 of 500 runs gave a bound of 0 while the true gap was 0.5."""
    space = Box([-1], [1])
    res = percentile_minimize(_plateau, space, 300, rng=2)
    assert res.cost == 0.5  # the dip was missed: the true gap is 0.5
    with pytest.raises(ValueError, match=r"k=10 smallest of the 600 costs all equal 0\.5 \(a "
                       r"tie\).*more samples, use a larger k"):
        evt_bound_gap(_plateau, space, res, 300, rng=3)  # these 300 miss the dip too
    with pytest.raises(ValueError, match="zero width"):
        minimum_interval(res.costs, alpha=1.0)
    batch = percentile_minimize_batch(_plateau, space, 300, 500, rng=3)
    fresh = _plateau(space.sample(300 * 500, np.random.default_rng(4))).reshape(500, 300)
    bounds = evt_bound_gap_batch(_plateau, space, batch, 300, fresh_costs=fresh)
    tied = (batch.cost == 0.5) & (fresh.min(axis=1) == 0.5)  # no sample in the dip
    assert tied.sum() > 100 and np.all(bounds[tied] == np.inf)  # never 0, never a claim
    assert np.all(np.isfinite(bounds[~tied])) and np.all(bounds > 0)
    assert np.all(minimum_lower_bounds(np.full((2, 20), 3.0), alpha=1.0) == -np.inf)


def test_json_says_asymptotic():
    iv = minimum_interval(np.arange(20.0), alpha=1.0, k=5)
    f = get_benchmark("beale")
    res = percentile_minimize(f, f.space, 100, rng=0)
    cert = evt_bound_gap(f, f.space, res, 50, rng=1)
    for rec, cls in ((iv, MinimumInterval), (cert, ExtremeValueGapCertificate)):
        data = rec.to_dict()
        assert data["asymptotic"] is True and '"asymptotic": true' in rec.to_json()
        old = {k: v for k, v in data.items() if k != "asymptotic"}  # written before the field
        assert cls.from_dict(old).to_dict() == data
        with pytest.raises(ValueError, match="asymptotic must be True"):
            cls.from_dict({**data, "asymptotic": False})


def test_complex_costs_are_refused():
    with pytest.raises(TypeError, match="costs must be real numbers, got complex values"):
        minimum_interval(np.arange(20.0) + 0j, alpha=1.0)
    f = get_benchmark("beale")
    res = percentile_minimize(f, f.space, 100, rng=0)
    with pytest.raises(TypeError, match="cost returned complex values"):
        evt_bound_gap(lambda X: f(X) + 1j, f.space, res, 50, rng=1)
