"""``nmpc-gap calibrate`` / ``validate`` / ``bench calibration`` on tiny settings; cheap imports."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nmpc_gap.arena.waypoint import PercentileMPC
from nmpc_gap.commands.main import main

REQUIRED = ("schema_version", "bound", "epsilon", "confidence", "n_environments", "n_samples",
            "config_hash", "failures")


def test_cli_calibrate_and_validate(tmp_path, capsys):
    out = tmp_path / "cal"
    rc = main(["calibrate", "--environments", "8", "--samples", "200", "300", "--out", str(out),
               "--workers", "1", "--reference-samples", "300", "--top-k", "1",
               "--dense-check", "0.2", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "per-step optimality gap <=" in text and "certificate_np300.json" in text
    for n in (200, 300):
        d = json.loads((out / f"certificate_np{n}.json").read_text())
        for key in REQUIRED:
            assert key in d, key
        assert d["n_samples"] == n and d["n_environments"] == 8 and d["failures"] == 0
    with np.load(out / "gaps.npz", allow_pickle=False) as z:
        assert z["gaps"].shape == (2, 8)
    assert (out / "calibration_gaps.png").stat().st_size > 0
    assert (out / "checkpoint.jsonl").exists()
    assert PercentileMPC.from_certificate(out / "certificate_np300.json").config.n_samples == 300

    # --resume from a finished checkpoint recomputes nothing and writes the same certificate
    before = json.loads((out / "certificate_np300.json").read_text())
    assert main(["calibrate", "--environments", "8", "--samples", "200", "300", "--out",
                 str(out), "--workers", "1", "--reference-samples", "300", "--top-k", "1",
                 "--dense-check", "0.2", "--no-progress", "--resume"]) == 0
    after = json.loads((out / "certificate_np300.json").read_text())
    before.pop("timing")
    after.pop("timing")
    assert before == after

    vout = tmp_path / "val"
    rc = main(["validate", str(out / "certificate_np200.json"), str(out / "certificate_np300.json"),
               "--environments", "10", "--out", str(vout), "--workers", "1", "--no-progress"])
    assert rc in (0, 1)  # R = 8 certifies little; the command's job is to report it
    text = capsys.readouterr().out
    assert "Clopper-Pearson" in text
    d = json.loads((vout / "validation_np300.json").read_text())
    assert d["n_environments"] == 10 and len(d["interval"]) == 2
    assert (vout / "validation_gaps.png").exists()


def test_cli_scheduler_runs_on_a_dask_cluster(tmp_path, capsys):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        rc = main(["calibrate", "--environments", "3", "--samples", "300", "--out",
                   str(tmp_path), "--scheduler", cluster.scheduler_address,
                   "--reference-samples", "300", "--top-k", "1", "--dense-check", "0",
                   "--no-progress"])
    assert rc == 0
    assert f"dask {cluster.scheduler_address} (1 workers)" in capsys.readouterr().out


def test_cli_errors_are_clear(tmp_path, capsys):
    rc = main(["calibrate", "--environments", "3", "--epsilon", "2", "--out", str(tmp_path),
               "--no-progress", "--workers", "1"])
    assert rc == 2
    assert "--epsilon must be in (0, 1), got 2.0" in capsys.readouterr().err


def test_registration_is_cheap(fresh_imports):
    loaded = fresh_imports(
        "from nmpc_gap.commands.main import build_parser; build_parser(); "
        "import nmpc_gap.calibration",
        ("casadi", "gymnasium", "matplotlib", "dask", "distributed"))
    assert loaded == []


def test_bench_quick_report_shape(monkeypatch):
    import importlib

    bench = importlib.import_module("nmpc_gap.bench.calibration")
    fake = {"machine": {"cpu": "x", "cores": "2", "python": "3", "numpy": "2"},
            "available_cpus": 2, "quick": True, "n_environments": 60, "load_before": [1, 1, 1],
            "calibration_seconds_1_worker": 4.0, "calibration_seconds_2_workers": 2.2,
            "speedup": 1.8, "identical_certificates": True, "bound": 0.03, "confidence": 0.45,
            "seconds_per_environment": 0.05, "dense_checked": 6, "dense_beaten": 0,
            "dense_max_beaten_by": 0.0, "ipopt": {"solves": 10, "failures": 2, "statuses": {}},
            "validation_environments": 100, "validation_seconds": 3.0,
            "validation_rate": 33.3, "validation_50000_extrapolated_seconds": 1500.0,
            "validation_fraction_under": 0.99, "validation_cutoff": 0.02,
            "load_after": [1, 1, 1]}
    md = bench.report(fake)
    assert "| speed-up 1 -> 2 workers | 1.80x |" in md and "nmpc-gap bench calibration" in md
