"""Checkpoint / resume: SIGKILL and SIGINT mid-run, corrupted files, configuration mismatch."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from nmpc_gap.calibration import CheckpointError, run_calibration

R = 16
SCRIPT = textwrap.dedent("""
    import importlib, sys, time
    envs = importlib.import_module("nmpc_gap.calibration.environments")
    from nmpc_gap.calibration import DenseCheckSettings, run_calibration
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.reference import ReferenceSettings

    real = envs.compute_environment
    def slow(spec, i):
        time.sleep(0.15)  # make the run long enough to be interrupted; results unchanged
        return real(spec, i)
    envs.compute_environment = slow
    ref = ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3, local_rounds=5,
                            local_samples=24, top_k=2, ipopt=IpoptSettings(max_iter=10))
    run_calibration({R}, [200, 300], 0.01, seed=4, reference=ref,
                    dense_check=DenseCheckSettings(0.25, 20_000), progress=False,
                    checkpoint=sys.argv[1], batch_size=2, workers={workers})
""")


def _kwargs(fast_reference):
    from nmpc_gap.calibration import DenseCheckSettings

    return {"reference": fast_reference, "dense_check": DenseCheckSettings(0.25, 20_000),
            "progress": False}


def _lines(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _interrupt(tmp_path: Path, sig: int, workers: int) -> Path:
    ckpt = tmp_path / "checkpoint.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT.format(R=R, workers=workers),
                             str(ckpt)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while _lines(ckpt) < 3 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        os.kill(proc.pid, sig)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    done = _lines(ckpt) - 1
    assert 2 <= done < R // 2, f"expected an interrupted run, {done} batches in the checkpoint"
    return ckpt


@pytest.fixture(scope="module")
def uninterrupted():
    from nmpc_gap.calibration import DenseCheckSettings
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.reference import ReferenceSettings

    ref = ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3, local_rounds=5,
                            local_samples=24, top_k=2, ipopt=IpoptSettings(max_iter=10))
    return run_calibration(R, [200, 300], 0.01, seed=4, reference=ref,
                           dense_check=DenseCheckSettings(0.25, 20_000), progress=False)


def test_sigkill_then_resume_gives_the_same_certificate(tmp_path, uninterrupted,
                                                        fast_reference):
    ckpt = _interrupt(tmp_path, signal.SIGKILL, workers=1)
    resumed = run_calibration(R, [200, 300], 0.01, seed=4, checkpoint=ckpt,
                              **_kwargs(fast_reference))
    assert resumed.timing["environments_resumed"] >= 4
    for n in (200, 300):
        assert resumed.certificates[n].content() == uninterrupted.certificates[n].content()


def test_sigint_with_process_pool_then_resume(tmp_path, uninterrupted, fast_reference):
    ckpt = _interrupt(tmp_path, signal.SIGINT, workers=2)
    resumed = run_calibration(R, [200, 300], 0.01, seed=4, checkpoint=ckpt, workers=2,
                              **_kwargs(fast_reference))
    assert resumed.timing["environments_resumed"] >= 4
    for n in (200, 300):
        assert resumed.certificates[n].content() == uninterrupted.certificates[n].content()


def _partial(tmp_path: Path, fast_reference) -> Path:
    ckpt = tmp_path / "c.jsonl"
    run_calibration(6, 300, 0.01, seed=4, checkpoint=ckpt, batch_size=2,
                    **_kwargs(fast_reference))
    return ckpt


def test_truncated_last_line_is_discarded_and_recomputed(tmp_path, fast_reference):
    ckpt = _partial(tmp_path, fast_reference)
    full = run_calibration(6, 300, 0.01, seed=4, checkpoint=ckpt, **_kwargs(fast_reference))
    lines = ckpt.read_bytes().split(b"\n")
    ckpt.write_bytes(b"\n".join(lines[:-2]) + b"\n" + lines[-2][: len(lines[-2]) // 2])
    with pytest.warns(RuntimeWarning, match="incomplete last line"):
        again = run_calibration(6, 300, 0.01, seed=4, checkpoint=ckpt,
                                **_kwargs(fast_reference))
    assert again.timing["environments_computed"] == 2
    assert again.certificate.content() == full.certificate.content()


def test_corrupted_checkpoint_is_refused(tmp_path, fast_reference):
    ckpt = _partial(tmp_path, fast_reference)
    lines = ckpt.read_text().split("\n")
    entry = json.loads(lines[1])
    entry["records"][0]["percentile_cost"] = [123.0]  # tampered value, stale hash
    lines[1] = json.dumps(entry)
    ckpt.write_text("\n".join(lines))
    with pytest.raises(CheckpointError, match="corrupted at line 2"):
        run_calibration(6, 300, 0.01, seed=4, checkpoint=ckpt, **_kwargs(fast_reference))
    ckpt.write_text("not json\n")
    with pytest.raises(CheckpointError, match="header"):
        run_calibration(6, 300, 0.01, seed=4, checkpoint=ckpt, **_kwargs(fast_reference))


def test_checkpoint_of_another_configuration_is_refused(tmp_path, fast_reference):
    ckpt = _partial(tmp_path, fast_reference)
    with pytest.raises(CheckpointError, match="seed: checkpoint 4, run 5"):
        run_calibration(6, 300, 0.01, seed=5, checkpoint=ckpt, **_kwargs(fast_reference))
    with pytest.raises(CheckpointError, match="n_environments"):
        run_calibration(7, 300, 0.01, seed=4, checkpoint=ckpt, **_kwargs(fast_reference))
    # starting afresh (resume=False) replaces it
    fresh = run_calibration(6, 300, 0.01, seed=5, checkpoint=ckpt, resume=False,
                            **_kwargs(fast_reference))
    assert fresh.timing["environments_resumed"] == 0
