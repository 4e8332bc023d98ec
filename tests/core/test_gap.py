"""Theorem 2 (eqs. variance, prob_bound_gap) by Monte Carlo on benchmark functions."""

import numpy as np
import pytest

from nmpc_gap import (
    GapCertificate,
    bound_gap,
    bound_gap_batch,
    certified_minimize,
    percentile_minimize,
    percentile_minimize_batch,
)
from nmpc_gap.certify.subsets import subset_costs, variance, variance_rows
from nmpc_gap.experiments.functions import get_benchmark


def test_variance_matches_brute_force():
    g = np.random.default_rng(0)
    d = np.sort(g.normal(size=17))
    v = g.normal(scale=2, size=500)
    brute = np.abs(v[:, None] - d[None, :]).min(axis=1)
    np.testing.assert_allclose(variance(v, d), brute, rtol=0, atol=0)
    D = np.sort(g.normal(size=(40, 9)), axis=1) * g.uniform(0.1, 100, size=(40, 1))
    V = g.normal(scale=50, size=(40, 300))
    brute = np.abs(V[:, :, None] - D[:, None, :]).min(axis=2)
    np.testing.assert_array_equal(variance_rows(V, D), brute)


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
    with pytest.raises(ValueError, match="nan_policy must be one of"):
        bound_gap(f, f.space, res, 50, nan_policy="ignore")  # refused before any evaluation


def test_bound_gap_refuses_non_finite_verification_costs():
    f = get_benchmark("beale")
    res = percentile_minimize(f, f.space, 50, rng=0)

    def holes(X):
        out = f(X)
        out[::10] = np.nan
        out[3] = np.inf
        return out

    with pytest.raises(ValueError, match=r"6 non-finite value\(s\)"):
        bound_gap(holes, f.space, res, 50, rng=1)
    cert = bound_gap(holes, f.space, res, 50, rng=1, nan_policy="worst")
    assert np.isfinite(cert.values).all() and cert.bound == cert.variances.max()
    with pytest.raises(ValueError, match=r"shape \(50,\)"):
        bound_gap(lambda X: f(X)[:-1], f.space, res, 50, rng=1)


def _full_max(values, d):
    return np.abs(values[:, None] - np.asarray(d)[None, :]).min(axis=1).max()


def _adversarial_cases(seed=0):
    """Subsets and values where the shortcut holds, fails, ties and sits on its boundary."""
    g = np.random.default_rng(seed)
    for _ in range(300):
        k = int(g.integers(1, 12))
        scale = 10.0 ** g.integers(-8, 9)
        d = g.normal(size=k) * scale + g.normal() * scale * 1e3 * g.integers(0, 2)
        kind = g.integers(0, 4)
        if kind == 0:  # values mostly above D (the "best" rule)
            v = d.max() + np.abs(g.normal(size=40)) * scale * g.uniform(0, 3)
        elif kind == 1:  # values inside D's range only
            v = g.uniform(d.min(), d.max(), size=40)
        elif kind == 2:  # ties with D
            v = g.choice(d, size=40)
        else:  # outer exactly the width of D
            v = np.concatenate([g.uniform(d.min(), d.max(), 39), [2 * d.max() - d.min()]])
        yield d, v


def test_shortcut_bound_equals_the_full_variance_maximum():
    from nmpc_gap.certify.subsets import max_variance

    for d, v in _adversarial_cases():
        exact = _full_max(v, d)
        assert max_variance(v, float(v.min()), float(v.max()), g_shuffle(d), float(d.min()),
                      float(d.max())) == exact


def g_shuffle(d):
    return np.random.default_rng(len(d)).permutation(d)


def test_row_bounds_equal_the_full_variance_maximum():
    from nmpc_gap.certify.subsets import max_variance_rows

    cases = list(_adversarial_cases(1))
    for k in range(1, 12):  # rows of one subset size stacked, every branch in one call
        rows = [(d, v) for d, v in cases if d.size == k]
        if not rows:
            continue
        D = np.stack([g_shuffle(d) for d, _ in rows])
        V = np.stack([v for _, v in rows])
        exact = np.array([_full_max(v, d) for d, v in rows])
        np.testing.assert_array_equal(max_variance_rows(V, D), exact)


@pytest.mark.parametrize("rule", ["best", "random", "all"])
def test_single_bound_is_the_max_variance_for_every_rule(rule):
    f = get_benchmark("ackley")
    for seed in range(20):
        res = percentile_minimize(f, f.space, 60, rng=seed)
        cert = bound_gap(f, f.space, res, 80, subset_rule=rule, rng=seed + 100)
        d = subset_costs(res.costs, 0.1, rule, np.random.default_rng(seed + 100))
        assert cert.bound == _full_max(cert.values, d)
        assert cert.bound == cert.variances.max()
        np.testing.assert_array_equal(np.sort(cert.subset_values), d)


