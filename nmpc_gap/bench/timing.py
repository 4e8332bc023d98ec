"""Timing helpers shared by ``nmpc-gap bench`` targets (medians over repeats, machine info)."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable

import numpy as np

__all__ = ["time_call", "machine_info"]


def time_call(
    fn: Callable[[], object], *, repeats: int = 200, inner: int = 1, warmup: int = 5
) -> np.ndarray:
    """Wall-clock seconds per call of ``fn`` (``repeats`` samples, each the mean of ``inner``)."""
    for _ in range(warmup):
        fn()
    out = np.empty(repeats)
    clock = time.perf_counter
    for r in range(repeats):
        t0 = clock()
        for _ in range(inner):
            fn()
        out[r] = (clock() - t0) / inner
    return out


def machine_info() -> dict[str, str]:
    """CPU model, core count, Python and numpy versions, for BENCHMARKS.md."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
    }
