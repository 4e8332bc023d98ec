"""Shared test helpers: binomial tolerances for Monte Carlo coverage checks."""

from __future__ import annotations

import pytest
from scipy import stats


def coverage_consistent(
    successes: int, trials: int, nominal: float, *, alpha: float = 1e-3
) -> bool:
    """True unless the observed coverage is significantly below ``nominal``.

    One-sided exact binomial test of H0: coverage >= nominal; rejects (returns False) when
    ``P[Bin(trials, nominal) <= successes] < alpha``. With fixed seeds the outcome is
    deterministic; alpha = 1e-3 keeps a correct claim from failing by bad luck.
    """
    return bool(stats.binom.cdf(successes, trials, nominal) >= alpha)


@pytest.fixture
def coverage_check():
    return coverage_consistent
