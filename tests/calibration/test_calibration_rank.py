"""Rank-k Theorem 3 at a requested confidence: choosing (R, k), certificates, CLI and plan."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from nmpc_gap.calibration import ConfidenceUnreachableError, choose_rank, run_calibration
from nmpc_gap.calibration.ranks import largest_rank, table_sizes
from nmpc_gap.certify.sample_size import samples_needed
from nmpc_gap.commands.main import main
from nmpc_gap.mpc.certificate import CalibrationCertificate

FAST_CLI = ["--workers", "1", "--reference-samples", "300", "--top-k", "1", "--dense-check",
            "0", "--no-progress"]


def _brute_largest_rank(n: int, eps: float, conf: float) -> int:
    ks = [k for k in range(1, n + 1) if stats.binom.sf(k - 1, n, eps) >= conf]
    return max(ks, default=0)


@pytest.mark.parametrize(("n", "eps", "conf"), [(459, 0.01, 0.99), (1000, 0.01, 0.99),
                                                (3000, 0.01, 0.99), (200, 0.05, 0.95),
                                                (12, 0.3, 0.9), (100, 0.01, 0.99)])
def test_largest_rank_is_the_largest_reaching_the_confidence(n, eps, conf):
    assert largest_rank(n, eps, conf) == _brute_largest_rank(n, eps, conf)


def test_issue_ranks_at_0_01_and_0_99():
    ranks = {n: choose_rank(n, 0.01, 0.99).rank for n in (459, 1000, 3000, 5000, 10000)}
    assert ranks == {459: 1, 1000: 3, 3000: 18, 5000: 34, 10000: 78}
    assert all(choose_rank(n, 0.01, 0.99).confidence >= 0.99 for n in ranks)
    assert table_sizes(0.01, 0.99) == [459, 1000, 3000, 5000, 10000]


def test_rank_and_confidence_give_the_smallest_r():
    c = choose_rank(None, 0.01, 0.99, rank=18)
    assert c.rank == 18 and c.n_environments == samples_needed(0.01, 0.99, rank=18)
    assert c.confidence >= 0.99
    assert stats.binom.sf(17, c.n_environments - 1, 0.01) < 0.99  # one fewer misses it
    assert choose_rank(5000, 0.01, 0.99, rank=18).n_environments == 5000


def test_without_confidence_the_paper():
    c = choose_rank(None, 0.01)
    assert (c.n_environments, c.rank, c.requested) == (459, 1, None)
    assert c.confidence == pytest.approx(1 - 0.99**459)


@pytest.mark.parametrize(("args", "message"), [
    ((100, 0.01, 0.99, None), "confidence 0.99 is not reachable with R = 100 environments at "
                              "epsilon = 0.01: even rank 1"),
    ((1000, 0.01, 0.99, 18), "rank 18 needs R >= 2925"),
])
def test_unreachable_requests_are_named(args, message):
    with pytest.raises(ConfidenceUnreachableError, match=message.replace("(", r"\(")):
        choose_rank(*args)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="confidence must be in"):
        choose_rank(459, 0.01, 1.0)
    with pytest.raises(ValueError, match="rank must be >= 1, got 0"):
        choose_rank(459, 0.01, 0.99, rank=0)
    with pytest.raises(ValueError, match="rank must be <= n_environments"):
        choose_rank(5, 0.01, None, rank=6)


def test_run_calibration_at_a_confidence_certifies_the_kth_largest(tmp_path, fast_kwargs):
    # epsilon 0.3, confidence 0.9, rank 2: R = 12 is the smallest (P[Bin(12, .3) >= 2] = 0.915)
    run = run_calibration(None, [100, 200], 0.3, confidence=0.9, rank=2, seed=1, **fast_kwargs)
    assert run.spec.n_environments == 12
    gaps = run.gaps()
    for k, n in enumerate((100, 200)):
        cert = run.certificates[n]
        assert cert.rank == 2 and cert.n_environments == 12
        assert cert.bound == np.sort(gaps[k])[-2]
        assert cert.confidence == pytest.approx(stats.binom.sf(1, 12, 0.3), rel=1e-12)
        assert cert.confidence >= 0.9
        cert.check_consistent()
    run.save(tmp_path, plot=False)
    loaded = CalibrationCertificate.from_json(tmp_path / "certificate_np200.json")  # gaps.npz
    assert loaded.rank == 2 and loaded.bound == run.certificates[200].bound


def test_unreachable_confidence_is_refused_before_any_work(tmp_path, fast_kwargs):
    ckpt = tmp_path / "ckpt.jsonl"
    with pytest.raises(ConfidenceUnreachableError, match="R = 5 environments"):
        run_calibration(5, 100, 0.01, confidence=0.99, checkpoint=ckpt, **fast_kwargs)
    assert not ckpt.exists()


def test_cli_calibrate_confidence_and_plan_table(tmp_path, capsys, monkeypatch):
    out = tmp_path / "cal"
    # R = 8 at epsilon 0.3: P[Bin(8, .3) >= 2] = 0.745 >= 0.7 > P[... >= 3] = 0.448
    rc = main(["calibrate", "--environments", "8", "--samples", "100", "--epsilon", "0.3",
               "--confidence", "0.7", "--out", str(out), *FAST_CLI])
    assert rc == 0
    text = capsys.readouterr().out
    assert "rank 2 of R = 8 environments (rank from R)" in text
    d = json.loads((out / "certificate_np100.json").read_text())
    assert d["rank"] == 2 and d["confidence"] == pytest.approx(stats.binom.sf(1, 8, 0.3))
    with np.load(out / "gaps.npz", allow_pickle=False) as z:
        assert d["bound"] == np.sort(z["gaps"][0])[-2]

    monkeypatch.chdir(tmp_path)  # no ./nmpc-gap-calibration here: the cost is an estimate
    assert main(["plan", "--epsilon", "0.01", "--confidence", "0.99"]) == 0
    text = capsys.readouterr().out
    for row in ("| 459 | 1 |", "| 1000 | 3 |", "| 3000 | 18 |", "| 5000 | 34 |", "| 10000 | 78 |"):
        assert row in text
    assert "cost: estimate" in text
    assert main(["plan", "--epsilon", "0.01", "--confidence", "0.99", "--certificate",
                 str(out / "certificate_np100.json")]) == 0
    text = capsys.readouterr().out
    per_env = d["timing"]["wall_seconds"] / d["timing"]["environments_computed"]
    assert f"cost: measured: {per_env * 1e3:.1f} ms wall per environment" in text


def test_cli_calibrate_rank_derives_r_and_refuses_unreachable(tmp_path, capsys):
    out = tmp_path / "cal"
    rc = main(["calibrate", "--samples", "100", "--epsilon", "0.3", "--confidence", "0.9",
               "--rank", "2", "--out", str(out), *FAST_CLI])
    assert rc == 0
    assert "rank 2 of R = 12 environments (R from rank)" in capsys.readouterr().out
    assert json.loads((out / "certificate_np100.json").read_text())["n_environments"] == 12

    bad = tmp_path / "bad"
    rc = main(["calibrate", "--environments", "5", "--confidence", "0.99", "--out", str(bad),
               *FAST_CLI])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--confidence/--rank/--environments: confidence 0.99 is not reachable with R = 5" in err
    assert not (bad / "checkpoint.jsonl").exists()


def test_reproduce_nmpc_quick_reports_the_tight_setting(tmp_path):
    from nmpc_gap.experiments import nmpc

    nmpc.run(tmp_path, quick=True, progress=False)
    d = json.loads(next(tmp_path.rglob("nmpc.json")).read_text())
    rows = d["tight_rows"]
    assert [r["n_samples"] for r in rows] == [200, 300, 500]
    for r in rows:  # R = 60 at confidence 0.1: rank 2 (P[Bin(60, .01) >= 2] = 0.121)
        assert (r["n_environments"], r["rank"]) == (60, 2)
        assert r["confidence"] == pytest.approx(stats.binom.sf(1, 60, 0.01))
        assert 0.0 <= r["fraction_under"] <= 1.0
    certs = sorted(p.name for p in tmp_path.rglob("certificate_tight_np*.json"))
    assert certs == [f"certificate_tight_np{n}.json" for n in (200, 300, 500)]
    md = next(tmp_path.rglob("nmpc.md")).read_text()
    assert "### Tight setting: R = 60, rank k at confidence 0.1" in md
    assert "--confidence 0.1" in md
