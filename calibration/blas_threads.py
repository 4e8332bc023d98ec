"""One BLAS thread while a family's reference is polished (no dependency, Linux only).

:func:`scipy.optimize.minimize` (L-BFGS-B) calls BLAS on tiny vectors in every iteration; with
OpenBLAS's thread pool awake on a loaded machine each call costs milliseconds (a bicycle
reference took 0.34 s instead of 0.04 s on 2 busy cores). :func:`single_blas_thread` sets every
loaded OpenBLAS to one thread and restores the previous count on exit, as threadpoolctl does;
where no OpenBLAS is found (or not on Linux) it does nothing. Results do not depend on it.
"""

from __future__ import annotations

import contextlib
import ctypes
import sys
from collections.abc import Iterator
from functools import cache

__all__ = ["single_blas_thread"]

_SUFFIXES = ("", "64_")
_PREFIXES = ("scipy_openblas", "openblas")


@cache
def _openblas() -> tuple[tuple[object, object], ...]:
    """``(get, set)`` thread-count functions of every loaded OpenBLAS."""
    if not sys.platform.startswith("linux"):
        return ()
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({line.split()[-1] for line in fh
                            if "openblas" in line.lower() and line.rstrip().endswith(".so")})
    except OSError:
        return ()
    found = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in _PREFIXES:
            for suffix in _SUFFIXES:
                get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                put = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    found.append((get, put))
                    break
            else:
                continue
            break
    return tuple(found)


@contextlib.contextmanager
def single_blas_thread() -> Iterator[None]:
    """Run the body with one OpenBLAS thread (previous counts restored)."""
    libs = _openblas()
    before = [int(get()) for get, _ in libs]  # type: ignore[operator]
    for _, put in libs:
        put(1)  # type: ignore[operator]
    try:
        yield
    finally:
        for (_, put), n in zip(libs, before, strict=True):
            put(n)  # type: ignore[operator]
