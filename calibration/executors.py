"""Where calibration batches run: in-process, a process pool, or any Executor (Dask included).

The calibration submits *batches* of environment indices (tens to hundreds of environments per
task, never one task per environment) through the :class:`concurrent.futures.Executor`
interface. One argument, ``workers``, says where (the scipy convention):

* ``workers=None`` or ``1``: in this process (no pickling, easiest to debug);
* ``workers=N`` (``-1`` = every CPU this process may use): a
  :class:`~concurrent.futures.ProcessPoolExecutor` of at most N workers: never more than there
  are batches to run, nor than :data:`CPU_OVERSUBSCRIPTION` times the available CPUs. On Linux
  its workers are forked (so a plain script needs no ``if __name__ == "__main__"`` guard) right
  when the pool is opened, before any progress-bar thread exists; elsewhere they are spawned
  (the guard is then required, as for any process pool). Workers ignore SIGINT, so Ctrl-C is
  handled once, by the parent, which cancels queued batches and terminates the workers; while
  a pool made here is open, SIGTERM and SIGHUP do the same (:func:`interrupt_on_signals`,
  unless the program installed its own handler). No orphans: each worker runs in its own
  process group (a terminal's Ctrl-C reaches the parent only) and dies with its parent even
  after a SIGKILL (``PR_SET_PDEATHSIG`` on Linux, and a thread that polls the parent's pid
  everywhere). A worker that dies (killed, out of memory) breaks the pool; the driver re-runs
  the unfinished batches on a fresh pool, at most :data:`POOL_RETRIES` times, then raises
  :class:`WorkerCrashError`;
* ``workers=<Executor>``: any executor you own (a process pool,
  ``dask.distributed.Client(...).get_executor()``, :class:`DaskExecutor`, an MPI pool ...); it
  is used, not shut down.

:class:`DaskExecutor` connects to a Dask distributed scheduler by address (what the CLI's
``--scheduler ADDRESS`` uses) within a timeout; Dask is imported only then.

Results are independent of the choice: each environment derives its randomness from
``(seed, index)`` alone and results are ordered by index.
"""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from typing import Any

from nmpc_gap.certify._validation import check_positive_float

__all__ = [
    "CPU_OVERSUBSCRIPTION",
    "POOL_RETRIES",
    "WorkerCrashError",
    "Terminated",
    "interrupt_on_signals",
    "available_cpus",
    "load_average",
    "resolve_workers",
    "pool_size",
    "worker_count",
    "open_executor",
    "describe_executor",
    "DaskExecutor",
    "probe_scheduler",
    "run_batches",
    "make_batches",
]

CPU_OVERSUBSCRIPTION = 4
"""A pool made for ``workers=N`` has at most this many workers per available CPU."""

POOL_RETRIES = 2
"""How many times unfinished batches are re-run on a fresh pool after a worker died."""


class WorkerCrashError(ChildProcessError):
    """A worker process died on every attempt (or in a pool the caller owns): the run stopped.

    Finished batches were handed on (checkpointed) before; the message says how to resume.
    """


class Terminated(KeyboardInterrupt):
    """SIGTERM / SIGHUP received during a run (handled like Ctrl-C; ``signum`` says which)."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"signal {signal.Signals(signum).name}")
        self.signum = signum


_STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def interrupt_on_signals(*, force: bool = False) -> Iterator[None]:
    """For the block, SIGTERM and SIGHUP raise :class:`Terminated` in the main thread, so the
    run stops as on Ctrl-C (queued batches cancelled, the pool's workers terminated, finished
    batches kept). A handler the program set itself is left alone unless ``force``; off the
    main thread this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {}
    for sig in _STOP_SIGNALS:
        current = signal.getsignal(sig)
        if force or current in (signal.SIG_DFL, None):
            saved[sig] = current
            signal.signal(sig, _raise_terminated)
    try:
        yield
    finally:
        for sig, old in saved.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)


