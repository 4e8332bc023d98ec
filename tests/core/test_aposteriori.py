"""A-posteriori percentile certificate of an arbitrary candidate (Clopper-Pearson on k of N)."""

import numpy as np
import pytest
from scipy import stats

from nmpc_gap import Box, CertificateError, Finite, epsilon_for, percentile_minimize
from nmpc_gap.certify.aposteriori import (
    SolutionCertificate,
    certify_solution,
    percentile_lower_bound,
)
from nmpc_gap.experiments.functions import get_benchmark


def first_coordinate(X):
    return np.asarray(X, dtype=float)[:, 0]


def test_percentile_formula():
    for k, n in [(0, 10), (3, 100), (50, 100), (99, 100)]:
        assert percentile_lower_bound(k, n, 0.95) == pytest.approx(
            1 - stats.beta.ppf(0.95, k + 1, n - k), rel=1e-12)
    assert percentile_lower_bound(100, 100, 0.95) == 0.0
    # k = 0 is Theorem 1 (eq. percent_opt): epsilon = 1 - (1 - confidence)^(1/N)
    for n in (1, 59, 299, 5000):
        assert 1 - percentile_lower_bound(0, n, 0.99) == pytest.approx(epsilon_for(n, 0.99))


def test_confidence_at_is_consistent():
    cert = certify_solution(first_coordinate, Box([0], [1]), [0.2], 400, confidence=0.9, rng=0)
    assert cert.confidence_at(cert.epsilon) == pytest.approx(0.9, abs=1e-9)
    assert cert.confidence_at(min(1.0, cert.epsilon + 0.05)) > 0.9
    assert cert.fraction_better == cert.n_better / 400
    assert 0.1 < cert.fraction_better < 0.3


@pytest.mark.parametrize(("true_fraction", "n", "conf"), [(0.3, 100, 0.95), (0.01, 300, 0.9),
                                                         (0.05, 50, 0.99)])
def test_coverage_continuous(true_fraction, n, conf, coverage_check):
    """J(x) = x_0 on [0, 1]^2: the fraction strictly better than x is x_0 exactly."""
    space = Box([0, 0], [1, 1])
    g = np.random.default_rng(int(true_fraction * 1000) + n)
    trials = 1500
    hits = 0
    for _ in range(trials):
        c = certify_solution(first_coordinate, space, [true_fraction, 0.5], n, confidence=conf,
                             rng=g)
        hits += c.epsilon >= true_fraction
    assert coverage_check(hits, trials, conf)


def test_coverage_discrete_with_ties(coverage_check):
    """Finite space {0..9}, candidate 3: 30 % strictly better, 10 % tied (ties are not better)."""
    space = Finite(np.arange(10))
    g = np.random.default_rng(1)
    certs = [certify_solution(first_coordinate, space, [3], 60, confidence=0.95, rng=g)
             for _ in range(1500)]
    hits = sum(c.epsilon >= 0.3 for c in certs)
    assert coverage_check(hits, 1500, 0.95)
    assert np.mean([c.n_ties for c in certs]) == pytest.approx(6.0, abs=0.3)


def test_naive_point_estimate_is_caught(coverage_check):
    """Reporting 1 - k/N (no Beta quantile) as the percentile must fail the coverage check."""
    space = Box([0], [1])
    g = np.random.default_rng(2)
    certs = [certify_solution(first_coordinate, space, [0.3], 100, confidence=0.95, rng=g)
             for _ in range(1500)]
    assert not coverage_check(sum(c.fraction_better >= 0.3 for c in certs), 1500, 0.95)
    assert coverage_check(sum(c.epsilon >= 0.3 for c in certs), 1500, 0.95)


def test_certifies_an_external_solution():
    """A near-optimal candidate from another solver (here: the known minimiser) on Himmelblau."""
    f = get_benchmark("himmelblau")
    cert = certify_solution(f, f.space, np.array(f.minimizer), 2000, confidence=0.99, rng=3)
    assert cert.n_better == 0 and cert.solution_cost == pytest.approx(0.0, abs=1e-12)
    assert cert.percentile == pytest.approx(1 - epsilon_for(2000, 0.99))
    res = percentile_minimize(f, f.space, 50, rng=4)  # a poor candidate gets a poor percentile
    worse = certify_solution(f, f.space, res.x, 2000, confidence=0.99, rng=5)
    assert worse.percentile < cert.percentile


def test_too_few_samples_certify_little():
    c = certify_solution(first_coordinate, Box([0], [1]), [0.0], 5, confidence=0.95, rng=0)
    assert c.n_better == 0 and c.percentile == pytest.approx(0.05 ** 0.2)  # only the 55 %-ile


