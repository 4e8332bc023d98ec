"""Shared settings for the calibration tests: small, fast reference searches."""

from __future__ import annotations

import pytest

from nmpc_gap.calibration.nlp import IpoptSettings
from nmpc_gap.calibration.reference import ReferenceSettings
from nmpc_gap.calibration.spec import DenseCheckSettings

FAST_REFERENCE = ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3,
                                   local_rounds=5, local_samples=24, top_k=2,
                                   ipopt=IpoptSettings(max_iter=10))
FAST_DENSE = DenseCheckSettings(fraction=0.25, n_points=20_000)


@pytest.fixture
def fast_reference() -> ReferenceSettings:
    """A quick reference search (fewer samples, two IPOPT starts)."""
    return FAST_REFERENCE


@pytest.fixture
def fast_kwargs() -> dict:
    """Keyword arguments of a quick ``calibrate`` run."""
    return {"reference": FAST_REFERENCE, "dense_check": FAST_DENSE, "progress": False}
