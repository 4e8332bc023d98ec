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


def _answers_at_once(statement: str, timeout: float = 60.0) -> str:
    """Run ``statement`` in a fresh interpreter; a hang fails the test instead of the suite."""
    import subprocess
    import sys

    try:
        out = subprocess.run([sys.executable, "-c", statement], capture_output=True, text=True,
                             timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"no answer within {timeout} s: {statement}")
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def _exact_minimum(epsilon: float, conf: float) -> int:
    """ceil(log(1 - conf) / log(1 - epsilon)) for the floats given, to 60 digits (decimal)."""
    from decimal import Decimal, localcontext

    with localcontext() as ctx:
        ctx.prec = 60
        e = Decimal(epsilon)
        log_e = -(e + e**2 / 2 + e**3 / 3 + e**4 / 4) if epsilon < 1e-10 else (1 - e).ln()
        log_c = (1 - Decimal(conf)).ln()
        return int((log_c / log_e).to_integral_value(rounding="ROUND_CEILING"))


@pytest.mark.parametrize("epsilon", [1e-300, 1e-50, 1e-20, 1e-16, 5e-324])
def test_tiny_epsilon_answers_at_once_with_the_closed_form(epsilon):
    """Stepping by one sample from the closed form never ended once float(n - 1) == float(n)."""
    n = int(_answers_at_once(
        f"from nmpc_gap import samples_needed; print(samples_needed({epsilon!r}, 0.99))"))
    exact = _exact_minimum(epsilon, 0.99)
    assert n >= exact  # never fewer samples than the exact minimum
    assert (n - exact) / exact < 1e-14  # and only a rounding margin more
    assert confidence(n, epsilon) >= 0.99 - 1e-15


def test_samples_needed_returns_an_int_of_any_size():
    n = samples_needed(1e-300, 0.99)
    assert type(n) is int and n > 10**300
    assert type(samples_needed(5e-324, 0.5)) is int  # beyond the float range: still a number


def test_the_refined_regime_is_still_the_smallest_n():
    # below 2**48 samples the closed form is refined to the smallest n, bit for bit
    for eps, conf in [(1e-12, 0.99), (3e-9, 0.999), (1e-6, 0.9)]:
        n = samples_needed(eps, conf)
        assert confidence(n, eps) >= conf > confidence(n - 1, eps)


def test_rank_above_one_answers_at_once():
    """The one-by-one search from the normal start took minutes for rank 5 at epsilon 1e-6."""
    from scipy import stats

    out = _answers_at_once(
        "from nmpc_gap import samples_needed; print(samples_needed(1e-6, 0.95, rank=5), "
        "samples_needed(1e-300, 0.99, rank=3))")
    n, huge = (int(v) for v in out.split())
    assert stats.binom.sf(4, n, 1e-6) >= 0.95 > stats.binom.sf(4, n - 1, 1e-6)
    assert confidence(huge, 1e-300, rank=3) >= 0.99 and huge > 10**300


def test_confidence_and_epsilon_for_at_extreme_sizes():
    from fractions import Fraction

    from scipy import stats

    n = 10**324  # beyond the float range; n * 5e-324 is about 4.94
    assert confidence(n, 5e-324) == pytest.approx(
        -math.expm1(-float(n * Fraction(5e-324))), rel=1e-12)
    assert confidence(10**400, 1e-300) == 1.0
    assert epsilon_for(10**400, 0.99) == 5e-324  # the smallest positive float, never 0
    assert 0 < epsilon_for(10**400, 0.99, rank=3) <= 1
    # beyond 2**53 samples the rank > 1 form is the Poisson limit, lambda = -n log(1 - eps)
    big = 2**60
    assert confidence(big, 5 / big, rank=3) == pytest.approx(stats.poisson.sf(2, 5.0), rel=1e-9)
    e = epsilon_for(big, 0.9, rank=3)
    assert confidence(big, e, rank=3) == pytest.approx(0.9, rel=1e-9)


def test_epsilon_for_a_high_rank_and_many_samples_is_not_optimistic():
    """scipy's Beta inverse returned an epsilon with confidence 0.95 instead of 0.99 here."""
    for n in (10**7, 10**9):
        e = epsilon_for(n, 0.99, rank=1000)
        assert confidence(n, e, rank=1000) == pytest.approx(0.99, abs=1e-9)