def test_certificates_built_on_the_hot_path_are_complete():
    import dataclasses

    f = get_benchmark("himmelblau")
    res = percentile_minimize(f, f.space, 100, rng=1)
    assert dataclasses.asdict(res).keys() == {fl.name for fl in dataclasses.fields(res)}
    cert = bound_gap(f, f.space, res, 100, rng=2)
    fields = {fl.name: getattr(cert, fl.name) for fl in dataclasses.fields(cert)}
    again = GapCertificate(**fields)
    assert again.to_dict() == cert.to_dict()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cert.bound = 0.0
    import pickle

    back = pickle.loads(pickle.dumps(cert))
    assert back.to_dict() == cert.to_dict()
    np.testing.assert_array_equal(back.variances, cert.variances)
    assert dataclasses.replace(cert, bound=1.5).bound == 1.5


# ----------------------------------------------------------------------------- one call
@pytest.mark.parametrize("rule", ["best", "random", "all"])
def test_certified_minimize_is_the_two_stage_procedure_on_one_draw(rule):
    from nmpc_gap import certified_minimize

    f = get_benchmark("levi13")
    for seed in range(10):
        res, cert = certified_minimize(f, f.space, 120, 90, subset_rule=rule, rng=seed)
        g = np.random.default_rng(seed)
        drawn = f.space.sample(210, g)
        costs = f(drawn[:120])
        assert res.index == int(np.argmin(costs)) and res.cost == costs.min()
        np.testing.assert_array_equal(res.samples, drawn[:120])
        np.testing.assert_array_equal(cert.samples, drawn[120:])
        d = subset_costs(costs, 0.1, rule, g)  # the subset draw follows the sample draw
        np.testing.assert_array_equal(np.sort(cert.subset_values), d)
        assert cert.bound == _full_max(f(drawn[120:]), d)
        assert cert.n_samples == 90 and cert.n_percentile_samples == 120
        assert cert.solution_cost == res.cost and cert.subset_rule == rule


@pytest.mark.parametrize("name", ["rastrigin2", "himmelblau"])
def test_certified_minimize_theorem2_coverage(name, coverage_check):
    from nmpc_gap import certified_minimize

    f = get_benchmark(name)
    g = np.random.default_rng(17)
    hits = 0
    for _ in range(2000):
        res, cert = certified_minimize(f, f.space, 300, 300, rng=g)
        hits += cert.bound >= res.cost - f.minimum
    assert coverage_check(hits, 2000, cert.confidence)


def test_certified_minimize_errors_and_nan_policy():
    from nmpc_gap import certified_minimize

    f = get_benchmark("beale")
    with pytest.raises(ValueError, match="n_verify must be >= 1, got 0"):
        certified_minimize(f, f.space, 50, 0)
    with pytest.raises(ValueError, match="n_samples must be >= 1, got 0"):
        certified_minimize(f, f.space, 0, 50)
    with pytest.raises(ValueError, match="epsilon must be in"):
        certified_minimize(f, f.space, 50, 50, epsilon=0.0)

    def holes(X):
        out = f(X)
        out[::7] = np.nan
        return out

    with pytest.raises(ValueError, match=r"8 non-finite value\(s\) \(NaN or inf\) out of 50"):
        certified_minimize(holes, f.space, 50, 60, rng=0)
    res, cert = certified_minimize(holes, f.space, 50, 60, rng=0, nan_policy="worst")
    assert np.isfinite(res.costs).all() and np.isfinite(cert.values).all()
    assert res.cost == res.costs.min() and cert.bound == cert.variances.max()


def test_minus_inf_and_complex_costs_are_refused():
    f = get_benchmark("beale")
    res = percentile_minimize(f, f.space, 50, rng=0)

    def best_holes(X):
        out = f(X)
        out[::10] = -np.inf
        return out

    for call in (lambda: bound_gap(best_holes, f.space, res, 50, rng=1, nan_policy="worst"),
                 lambda: certified_minimize(best_holes, f.space, 50, 50, rng=1,
                                            nan_policy="worst")):
        with pytest.raises(ValueError, match=r"cost returned -inf \(the best possible value\)"):
            call()
    with pytest.raises(TypeError, match="cost returned complex values"):
        bound_gap(lambda X: f(X) + 0j, f.space, res, 50, rng=1)
    with pytest.raises(TypeError, match="cost returned complex values"):
        certified_minimize(lambda X: f(X) + 1j, f.space, 50, 50, rng=1)
