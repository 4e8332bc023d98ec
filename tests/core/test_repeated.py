"""Theorem 3 on a known gap distribution (Exp(1)): exceedance of the max of R gaps."""

import numpy as np
import pytest

from nmpc_gap import CertificateError, RepeatedGapCertificate, samples_needed


def _coverage(R, trials, eps, rng):
    gaps = rng.exponential(size=(trials, R))
    bounds = gaps.max(axis=1)
    return int(np.sum(np.exp(-bounds) <= eps))  # P[gap > bound] = exp(-bound)


def test_theorem3_coverage(coverage_check):
    R = samples_needed(0.01, 0.99)
    hits = _coverage(R, 4000, 0.01, np.random.default_rng(0))
    assert coverage_check(hits, 4000, 0.99)


def test_theorem3_too_few_problems_caught(coverage_check):
    hits = _coverage(200, 4000, 0.01, np.random.default_rng(1))  # 1-0.99^200 = 0.87 < 0.99
    assert not coverage_check(hits, 4000, 0.99)


def test_from_gaps_and_round_trip():
    gaps = np.random.default_rng(2).exponential(size=459)
    cert = RepeatedGapCertificate.from_gaps(gaps, 0.01)
    assert cert.bound == gaps.max() and cert.n_problems == 459
    assert cert.confidence == pytest.approx(1 - 0.99**459)
    assert RepeatedGapCertificate.from_json(cert.to_json()) == cert
    assert cert.covers(gaps).all()


@pytest.mark.parametrize(
    ("gaps", "message"),
    [([], "non-empty"), ([0.1, np.nan], "non-finite"), ([0.1, -0.5], "must be >= 0")],
)
def test_from_gaps_errors(gaps, message):
    with pytest.raises(ValueError, match=message):
        RepeatedGapCertificate.from_gaps(gaps, 0.01)


def test_from_dict_validation():
    good = RepeatedGapCertificate.from_gaps([0.1, 0.2], 0.5).to_dict()
    for key, value, message in [
        ("schema_version", 99, "schema_version must be 1"),
        ("kind", "other", "kind must be"),
        ("bound", "x", "field 'bound' must be float"),
        ("n_problems", 2.5, "field 'n_problems' must be int"),
    ]:
        bad = dict(good, **{key: value})
        with pytest.raises(CertificateError, match=message):
            RepeatedGapCertificate.from_dict(bad)
    missing = {k: v for k, v in good.items() if k != "epsilon"}
    with pytest.raises(CertificateError, match="missing field"):
        RepeatedGapCertificate.from_dict(missing)