def _die_with_parent(parent: int) -> None:
    """In a worker: end this process when ``parent`` dies (even by SIGKILL)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_SECONDS)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="nmpc-gap-parent-watchdog", daemon=True).start()


PARENT_POLL_SECONDS = 1.0
"""How often a worker checks that its parent is alive (the fallback of PR_SET_PDEATHSIG)."""


def available_cpus() -> int:
    """CPUs this process may run on (``sched_getaffinity`` where available)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (None where the system has none)."""
    return list(os.getloadavg()) if hasattr(os, "getloadavg") else None


def resolve_workers(workers: int | None, *, name: str = "workers") -> int:
    """``None`` -> 1, ``-1`` -> every available CPU, ``N >= 1`` -> N (``name`` in errors)."""
    if workers is None:
        return 1
    if isinstance(workers, bool) or not isinstance(workers, int):
        raise TypeError(f"{name} must be an integer, None or a concurrent.futures.Executor, "
                        f"got {workers!r}")
    if workers == -1:
        return available_cpus()
    if workers < 1:
        raise ValueError(f"{name} must be >= 1 or -1 (all CPUs), got {workers}")
    return workers


def pool_size(workers: int | None, n_batches: int) -> int:
    """Processes a pool for ``workers`` gets when it runs ``n_batches`` batches: the request,
    capped at ``n_batches`` and at :data:`CPU_OVERSUBSCRIPTION` times the available CPUs (at
    least 1)."""
    n = resolve_workers(workers)
    return max(1, min(n, n_batches, CPU_OVERSUBSCRIPTION * available_cpus()))


def worker_count(workers: int | Executor | None) -> int:
    """Processes :func:`open_executor` starts for ``workers`` (0 for a caller's executor)."""
    return 0 if isinstance(workers, Executor) else resolve_workers(workers)


def _worker_init(parent: int) -> None:
    # the parent handles Ctrl-C (cancels, checkpoints, terminates us); one thread per worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in _STOP_SIGNALS:  # not the parent's interrupt_on_signals handler
        signal.signal(sig, signal.SIG_DFL)
    with contextlib.suppress(OSError, AttributeError):
        os.setpgid(0, 0)  # own process group: a terminal's Ctrl-C goes to the parent only
    _die_with_parent(parent)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _noop() -> None:
    return None


def _pool(n: int) -> ProcessPoolExecutor:
    method = "fork" if sys.platform.startswith("linux") else "spawn"
    ctx = multiprocessing.get_context(method)
    pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(),))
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
def open_executor(workers: int | Executor | None = None, *, n_batches: int | None = None
                  ) -> Iterator[tuple[Executor | None, str]]:
    """Yield ``(executor or None for in-process, description)``; a pool made here is cleaned up.

    With ``n_batches``, a pool gets at most that many workers (see :func:`pool_size`).
    """
    if isinstance(workers, Executor):
        yield workers, describe_executor(workers)
        return
    requested = resolve_workers(workers)
    if requested == 1:
        yield None, "serial (in-process)"
        return
    # a pool even when capped to one worker: a crash in a worker must not end this process
    n = requested if n_batches is None else pool_size(workers, n_batches)
    pool = _pool(n)
    capped = "" if n == requested else f", {requested} requested"
    try:
        with interrupt_on_signals():
            yield pool, f"process pool ({n} workers{capped})"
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


async def _identity(address: str, timeout: float) -> Any:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def probe_scheduler(address: str, timeout: float) -> None:
    """Raise :class:`ConnectionError` unless a Dask scheduler answers at ``address`` within
    ``timeout`` seconds.

    ``dask.distributed.Client`` alone does not bound every failure: a server that accepts and
    stays silent keeps its handshake waiting, and one that answers something else (a proxy's
    ``HTTP/1.1 ...`` read as a frame length asks for 3 EiB) fails with a MemoryError. The probe
    asks for the server's identity on its own event loop, in a thread, with one deadline.
    """
    outcome: dict[str, Any] = {}

    def probe() -> None:
        try:
            outcome["reply"] = asyncio.run(asyncio.wait_for(_identity(address, timeout),
                                                            timeout))
        except BaseException as exc:  # noqa: BLE001 - reported with the address
            outcome["error"] = exc

    thread = threading.Thread(target=probe, name="nmpc-gap-scheduler-probe", daemon=True)
    thread.start()
    thread.join(timeout + 2.0)
    exc = outcome.get("error")
    if thread.is_alive() or isinstance(exc, (asyncio.TimeoutError, TimeoutError)):
        raise ConnectionError(f"no Dask scheduler answered at {address} within {timeout:g} s")
    if exc is not None:
        raise ConnectionError(f"no Dask scheduler at {address} "
                              f"({type(exc).__name__}: {exc})") from None
    reply = outcome.get("reply")
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        raise ConnectionError(f"{address} answered, but it is not a Dask scheduler (identity "
                              f"{kind or type(reply).__name__!r})")


class DaskExecutor(Executor):
    """A Dask distributed cluster as a :class:`concurrent.futures.Executor`.

    Connects ``dask.distributed.Client(address)`` and submits through its ``get_executor()``;
    :meth:`shutdown` (or leaving a ``with`` block) closes the client. Needs
    ``dask[distributed]`` (``pip install 'nmpc-gap[distributed]'``). An address where no Dask
    scheduler answers within ``timeout`` seconds (nothing listening, or another server) raises
    :class:`ConnectionError` naming the address.

    Example::

        with DaskExecutor("tcp://10.0.0.5:8786") as ex:
            run = run_calibration(459, 300, workers=ex)
    """

    def __init__(self, address: str, *, timeout: float = 10.0) -> None:
        if not isinstance(address, str) or not address:
            raise TypeError(f"address must be a non-empty string, got {address!r}")
        timeout = check_positive_float("timeout", timeout)
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ValueError("scheduler needs dask[distributed] (pip install "
                             "'nmpc-gap[distributed]')") from exc
        self.address = address
        probe_scheduler(address, timeout)
        try:
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except Exception as exc:  # noqa: BLE001 - reported with the address
            raise ConnectionError(f"cannot connect to the Dask scheduler at {address} "
                                  f"({type(exc).__name__}: {exc})") from None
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
