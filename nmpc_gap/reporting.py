"""What the commands show a person: one progress bar, the run's time estimate and one Markdown
table for the package.

Imports nothing of the package; tqdm is imported only when a bar is made.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

__all__ = ["progress", "RunEstimate", "duration", "fmt", "markdown_table"]


def progress(
    iterable: Iterable[Any] | None = None,
    *,
    desc: str,
    enabled: bool = True,
    total: int | None = None,
    unit: str = "it",
    initial: int = 0,
    leave: bool = False,
) -> Any:
    """A ``tqdm.auto`` bar on stderr (a disabled one when ``enabled`` is False).

    Iterate over it, or call ``update(n)`` / ``set_postfix(...)`` / ``close()`` on it as on any
    tqdm bar; a disabled bar accepts the same calls and prints nothing.
    """
    from tqdm.auto import tqdm

    return tqdm(iterable, desc=desc, total=total, unit=unit, initial=initial, leave=leave,
                disable=not enabled, dynamic_ncols=True)


def duration(seconds: float) -> str:
    """``"45 s"``, ``"12 min"``, ``"3.4 h"``, ``"2.1 days"``: a time a person can plan with."""
    s = float(seconds)
    if not math.isfinite(s):
        return "unknown"
    if s < 90:
        return f"{s:.0f} s"
    if s < 90 * 60:
        return f"{s / 60:.0f} min"
    if s < 48 * 3600:
        return f"{s / 3600:.1f} h"
    return f"{s / 86400:.1f} days"


class RunEstimate:
    """The line a long run prints up front and after its first finished batch: the measured
    time per environment and an estimate of the whole run (tqdm's bar shows the running ETA).

    ``parallel`` is the number of worker processes (0 or None: unknown, e.g. a caller's
    executor, when the estimate is the wall-clock rate so far). The estimate is ``remaining x
    (mean seconds per environment) / parallel``; it is written once, with ``write`` (tqdm's
    ``write`` beside a bar; stderr by default).
    """

    def __init__(self, desc: str, total: int, done: int, *, parallel: int | None,
                 write: Callable[[str], Any] | None = None) -> None:
        self.desc, self.total, self.initial = desc, int(total), int(done)
        self.parallel = int(parallel) if parallel else 0
        self._write = write if write is not None else (lambda s: print(s, file=sys.stderr))
        self._t0 = time.perf_counter()
        self._seconds: list[float] = []
        self.line: str | None = None

    def start(self, n_batches: int, batch_size: int) -> str:
        """The line up front: how the run is split, and that an estimate follows."""
        todo = self.total - self.initial
        on = f"{self.parallel} worker processes" if self.parallel > 1 else (
            "1 process" if self.parallel == 1 else "the given executor")
        line = (f"{self.desc}: {todo} environment(s) to compute in {n_batches} batch(es) of up "
                f"to {batch_size} on {on}; the time per environment and an estimate of the "
                "whole run follow the first batch")
        self._write(line)
        return line

    def update(self, seconds: Sequence[float]) -> str | None:
        """Record a finished batch's per-environment seconds; after the first, write (and
        return) the estimate line, later return None."""
        self._seconds.extend(float(x) for x in seconds if x is not None and math.isfinite(x))
        if self.line is not None or not self._seconds:
            return None
        wall = time.perf_counter() - self._t0
        n = len(self._seconds)
        per = float(np.mean(self._seconds))
        left = max(self.total - self.initial - n, 0)
        if self.parallel:
            rest = left * per / self.parallel
            how = f"{per:.3g} s per environment, {self.parallel} in parallel"
        else:
            rest = left * wall / n
            how = f"{wall / n:.3g} s of wall time per environment so far"
        self.line = (f"{self.desc}: first batch of {n} environment(s) in {wall:.1f} s ({how}); "
                     f"estimate for all {self.total}: about {duration(wall + rest)} "
                     f"({duration(rest)} to go)")
        self._write(self.line)
        return self.line


def fmt(x: Any, digits: int = 4) -> str:
    """Compact number formatting for tables: ints as-is, floats with ``digits`` significant."""
    if x is None:
        return "—"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    v = float(x)
    if not math.isfinite(v):
        return str(v)
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{max(digits - 1, 1)}e}"
    return f"{v:.{digits}g}"


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table; cells that are not strings go through :func:`fmt`."""

    def cell(v: Any) -> str:
        s = v if isinstance(v, str) else fmt(v)
        return s.replace("|", "\\|")

    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