def test_round_trip_and_errors():
    space = Box([0, 0], [1, 1])
    cert = certify_solution(first_coordinate, space, [0.5, 0.5], 100, confidence=0.95, rng=0)
    back = SolutionCertificate.from_json(cert.to_json())
    assert back.to_dict() == cert.to_dict() and back.x is None
    with pytest.raises(CertificateError, match="missing field"):
        SolutionCertificate.from_dict({k: v for k, v in cert.to_dict().items() if k != "n_better"})
    with pytest.raises(ValueError, match="x must lie in the decision space"):
        certify_solution(first_coordinate, space, [1.5, 0.5], 10, confidence=0.9)
    with pytest.raises(ValueError, match=r"x must have shape \(2,\)"):
        certify_solution(first_coordinate, space, [0.5], 10, confidence=0.9)
    with pytest.raises(ValueError, match="confidence must be in"):
        certify_solution(first_coordinate, space, [0.5, 0.5], 10, confidence=1.0)
    with pytest.raises(ValueError, match="n_samples must be >= 1"):
        certify_solution(first_coordinate, space, [0.5, 0.5], 0, confidence=0.9)
    with pytest.raises(ValueError, match="non-finite"):
        certify_solution(lambda X: np.full(len(X), np.nan), space, [0.5, 0.5], 10,
                         confidence=0.9)


def _minus_inf_below(X):
    """The issue's cost: x_0 on [0, 1], -inf on x_0 < 0.2 (half the space beats x_0 = 0.5)."""
    x = np.asarray(X, dtype=float)[:, 0]
    return np.where(x < 0.2, -np.inf, x)


def _nan_below(X):
    x = np.asarray(X, dtype=float)[:, 0]
    return np.where(x < 0.2, np.nan, x)


def test_minus_inf_samples_are_refused_not_counted_as_worse():
    """-inf was made the worst cost: epsilon <= 0.30 was certified where 0.5 is better."""
    for policy in ("worst", "raise"):
        with pytest.raises(ValueError, match="-inf"):
            certify_solution(_minus_inf_below, Box([0], [1]), [0.5], 200, rng=0,
                             nan_policy=policy)


def test_nan_samples_count_as_better(coverage_check):
    """NaN on x_0 < 0.2, candidate 0.5: counting NaN as not better certified about 0.3."""
    space = Box([0], [1])
    g = np.random.default_rng(7)
    trials = 400
    certs = [certify_solution(_nan_below, space, [0.5], 100, rng=g, nan_policy="worst")
             for _ in range(trials)]
    assert coverage_check(sum(c.epsilon >= 0.5 for c in certs), trials, 0.95)
    assert np.mean([c.fraction_better for c in certs]) == pytest.approx(0.5, abs=0.02)
    with pytest.raises(ValueError, match="non-finite"):
        certify_solution(_nan_below, space, [0.5], 100, rng=0)


def test_plus_inf_samples_are_worse_and_counted_exactly():
    def inf_above(X):
        x = np.asarray(X, dtype=float)[:, 0]
        return np.where(x > 0.8, np.inf, np.where(x < 0.1, np.nan, x))

    cert = certify_solution(inf_above, Box([0], [1]), [0.5], 300, rng=3, nan_policy="worst")
    drawn = Box([0], [1]).sample(300, np.random.default_rng(3))[:, 0]  # the same draw
    assert cert.n_better == int(np.sum(drawn < 0.5))  # NaN (x < 0.1) better, +inf not
    assert cert.n_ties == 0


def test_default_confidence_is_095():
    cert = certify_solution(first_coordinate, Box([0], [1]), [0.1], 100, rng=0)
    assert cert.confidence == 0.95
    assert cert.percentile == pytest.approx(percentile_lower_bound(cert.n_better, 100, 0.95))


def test_a_duplicated_finite_value_does_not_weigh_twice(coverage_check):
    """{0, 1, 2, 3} with 3 listed four times: 3 of the 4 values beat 3 (the rows said 3/7)."""
    space = Finite([0, 1, 2, 3, 3, 3, 3])
    g = np.random.default_rng(5)
    certs = [certify_solution(first_coordinate, space, [3], 80, rng=g) for _ in range(400)]
    assert coverage_check(sum(c.epsilon >= 0.75 for c in certs), 400, 0.95)
    assert np.mean([c.fraction_better for c in certs]) == pytest.approx(0.75, abs=0.02)


def test_complex_cost_is_refused():
    with pytest.raises(TypeError, match=r"cost\(x\) returned complex values"):
        certify_solution(lambda X: X[:, 0] + 0j, Box([0], [1]), [0.5], 10, rng=0)
    calls = iter([np.zeros(1), np.zeros(10) + 1j])
    with pytest.raises(TypeError, match="cost returned complex values"):
        certify_solution(lambda X: next(calls), Box([0], [1]), [0.5], 10, rng=0)
