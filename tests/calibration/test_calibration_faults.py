"""Faults during a calibration run and argument errors of the Python API.

A pool worker that dies is replaced (the certificate is the one of an undisturbed run); one
that keeps dying stops the run with a message saying how to resume. Bad arguments are refused
before any file is touched, and the pool never has more workers than batches.

Killing a worker: the pool's task is ``environments.run_environments``, pickled by reference,
which looks ``compute_environment`` up in its module at call time. The tests replace that
function with ``monkeypatch`` before the pool forks its workers (Linux), so the workers run the
replacement; no hook exists in the library.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import pytest

from nmpc_gap.calibration import calibrate, environments, run_calibration
from nmpc_gap.calibration.driver import execute
from nmpc_gap.calibration.executors import (
    CPU_OVERSUBSCRIPTION,
    POOL_RETRIES,
    WorkerCrashError,
    available_cpus,
    pool_size,
)
from nmpc_gap.calibration.spec import make_spec

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="forked workers inherit the monkeypatched function")


def _quick_record(spec: Any, index: int) -> dict[str, Any]:
    """A failed-environment record, instantly (for tests about the machinery, not the gaps)."""
    return {"index": index, "ok": False, "reason": "test record", "seconds": 0.0}


def _ok_record(spec: Any, index: int) -> dict[str, Any]:
    """A successful record without content (only the machinery looks at it)."""
    return {"index": index, "ok": True, "reason": None, "seconds": 0.0}


def _without_timing(cert: Any) -> dict[str, Any]:
    d = cert.to_dict()
    d.pop("timing")
    return d


def test_a_worker_killed_once_is_replaced_and_the_certificate_is_unchanged(
        tmp_path, monkeypatch, fast_kwargs):
    R = 4
    undisturbed = calibrate(R, 300, 0.1, seed=7, workers=1, **fast_kwargs)
    marker = tmp_path / "killed"
    real = environments.compute_environment

    def dies_once(spec: Any, index: int) -> dict[str, Any]:
        if index == 2 and not marker.exists():
            marker.write_text("worker killed here")
            os._exit(1)
        return real(spec, index)

    monkeypatch.setattr(environments, "compute_environment", dies_once)
    with pytest.warns(RuntimeWarning, match="worker process died.*fresh pool"):
        run = run_calibration(R, 300, 0.1, seed=7, workers=2, batch_size=1,
                              checkpoint=tmp_path / "ck.jsonl", **fast_kwargs)
    assert marker.exists()
    assert _without_timing(run.certificate) == _without_timing(undisturbed)
    assert run.certificate.failures == 0


@pytest.mark.parametrize("n_environments", [6, 1])  # 1: a single batch, a one-worker pool
def test_a_worker_that_keeps_dying_stops_the_run_and_resume_continues(n_environments, tmp_path,
                                                                       monkeypatch):
    spec = make_spec(n_environments, 300)
    deaths = tmp_path / "deaths"

    def index_3_kills(spec: Any, index: int) -> dict[str, Any]:
        if index == 3 % n_environments:
            with deaths.open("a") as fh:
                fh.write("x")
            os._exit(1)
        return _quick_record(spec, index)

    monkeypatch.setattr(environments, "compute_environment", index_3_kills)
    ckpt = tmp_path / "ck.jsonl"
    with pytest.warns(RuntimeWarning, match="worker process died"), \
            pytest.raises(WorkerCrashError, match="--resume") as info:
        execute(spec, workers=2, batch_size=1, checkpoint=ckpt, progress=False)
    assert deaths.read_text() == "x" * (POOL_RETRIES + 1)
    assert f"died {POOL_RETRIES + 1} times" in str(info.value) and str(ckpt) in str(info.value)
    assert isinstance(info.value, ChildProcessError)  # the CLI prints it as one line, exit 1
    kept = len(ckpt.read_text().splitlines()) - 1
    assert kept <= n_environments - 1  # finished batches were checkpointed before the stop

    monkeypatch.setattr(environments, "compute_environment", _ok_record)
    records, timing = execute(spec, workers=2, batch_size=1, checkpoint=ckpt, progress=False)
    assert [r["index"] for r in records] == list(range(n_environments))
    # the checkpoint's records were failed ones (_quick_record): --resume computes them again
    assert timing["environments_resumed"] == 0 and all(r["ok"] for r in records)
    assert kept >= 0


def test_the_pool_has_no_more_workers_than_batches(monkeypatch):
    monkeypatch.setattr(environments, "compute_environment", _quick_record)
    spec = make_spec(3, 300)
    _, timing = execute(spec, workers=1000, batch_size=1, progress=False)
    n = min(3, CPU_OVERSUBSCRIPTION * available_cpus())  # 3 batches
    assert timing["executor"] == f"process pool ({n} workers, 1000 requested)"
    # one batch: still a (one-worker) pool, so a crashing environment cannot end this process
    _, timing = execute(spec, workers=1000, batch_size=3, progress=False)
    assert timing["executor"] == "process pool (1 workers, 1000 requested)"
    assert pool_size(1000, 4) == min(4, CPU_OVERSUBSCRIPTION * available_cpus())
    assert pool_size(1000, 10**6) == CPU_OVERSUBSCRIPTION * available_cpus()
    assert pool_size(2, 10) == 2


@pytest.mark.parametrize("bad", [{"workers": 0}, {"workers": -3}, {"batch_size": 0},
                                 {"batch_size": 2.5}, {"progress": "no"}, {"resume": "yes"}])
def test_bad_arguments_leave_an_existing_checkpoint_byte_identical(bad, tmp_path, monkeypatch,
                                                                   fast_kwargs):
    monkeypatch.setattr(environments, "compute_environment", _quick_record)
    ckpt = tmp_path / "checkpoint.jsonl"
    ckpt.write_bytes(b'{"kind": "whatever was here"}\n')
    before = ckpt.read_bytes()
    options = {**fast_kwargs, "resume": False, **bad}
    with pytest.raises((ValueError, TypeError), match=next(iter(bad))):
        run_calibration(3, 300, 0.1, checkpoint=ckpt, **options)
    assert ckpt.read_bytes() == before


@pytest.mark.parametrize("epsilon", [1.0, 1, 0.0, -0.1, float("nan"), float("inf")])
def test_epsilon_outside_the_open_unit_interval_is_refused(epsilon, fast_kwargs):
    with pytest.raises(ValueError, match=r"epsilon must be in \(0, 1\)"):
        calibrate(3, 300, epsilon, **fast_kwargs)
    with pytest.raises(ValueError, match=r"epsilon must be in \(0, 1\)"):
        run_calibration(3, [200, 300], epsilon, **fast_kwargs)


def test_a_valid_checkpoint_path_is_not_created_by_a_refused_run(tmp_path, fast_kwargs):
    ckpt = Path(tmp_path / "new" / "checkpoint.jsonl")
    with pytest.raises(ValueError, match="batch_size"):
        run_calibration(3, 300, 0.1, checkpoint=ckpt, batch_size=0, **fast_kwargs)
    assert not ckpt.parent.exists()


def test_resume_retries_a_failed_environment(tmp_path, monkeypatch):
    """Issue 25, finding 9: a failed record in a checkpoint is computed again by --resume (a
    transient failure heals; a deterministic one fails the same way again), and the
    replacement line is what a later resume reads."""
    spec = make_spec(4, 300)
    failed_once: list[int] = []

    def fails_once(spec: Any, index: int) -> dict[str, Any]:
        if index == 2 and not failed_once:
            failed_once.append(index)
            return {"index": 2, "ok": False, "reason": "transient", "seconds": 0.0}
        return _ok_record(spec, index)

    monkeypatch.setattr(environments, "compute_environment", fails_once)
    ckpt = tmp_path / "ck.jsonl"
    records, _ = execute(spec, workers=1, checkpoint=ckpt, progress=False)
    assert not records[2]["ok"]
    records, timing = execute(spec, workers=1, checkpoint=ckpt, progress=False)
    assert records[2]["ok"] and timing["environments_resumed"] == 3
    assert timing["environments_computed"] == 1
    records, timing = execute(spec, workers=1, checkpoint=ckpt, progress=False)
    assert all(r["ok"] for r in records) and timing["environments_resumed"] == 4
