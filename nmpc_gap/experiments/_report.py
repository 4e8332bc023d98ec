"""Shared helpers for the paper reproductions (``nmpc-gap reproduce``).

Contract for a reproduction target (the plug-in point for new targets such as ``nmpc`` or
``bounds``): a module ``nmpc_gap.experiments.<target>`` exposing ::

    run(out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0,
        progress: bool = True) -> dict

which writes ``out_dir/<target>.md`` (a Markdown section starting with a level-2 heading),
``out_dir/<target>.json`` (the numbers, the dict it returns) and any PNG figures into
``out_dir``, and returns that JSON-able dict. :func:`write_outputs` does the writing in one call
and adds a ``meta`` block (target, seed, quick, versions, elapsed time, the command that
reproduces the run). ``nmpc-gap reproduce`` then concatenates the sections into
``out_dir/REPRODUCTION.md``.

Figures use matplotlib's object-oriented API (:class:`matplotlib.figure.Figure` with an Agg
canvas), never ``pyplot``; matplotlib is imported inside the functions only.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import pathlib
import platform
import time
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from nmpc_gap.certify.binomial import clopper_pearson

__all__ = [
    "PAPER",
    "Stages",
    "Timer",
    "clopper_pearson",
    "fmt",
    "markdown_table",
    "new_figure",
    "progress_bar",
    "save_figure",
    "spawn_generators",
    "stream_key",
    "to_jsonable",
    "write_json",
    "write_outputs",
]

PAPER = (
    "Akella & Ames, \"Bounding Optimality Gaps for Non-Convex Optimization Problems: "
    "Applications to Nonlinear Safety-Critical Systems\""
)


class Timer:
    """Wall-clock stopwatch started at construction; ``elapsed`` in seconds."""

    def __init__(self) -> None:
        self._t0 = time.perf_counter()

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self._t0


class Stages:
    """A ``tqdm`` bar over the named stages of an experiment (silent when disabled)."""

    def __init__(self, desc: str, names: Sequence[str], enabled: bool) -> None:
        self._names = list(names)
        self._started = 0
        self._bar = None
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=len(self._names), desc=desc, leave=False, dynamic_ncols=True)

    def start(self, name: str) -> None:
        """Mark the previous stage done and show ``name`` as running."""
        if self._bar is not None:
            if self._started:
                self._bar.update(1)
            self._bar.set_postfix_str(name)
        self._started += 1

    def close(self) -> None:
        if self._bar is not None:
            self._bar.update(self._bar.total - self._bar.n)
            self._bar.close()


def spawn_generators(seed: int | Sequence[int], n: int) -> list[np.random.Generator]:
    """``n`` independent generators from ``np.random.SeedSequence(seed).spawn(n)``.

    ``seed`` may be a sequence of ints (e.g. ``[seed, crc32(name)]``) to give each part of an
    experiment its own stream that does not depend on which other parts run.
    """
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def stream_key(name: str) -> int:
    """A stable integer for ``name`` (CRC-32), to key per-item random streams."""
    import zlib

    return zlib.crc32(name.encode())


def progress_bar(
    iterable: Iterable[Any], *, desc: str, enabled: bool, total: int | None = None
) -> Iterator[Any]:
    """``tqdm`` over ``iterable`` (on stderr), or the bare iterable when ``enabled`` is False."""
    if not enabled:
        yield from iterable
        return
    from tqdm.auto import tqdm

    yield from tqdm(iterable, desc=desc, total=total, leave=False, dynamic_ncols=True)


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and paths recursively into JSON-able values.

    Non-finite floats become ``None`` (JSON has no NaN/inf).
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, pathlib.PurePath):
        return str(obj)
    return obj


def write_json(path: pathlib.Path, data: dict[str, Any]) -> pathlib.Path:
    """Write ``data`` (converted by :func:`to_jsonable`) as indented JSON."""
    path = pathlib.Path(path)
    path.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")
    return path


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


def new_figure(figsize: tuple[float, float], nrows: int = 1, ncols: int = 1, **subplot_kw: Any):
    """A standalone matplotlib ``Figure`` with an Agg canvas and its axes (no pyplot).

    Returns ``(fig, axes)`` as :meth:`Figure.subplots` does (``squeeze=False``: a 2-D array).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **subplot_kw)
    return fig, axes


def save_figure(fig: Any, path: pathlib.Path, dpi: int = 130) -> pathlib.Path:
    """Save ``fig`` as PNG at ``path``."""
    path = pathlib.Path(path)
    fig.savefig(path, dpi=dpi, format="png")
    return path


def _meta(target: str, *, quick: bool, seed: int, elapsed: float) -> dict[str, Any]:
    import scipy

    from nmpc_gap import __version__

    cmd = f"nmpc-gap reproduce {target} --seed {seed}" + (" --quick" if quick else "")
    return {
        "target": target,
        "seed": int(seed),
        "quick": bool(quick),
        "command": cmd,
        "elapsed_s": round(float(elapsed), 3),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "nmpc_gap": __version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def write_outputs(
    out_dir: pathlib.Path,
    target: str,
    *,
    markdown: str,
    data: dict[str, Any],
    quick: bool,
    seed: int,
    elapsed: float,
) -> dict[str, Any]:
    """Write ``out_dir/<target>.md`` and ``out_dir/<target>.json``; return the JSON dict.

    ``data`` gets a ``meta`` block; the Markdown section gets a one-line provenance note
    (command, seed, quick or full, runtime) under its first heading.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = _meta(target, quick=quick, seed=seed, elapsed=elapsed)
    result = {"meta": meta, **data}
    write_json(out_dir / f"{target}.json", result)
    note = (
        f"*Run: `{meta['command']}` ({'quick' if quick else 'full'} version), "
        f"{meta['elapsed_s']:.1f} s, nmpc-gap {meta['nmpc_gap']}, numpy {meta['numpy']}, "
        f"{meta['created']}. Numbers: `{target}.json`.*"
    )
    lines = markdown.strip("\n").split("\n")
    if lines and lines[0].startswith("#"):
        lines = [lines[0], "", note, *lines[1:]]
    else:
        lines = [note, "", *lines]
    (out_dir / f"{target}.md").write_text("\n".join(lines) + "\n")
    return to_jsonable(result)
