"""Shared test helpers: binomial tolerances for Monte Carlo coverage checks, and which modules
a statement loads in a fresh interpreter."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence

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


def modules_loaded_by(statements: str, modules: Sequence[str]) -> list[str]:
    """Which of ``modules`` are in ``sys.modules`` after running ``statements`` in a fresh
    interpreter (any module this test process imported earlier cannot hide a heavy import)."""
    code = f"import sys\n{statements}\nprint(','.join(m for m in {list(modules)!r} " \
           "if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return [m for m in out.stdout.strip().split(",") if m]


@pytest.fixture
def fresh_imports():
    """:func:`modules_loaded_by` as a fixture."""
    return modules_loaded_by
