import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmpc_gap import confidence, epsilon_for, samples_needed


@pytest.mark.parametrize(
    ("epsilon", "conf", "n"),
    [(0.01, 0.99, 459), (0.1083, 0.7, 11), (0.1083, 0.999, 61), (0.01, 0.95, 299)],
)
def test_exact_sample_sizes(epsilon, conf, n):
    assert samples_needed(epsilon, conf) == n
    assert confidence(n, epsilon) >= conf
    assert confidence(n - 1, epsilon) < conf


def test_confidence_formula():
    assert confidence(300, 0.01) == pytest.approx(1 - 0.99**300, rel=1e-14)
    assert confidence(1, 1.0) == 1.0
    assert confidence(10, 1e-12) == pytest.approx(1e-11, rel=1e-6)  # no cancellation


def test_epsilon_for_inverts_confidence():
    eps = epsilon_for(459, 0.99)
    assert confidence(459, eps) == pytest.approx(0.99, abs=1e-12)
    assert eps <= 0.01


@settings(max_examples=200, deadline=None)
@given(st.floats(1e-4, 0.9), st.floats(0.01, 0.9999))
def test_samples_needed_is_smallest(eps, conf):
    n = samples_needed(eps, conf)
    assert confidence(n, eps) >= conf
    assert n == 1 or confidence(n - 1, eps) < conf


@settings(max_examples=100, deadline=None)
@given(st.floats(1e-3, 0.5), st.floats(0.05, 0.99), st.floats(1.01, 2.0))
def test_samples_needed_monotone(eps, conf, factor):
    # more confidence needs more samples; a larger epsilon needs fewer
    assert samples_needed(eps, min(conf * factor, 0.9999)) >= samples_needed(eps, conf)
    assert samples_needed(min(eps * factor, 1.0), conf) <= samples_needed(eps, conf)


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 5000), st.floats(0.01, 0.999))
def test_epsilon_round_trip(n, conf):
    eps = epsilon_for(n, conf)
    assert 0 < eps <= 1
    assert math.isclose(confidence(n, eps), conf, rel_tol=1e-9, abs_tol=1e-12)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: confidence(0, 0.1), "n must be >= 1, got 0"),
        (lambda: confidence(1.5, 0.1), "n must be an integer, got 1.5"),
        (lambda: confidence(10, 1.5), "epsilon must be in (0, 1], got 1.5"),
        (lambda: confidence(10, 0.0), "epsilon must be in (0, 1], got 0.0"),
        (lambda: samples_needed(0.1, 1.0), "confidence must be in (0, 1), got 1.0"),
        (lambda: samples_needed(float("nan"), 0.5), "epsilon must be in (0, 1], got nan"),
        (lambda: epsilon_for(10, -0.1), "confidence must be in (0, 1), got -0.1"),
        (lambda: confidence(True, 0.1), "n must be an integer"),
        (lambda: confidence(5, 0.1, rank=6), "rank must be <= n"),
    ],
)
def test_bad_input_names_parameter(call, message):
    with pytest.raises(
        (ValueError, TypeError), match=message.replace("(", r"\(").replace(")", r"\)")
    ):
        call()
