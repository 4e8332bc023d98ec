"""The calibration driver: run every environment of a spec, then certify (paper Theorem 3).

:func:`execute` computes (or resumes from a checkpoint) every environment of a
:class:`~nmpc_gap.calibration.spec.RunSpec` in batches on the chosen workers, with a progress
bar; :func:`run_calibration` and :func:`calibrate` are the public entry points on top of it.

Every argument is checked before any file is touched: a bad ``workers`` or ``batch_size`` never
deletes an existing checkpoint. A pool worker that dies (killed, out of memory) costs only its
unfinished batches, which run again on a fresh pool (at most
:data:`~nmpc_gap.calibration.executors.POOL_RETRIES` times); after that
:class:`~nmpc_gap.calibration.executors.WorkerCrashError` says how to resume.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Unpack

import numpy as np

from nmpc_gap.calibration.aggregate import build_certificates
from nmpc_gap.calibration.checkpoint import Checkpoint, key_hash, open_checkpoint
from nmpc_gap.calibration.environments import run_environments
from nmpc_gap.calibration.executors import (
    POOL_RETRIES,
    WorkerCrashError,
    load_average,
    make_batches,
    open_executor,
    pool_size,
    run_batches,
    worker_count,
)
from nmpc_gap.calibration.options import CalibrationOptions, split_options
from nmpc_gap.calibration.ranks import choose_rank
from nmpc_gap.calibration.run import CalibrationRun
from nmpc_gap.calibration.spec import RunSpec, make_spec
from nmpc_gap.certify._validation import check_positive_int, check_probability
from nmpc_gap.mpc.certificate import CalibrationCertificate
from nmpc_gap.reporting import RunEstimate
from nmpc_gap.reporting import progress as progress_bar

__all__ = ["execute", "run_calibration", "calibrate", "default_batch_size"]


def default_batch_size(n_todo: int, n_workers: int) -> int:
    """About 16 batches per worker for load balance (a worker's last batch is the others'
    wait), 8..256 environments each."""
    return int(min(256, max(8, math.ceil(n_todo / max(1, 16 * n_workers)))))


def _check_execution(workers: Any, checkpoint: Any, resume: Any, progress: Any,
                     batch_size: Any) -> int:
    """Validate the :class:`ExecutionOptions` (before any file is touched); the worker count."""
    n_workers = worker_count(workers)
    if batch_size is not None:
        check_positive_int("batch_size", batch_size)
    for name, value in (("resume", resume), ("progress", progress)):
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{name} must be True or False, got {value!r}")
    if checkpoint is not None and not isinstance(checkpoint, (str, os.PathLike)):
        raise TypeError(f"checkpoint must be a path or None, got {checkpoint!r}")
    return n_workers


def _open_checkpoint(spec: RunSpec, checkpoint: str | os.PathLike[str] | None,
                     resume: bool) -> Checkpoint | None:
    if checkpoint is None:
        return None
    return open_checkpoint(checkpoint, spec.key(), spec.n_environments, resume=resume)


def _timing(spec: RunSpec, results: dict[int, dict[str, Any]], todo: list[int], n_done: int,
            description: str, batch_size: int, n_batches: int, wall: float) -> dict[str, Any]:
    computed = [results[i]["seconds"] for i in todo]
    return {
        "wall_seconds": wall,
        "executor": description,
        "batch_size": batch_size,
        "n_batches": n_batches,
        "environments_computed": len(todo),
        "environments_resumed": n_done,
        "seconds_per_environment": float(np.mean(computed)) if computed else None,
        "cpu_seconds_total": float(np.sum(computed)) if computed else 0.0,
        "run_key_hash": key_hash(spec.key()),
        "load_average": load_average(),
    }


def execute(
    spec: RunSpec,
    *,
    workers: int | Executor | None = 1,
    checkpoint: str | os.PathLike[str] | None = None,
    resume: bool = True,
    progress: bool = True,
    batch_size: int | None = None,
    desc: str = "calibrate",
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Compute (or resume) every environment of ``spec``; return ``(records, timing)``.

    The keywords are the :class:`~nmpc_gap.calibration.options.ExecutionOptions`; ``desc``
    labels the progress bar. All of them are checked before the checkpoint is opened (or, with
    ``resume=False``, deleted).
    """
    t0 = time.perf_counter()
    n_workers = _check_execution(workers, checkpoint, resume, progress, batch_size)
    ckpt = _open_checkpoint(spec, checkpoint, resume)
    if ckpt is not None:  # resumed records must be reproducible (checkpoint.spot_check)
        ckpt.spot_check(functools.partial(run_environments, spec))
    # a failed environment is computed again (its record replaced by a later line)
    done = {i: r for i, r in ckpt.records.items() if r.get("ok")} if ckpt is not None else {}
    todo = [i for i in range(spec.n_environments) if i not in done]
    bs = batch_size if batch_size is not None else default_batch_size(len(todo),
                                                                      max(n_workers, 2))
    batches = make_batches(todo, bs)
    results = dict(done)
    n_failed = sum(not r.get("ok") for r in done.values())
    bar: Any = None
    estimate: RunEstimate | None = None

    def on_result(records: list[dict[str, Any]]) -> None:
        nonlocal n_failed
        if ckpt is not None:
            ckpt.append(records)
        for r in records:
            results[int(r["index"])] = r
            n_failed += not r.get("ok")
        bar.update(len(records))
        if estimate is not None:
            estimate.update([r.get("seconds") for r in records])
        if n_failed:
            bar.set_postfix(failed=n_failed)

    def run_some(pending: list[list[int]]) -> str:
        nonlocal bar, estimate
        # the executor first: a forked pool must not inherit the progress bar's thread
        with open_executor(workers, n_batches=len(pending)) as (ex, description):
            bar = progress_bar(desc=desc, enabled=progress, total=spec.n_environments,
                               unit="env", initial=len(results), leave=True)
            try:
                n_pool = pool_size(workers, len(pending)) if n_workers > 1 else 0
                if progress:  # the time per environment and the run's estimate (stderr)
                    estimate = RunEstimate(desc, spec.n_environments, len(results),
                                           parallel=n_pool or n_workers,
                                           write=functools.partial(bar.write, file=sys.stderr))
                    estimate.start(len(pending), bs)
                run_batches(run_environments, (spec,), pending, ex, on_result,
                            max_pending=4 * n_pool if n_pool else None)
            finally:
                bar.close()
        return description

    description = "nothing to compute (all environments resumed)"
    if batches:
        description = _with_fresh_pools(run_some, batches, results, workers, spec, ckpt)
    records = [results[i] for i in range(spec.n_environments)]
    timing = _timing(spec, results, todo, len(done), description, bs, len(batches),
                     time.perf_counter() - t0)
    return records, timing


