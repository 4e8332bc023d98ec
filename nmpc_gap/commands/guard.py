"""What keeps a long command safe to stop and to run twice: one run per output directory, and
SIGTERM / SIGHUP handled like Ctrl-C (the pool is shut down, finished batches are kept)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

__all__ = ["LOCK_NAME", "output_lock", "sigterm_as_interrupt"]

LOCK_NAME = ".nmpc-gap-run.lock"
"""The lock file a command holds in its output directory while it runs."""


@contextlib.contextmanager
def output_lock(flag: str, out: Path) -> Iterator[None]:
    """Create ``out`` and hold its exclusive lock; a second run is refused naming ``flag``
    (:class:`~nmpc_gap.calibration.files.RunLockedError`, exit status 2)."""
    from nmpc_gap.calibration.files import RunLockedError, exclusive_lock

    out.mkdir(parents=True, exist_ok=True)
    try:
        lock = exclusive_lock(out / LOCK_NAME, str(out))
        lock.__enter__()
    except RunLockedError as exc:
        raise RunLockedError(f"{flag}: {exc}") from None
    try:
        yield
    finally:
        lock.__exit__(None, None, None)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM and SIGHUP raise :class:`~nmpc_gap.calibration.executors.Terminated` (a
    KeyboardInterrupt) in the main thread for the block, so they stop a run as Ctrl-C does."""
    from nmpc_gap.calibration.executors import interrupt_on_signals

    with interrupt_on_signals(force=True):
        yield
