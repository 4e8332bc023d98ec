"""Where calibration batches run: in-process, a process pool, or any Executor (Dask included).

The calibration submits *batches* of environment indices (tens to hundreds of environments per
task, never one task per environment) through the :class:`concurrent.futures.Executor`
interface. One argument, ``workers``, says where (the scipy convention):

* ``workers=None`` or ``1``: in this process (no pickling, easiest to debug);
* ``workers=N`` (``-1`` = every CPU this process may use): a
  :class:`~concurrent.futures.ProcessPoolExecutor`. On Linux its workers are forked (so a plain
  script needs no ``if __name__ == "__main__"`` guard) right when the pool is opened, before
  any progress-bar thread exists; elsewhere they are spawned (the guard is then required, as for
  any process pool). Workers ignore SIGINT, so Ctrl-C is handled once, by the parent, which
  cancels queued batches and terminates the workers;
* ``workers=<Executor>``: any executor you own (a process pool,
  ``dask.distributed.Client(...).get_executor()``, :class:`DaskExecutor`, an MPI pool ...); it
  is used, not shut down.

:class:`DaskExecutor` connects to a Dask distributed scheduler by address (what the CLI's
``--scheduler ADDRESS`` uses); Dask is imported only then.

Results are independent of the choice: each environment derives its randomness from
``(seed, index)`` alone and results are ordered by index.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from typing import Any

__all__ = [
    "available_cpus",
    "load_average",
    "resolve_workers",
    "worker_count",
    "open_executor",
    "describe_executor",
    "DaskExecutor",
    "run_batches",
    "make_batches",
]


def available_cpus() -> int:
    """CPUs this process may run on (``sched_getaffinity`` where available)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (None where the system has none)."""
    return list(os.getloadavg()) if hasattr(os, "getloadavg") else None


def resolve_workers(workers: int | None) -> int:
    """``None`` -> 1, ``-1`` -> every available CPU, ``N >= 1`` -> N."""
    if workers is None:
        return 1
    if isinstance(workers, bool) or not isinstance(workers, int):
        raise TypeError(f"workers must be an integer, None or a concurrent.futures.Executor, "
                        f"got {workers!r}")
    if workers == -1:
        return available_cpus()
    if workers < 1:
        raise ValueError(f"workers must be >= 1 or -1 (all CPUs), got {workers}")
    return workers


def worker_count(workers: int | Executor | None) -> int:
    """Processes :func:`open_executor` starts for ``workers`` (0 for a caller's executor)."""
    return 0 if isinstance(workers, Executor) else resolve_workers(workers)


def _worker_init() -> None:
    # the parent handles Ctrl-C (cancels, checkpoints, terminates us); one thread per worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _noop() -> None:
    return None


def _pool(n: int) -> ProcessPoolExecutor:
    method = "fork" if sys.platform.startswith("linux") else "spawn"
    ctx = multiprocessing.get_context(method)
    pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init)
    # a fork-context pool forks all its workers at the first submit: do it now, while this
    # process has no extra threads (tqdm's monitor, the pool's own manager thread)
    pool.submit(_noop).result()
    return pool


def _terminate_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool we created right away (on interrupt): cancel queued work, end workers."""
    pool.shutdown(wait=False, cancel_futures=True)
    procs = getattr(pool, "_processes", None) or {}
    for p in list(procs.values()):
        with contextlib.suppress(Exception):
            p.terminate()
    for p in list(procs.values()):
        with contextlib.suppress(Exception):
            p.join(timeout=5)


@contextlib.contextmanager
def open_executor(workers: int | Executor | None = None
                  ) -> Iterator[tuple[Executor | None, str]]:
    """Yield ``(executor or None for in-process, description)``; a pool made here is cleaned up."""
    if isinstance(workers, Executor):
        yield workers, describe_executor(workers)
        return
    n = resolve_workers(workers)
    if n == 1:
        yield None, "serial (in-process)"
        return
    pool = _pool(n)
    try:
        yield pool, f"process pool ({n} workers)"
    except BaseException:
        _terminate_pool(pool)
        raise
    else:
        pool.shutdown(wait=True)


def describe_executor(executor: Executor) -> str:
    """How the timing records name a caller's executor."""
    if isinstance(executor, DaskExecutor):
        return executor.description
    return f"{type(executor).__name__} (caller's)"


class DaskExecutor(Executor):
    """A Dask distributed cluster as a :class:`concurrent.futures.Executor`.

    Connects ``dask.distributed.Client(address)`` and submits through its ``get_executor()``;
    :meth:`shutdown` (or leaving a ``with`` block) closes the client. Needs
    ``dask[distributed]`` (``pip install 'nmpc-gap[distributed]'``).

    Example::

        with DaskExecutor("tcp://10.0.0.5:8786") as ex:
            run = run_calibration(459, 300, workers=ex)
    """

    def __init__(self, address: str) -> None:
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ValueError("scheduler needs dask[distributed] (pip install "
                             "'nmpc-gap[distributed]')") from exc
        self.address = address
        self.client = Client(address)
        self._executor = self.client.get_executor()

    @property
    def description(self) -> str:
        """``dask ADDRESS (N workers)``."""
        n_workers = len(self.client.scheduler_info().get("workers", {}))
        return f"dask {self.address} ({n_workers} workers)"

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        return self._executor.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._executor.shutdown(wait=wait)
        self.client.close()


def make_batches(indices: Sequence[int], batch_size: int) -> list[list[int]]:
    """Consecutive chunks of ``indices`` of at most ``batch_size``."""
    idx = list(indices)
    return [idx[k:k + batch_size] for k in range(0, len(idx), batch_size)]


def run_batches(
    fn: Callable[..., list[dict[str, Any]]],
    args: tuple[Any, ...],
    batches: Sequence[list[int]],
    executor: Executor | None,
    on_result: Callable[[list[dict[str, Any]]], None],
    *,
    max_pending: int | None = None,
) -> None:
    """Run ``fn(*args, batch)`` for every batch; ``on_result(records)`` as each one finishes.

    With an executor, at most ``max_pending`` batches are in flight (default: all), so huge runs
    do not queue every task at once. On an exception or KeyboardInterrupt, pending work is
    cancelled and the exception propagates (finished batches were already handed to
    ``on_result``, i.e. checkpointed).
    """
    if executor is None:
        for b in batches:
            on_result(fn(*args, b))
        return
    todo = list(batches)
    todo.reverse()
    limit = max_pending or len(todo)
    pending: set[Future[Any]] = set()
    try:
        while todo or pending:
            while todo and len(pending) < limit:
                pending.add(executor.submit(fn, *args, todo.pop()))
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                on_result(fut.result())
    except BaseException:
        for fut in pending:
            fut.cancel()
        raise
