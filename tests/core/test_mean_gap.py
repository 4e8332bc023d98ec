"""Mean-gap bound over repeated problems (Hoeffding; empirical Bernstein, Maurer & Pontil 2009)."""

import math

import numpy as np
import pytest

from nmpc_gap import CertificateError, RepeatedGapCertificate
from nmpc_gap.certify.mean_gap import MeanGapCertificate, mean_gap_bound


def test_formulas():
    gaps = np.array([0.1, 0.4, 0.2, 0.0, 0.3])
    h = mean_gap_bound(gaps, gap_range=2.0, confidence=0.9)
    assert h == pytest.approx(0.2 + 2.0 * math.sqrt(math.log(10) / 10))
    b = mean_gap_bound(gaps, gap_range=2.0, confidence=0.9, method="bernstein")
    l2 = math.log(20)
    expected = 0.2 + math.sqrt(2 * gaps.var(ddof=1) * l2 / 5) + 7 * 2.0 * l2 / 12
    assert b == pytest.approx(min(expected, 2.0))
    assert mean_gap_bound([0.5], gap_range=1.0, confidence=0.99) == 1.0  # clipped at B
    rows = np.vstack([gaps, gaps[::-1]])
    np.testing.assert_allclose(mean_gap_bound(rows, gap_range=2.0, confidence=0.9), [h, h])


def _rare_large(rng, shape, b):
    """Skewed gaps: mostly small, sometimes near the range B (the hard case for a mean)."""
    small = rng.beta(2, 20, size=shape) * 0.1 * b
    return np.where(rng.random(shape) < 0.05, b * rng.uniform(0.8, 1.0, size=shape), small)


@pytest.mark.parametrize("method", ["hoeffding", "bernstein"])
@pytest.mark.parametrize("R", [30, 400])
def test_coverage(method, R, coverage_check):
    b, trials = 5.0, 3000
    g = np.random.default_rng(R)
    true_mean = 0.05 * b * 0.9 + 0.95 * (2 / 22) * 0.1 * b
    gaps = _rare_large(g, (trials, R), b)
    bounds = mean_gap_bound(gaps, gap_range=b, confidence=0.9, method=method)
    assert coverage_check(int(np.sum(bounds >= true_mean)), trials, 0.9)
    assert np.median(bounds) < b  # not vacuous


def test_bernstein_is_tighter_when_gaps_vary_little():
    gaps = np.random.default_rng(0).uniform(0.0, 0.05, size=2000)
    h = MeanGapCertificate.from_gaps(gaps, gap_range=10.0)
    b = MeanGapCertificate.from_gaps(gaps, gap_range=10.0, method="bernstein")
    assert b.bound < h.bound and b.mean == h.mean


def test_naive_mean_and_normal_interval_are_caught(coverage_check):
    """Without the concentration term (sample mean, or a CLT interval at small R) the skewed
    case under-covers: the coverage check must reject those."""
    b, R, trials = 5.0, 30, 3000
    true_mean = 0.05 * b * 0.9 + 0.95 * (2 / 22) * 0.1 * b
    gaps = _rare_large(np.random.default_rng(1), (trials, R), b)
    naive = gaps.mean(axis=1)
    clt = naive + 1.2816 * gaps.std(axis=1, ddof=1) / math.sqrt(R)
    assert not coverage_check(int(np.sum(naive >= true_mean)), trials, 0.9)
    assert not coverage_check(int(np.sum(clt >= true_mean)), trials, 0.9)


def test_next_to_the_max_bound():
    """Both certificates from the same gaps: the mean bound is below Theorem 3's quantile bound
    for a concentrated gap law and a tight range."""
    gaps = np.random.default_rng(2).exponential(0.1, size=500).clip(max=1.0)
    mean = MeanGapCertificate.from_gaps(gaps, gap_range=1.0, method="bernstein")
    quantile = RepeatedGapCertificate.from_gaps(gaps, 0.01)
    assert mean.mean < mean.bound < quantile.bound


def test_round_trip_and_errors():
    cert = MeanGapCertificate.from_gaps([0.1, 0.2, 0.3], gap_range=1.0, confidence=0.95)
    assert MeanGapCertificate.from_json(cert.to_json()).to_dict() == cert.to_dict()
    with pytest.raises(CertificateError, match="field 'method' must be str"):
        MeanGapCertificate.from_dict(dict(cert.to_dict(), method=3))
    with pytest.raises(ValueError, match="gap_range must bound every gap"):
        MeanGapCertificate.from_gaps([0.1, 2.0], gap_range=1.0)  # a too-small range is caught
    with pytest.raises(ValueError, match="gap_range must be finite and > 0"):
        mean_gap_bound([0.1], gap_range=0.0)
    with pytest.raises(ValueError, match="must be >= 0"):
        mean_gap_bound([0.1, -0.2], gap_range=1.0)
    with pytest.raises(ValueError, match="non-finite"):
        mean_gap_bound([0.1, np.nan], gap_range=1.0)
    with pytest.raises(ValueError, match="method must be one of"):
        mean_gap_bound([0.1], gap_range=1.0, method="chernoff")
    with pytest.raises(ValueError, match="at least 2 gaps"):
        mean_gap_bound([0.1], gap_range=1.0, method="bernstein")
    with pytest.raises(ValueError, match="non-empty"):
        MeanGapCertificate.from_gaps([], gap_range=1.0)


def test_experiment_gap_ranges_really_bound_the_gaps():
    """The analytic B of the side-by-side experiment must exceed every gap (else Hoeffding lies)."""
    from nmpc_gap.experiments.bounds import benchmark_problems

    g = np.random.default_rng(0)
    for p in benchmark_problems():
        X = np.vstack([p.space.sample(100_000, g), p.space.low, p.space.high])
        assert np.max(p.cost(X)) - p.minimum <= p.gap_range, p.name
        assert p.gap_range < 50 * (np.max(p.cost(X)) - p.minimum), p.name  # and not absurd


def test_bounds_experiment_quick(tmp_path):
    """`nmpc-gap reproduce bounds --quick` writes its section, numbers and figure."""
    import json

    from nmpc_gap.commands.main import main

    assert main(["reproduce", "bounds", "--quick", "--no-progress", "--out", str(tmp_path)]) == 0
    md = (tmp_path / "bounds.md").read_text()
    assert md.startswith("## Gap bounds side by side") and "Which bound achieves what" in md
    assert (tmp_path / "bounds.png").stat().st_size > 10_000
    data = json.loads((tmp_path / "bounds.json").read_text())
    labels = [r["label"] for r in data["per_instance"]]
    assert labels[:6] == ["R-2", "R-10", "Ack", "Ble", "Levi", "Himm"] and "TSP-10" in labels
    for r in data["per_instance"]:
        b = r["bounds"]
        assert set(b) >= {"thm2_best", "thm2_random", "thm2_all", "evt_smooth",
                          "evt_conservative", "evt_conservative_i1"}
        assert all(0 <= row["coverage"] <= 1 and row["n_trials"] == 100 for row in b.values())
    rt = {r["label"]: r for r in data["repeated"]}
    assert rt["R-2"]["bounds"]["thm3_max"]["coverage"] >= 0.95
    assert any("NMPC" in n for n in data["notes"])
