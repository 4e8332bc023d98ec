"""What the commands show a person: one progress bar and one Markdown table for the package.

Imports nothing of the package; tqdm is imported only when a bar is made.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

__all__ = ["progress", "fmt", "markdown_table"]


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