def _with_fresh_pools(run_some: Callable[[list[list[int]]], str], batches: list[list[int]],
                      results: dict[int, Any], workers: int | Executor | None, spec: RunSpec,
                      ckpt: Checkpoint | None) -> str:
    """``run_some(batches)``; after a worker died, again on the unfinished batches with a fresh
    pool, at most :data:`POOL_RETRIES` times (never for a caller's executor)."""
    pending = batches
    for attempt in range(POOL_RETRIES + 1):
        try:
            return run_some(pending)
        except BrokenProcessPool as exc:
            pending = [b for b in pending if b[0] not in results]
            if isinstance(workers, Executor) or attempt == POOL_RETRIES:
                raise WorkerCrashError(_crash_message(exc, attempt + 1, workers, spec,
                                                      len(results), ckpt)) from exc
            warnings.warn(f"a worker process died ({exc}); running the {len(pending)} "
                          f"unfinished batch(es) again on a fresh pool (retry {attempt + 1} "
                          f"of {POOL_RETRIES})", RuntimeWarning, stacklevel=3)
    raise AssertionError("unreachable")  # pragma: no cover


def _crash_message(exc: BaseException, crashes: int, workers: int | Executor | None,
                   spec: RunSpec, n_finished: int, ckpt: Checkpoint | None) -> str:
    where = ("in the caller's executor, which cannot be restarted here"
             if isinstance(workers, Executor) else f"{crashes} times")
    done = f"{n_finished}/{spec.n_environments} environments finished"
    kept = (f"{done}, kept in the checkpoint {ckpt.path}: run the same command with --resume "
            "(API: resume=True) to continue"
            if ckpt is not None else f"{done} (pass a checkpoint to keep finished work)")
    return f"a worker process died {where} (killed, or out of memory?: {exc}); {kept}"


