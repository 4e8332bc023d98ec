"""Atomic writes of the run's output files (a file is either complete or absent), and the
exclusive lock that keeps a second run out of an output directory or checkpoint."""

from __future__ import annotations

import contextlib
import errno
import os
import weakref
from collections.abc import Iterator
from pathlib import Path

import numpy as np

__all__ = ["write_text_atomic", "savez_atomic", "RunLockedError", "FileLock", "exclusive_lock"]


def _write_failed(path: Path, tmp: Path, exc: OSError) -> OSError:
    """Remove the half-written ``tmp`` and return an OSError naming ``path``."""
    with contextlib.suppress(OSError):
        tmp.unlink()
    return OSError(exc.errno, f"{exc.strerror or exc} (writing {path.name})", str(path))


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace`` (on an error,
    e.g. a full disk, the temporary file is removed and the error names ``path``)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError as exc:
        raise _write_failed(path, tmp, exc) from None
    return path


def savez_atomic(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """``np.savez(path, **arrays)`` through a temporary file and ``os.replace``."""
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.npz")
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except OSError as exc:
        raise _write_failed(path, tmp, exc) from None
    return path


class RunLockedError(ValueError):
    """Another run holds the lock of this output directory or checkpoint."""


_HELD: weakref.WeakValueDictionary[str, FileLock] = weakref.WeakValueDictionary()


class FileLock:
    """An exclusive, non-blocking ``flock`` on ``path`` (created), held until :meth:`release`.

    The lock belongs to the open file, so it ends when the process dies however it dies (no
    stale lock after a SIGKILL); the file stays (removing it would race with a new run) and
    holds the owner's pid for the message. Within one process a new lock on a path takes over
    one still held (a run that raised keeps its lock alive in the traceback; a later run of the
    same process is its continuation, e.g. a resume): the lock keeps *other processes* out.
    Where ``fcntl`` is missing (Windows) it is a no-op.
    """

    def __init__(self, path: str | os.PathLike[str], what: str) -> None:
        self.path = Path(path)
        self._fd: int | None = None
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        key = os.path.realpath(self.path)
        previous = _HELD.get(key)
        if previous is not None:
            previous.release()
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunLockedError(f"{what} is in use by another nmpc-gap run (pid {owner}, "
                                     f"lock {self.path}); wait for it to end or use another "
                                     "directory") from None
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        _HELD[key] = self

    def release(self) -> None:
        """Give the lock up (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)

    def __del__(self) -> None:
        self.release()


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike[str], what: str) -> Iterator[FileLock]:
    """Hold a :class:`FileLock` on ``path`` for the ``with`` block."""
    lock = FileLock(path, what)
    try:
        yield lock
    finally:
        lock.release()