def run_calibration(
    n_environments: int | None = None,
    n_samples: int | Sequence[int] = 300,
    epsilon: float = 0.01,
    *,
    confidence: float | None = None,
    rank: int | None = None,
    **options: Unpack[CalibrationOptions],
) -> CalibrationRun:
    """Calibrate one or several ``N_p`` on shared environments; return the whole run.

    The arguments are those of :func:`calibrate`, except that ``n_samples`` may be a sequence:
    every ``N_p`` then shares the environments and (at start poses) the references, and the
    run holds one certificate per ``N_p`` (``.certificates[N_p]``), the records, the gaps
    (``.gaps()``) and :meth:`~nmpc_gap.calibration.run.CalibrationRun.save`.
    """
    eps = check_probability("epsilon", epsilon, high_open=True)
    choice = choose_rank(n_environments, eps, confidence, rank)  # refused before any work
    spec_options, execution = split_options(dict(options), "run_calibration")
    spec = make_spec(choice.n_environments, n_samples, **spec_options)
    records, timing = execute(spec, **execution)
    certs = build_certificates(spec, records, eps, timing, rank=choice.rank)
    return CalibrationRun(spec=spec, records=tuple(records), certificates=certs, epsilon=eps,
                          timing=timing)


def calibrate(
    n_environments: int | None = None,
    n_samples: int = 300,
    epsilon: float = 0.01,
    *,
    confidence: float | None = None,
    rank: int | None = None,
    **options: Unpack[CalibrationOptions],
) -> CalibrationCertificate:
    """Certify the percentile MPC's per-step optimality gap over R environments (Theorem 3).

    Parameters
    ----------
    n_environments : int, optional
        R. Default: 459 (the paper's: confidence 0.99 at epsilon 0.01, rank 1), or, with
        ``confidence`` and ``rank``, the smallest R at which that rank reaches the confidence.
    n_samples : int
        N_p of the controller (several: :func:`run_calibration`).
    epsilon : float
        The certified gap holds with probability ``1 - epsilon``; in (0, 1).
    confidence : float, optional
        Required confidence, in (0, 1). The bound is then the ``k``-th largest gap for the
        largest ``k`` with ``P[Bin(R, epsilon) >= k] >= confidence`` (tighter than the
        maximum as R grows: k = 3, 18, 34, 78 at R = 1000, 3000, 5000, 10000 for 0.01 / 0.99).
        Refused (:class:`~nmpc_gap.calibration.ranks.ConfidenceUnreachableError`) when even
        rank 1 misses it. None (default): no requirement, rank 1 (the paper).
    rank : int, optional
        Use this order statistic (1 = the largest gap). With ``confidence``, R defaults to the
        smallest that reaches it (a given R below that is refused). See
        :func:`~nmpc_gap.calibration.ranks.choose_rank`.
    **options
        :class:`~nmpc_gap.calibration.options.CalibrationOptions`: what is computed (``seed``,
        ``states``, ``config``, ``scene_distribution``, ``reference``, ``dense_check``,
        ``closed_loop``, ``family`` = your problem family, see
        :mod:`~nmpc_gap.calibration.family`) and how (``workers`` = an int or any
        :class:`concurrent.futures.Executor`, ``checkpoint``, ``resume``, ``progress``,
        ``batch_size``).

    Returns
    -------
    CalibrationCertificate

    Examples
    --------
    >>> from nmpc_gap.calibration import calibrate
    >>> cert = calibrate(12, 300, progress=False)          # doctest: +SKIP
    >>> cert.bound, cert.confidence                        # doctest: +SKIP
    >>> tight = calibrate(5000, 300, confidence=0.99)      # doctest: +SKIP
    >>> tight.rank, tight.confidence                       # 34, 0.9932  # doctest: +SKIP
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)):
        raise TypeError(f"calibrate takes one N_p (an integer), got n_samples={n_samples!r}; "
                        "use run_calibration for several N_p on shared environments")
    return run_calibration(n_environments, n_samples, epsilon, confidence=confidence,
                           rank=rank, **options).certificate
