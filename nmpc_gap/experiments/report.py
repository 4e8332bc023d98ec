"""What every reproduction target shares: its output files, figures and random streams.

Contract for a reproduction target: a module ``nmpc_gap.experiments.<target>`` exposing ::

    run(out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0,
        progress: bool = True) -> dict

which writes ``out_dir/<target>.md`` (a Markdown section starting with a level-2 heading),
``out_dir/<target>.json`` (the numbers, the dict it returns) and any PNG figures into
``out_dir``, and returns that JSON-able dict. :class:`Job` does the bookkeeping: it creates
``out_dir``, times the run and, in :meth:`Job.finish`, writes both files with a ``meta`` block
(target, seed, quick, versions, elapsed time, the command that reproduces the run).
``nmpc-gap reproduce`` then concatenates the sections into ``out_dir/REPRODUCTION.md``.

Numbers go to JSON through :func:`nmpc_gap.certify.records.to_jsonable`, the package's one JSON
form (``inf`` as ``"inf"``, NaN as ``null``). Tables and progress bars come from
:mod:`nmpc_gap.reporting`. Figures use matplotlib's object-oriented API
(:class:`matplotlib.figure.Figure` with an Agg canvas), never ``pyplot``; matplotlib is imported
inside the functions only.
"""

from __future__ import annotations

import datetime as _dt
import json
import pathlib
import platform
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from nmpc_gap.certify.records import to_jsonable

__all__ = [
    "Job",
    "new_figure",
    "save_figure",
    "spawn_generators",
    "stream_key",
    "write_json",
    "write_outputs",
]


S = TypeVar("S")


@dataclass
class Job:
    """One run of a target: its output directory, settings and wall-clock start.

    ``Job.start(out_dir, target, Settings, quick=..., seed=...)`` creates ``out_dir`` and
    returns the job with the target's settings (``Settings.quick()`` for a quick run, else
    ``Settings()``); :meth:`finish` writes ``<target>.md`` and ``<target>.json`` and returns the
    JSON dict.
    """

    out_dir: pathlib.Path
    target: str
    quick: bool
    seed: int
    started: float = field(default_factory=time.perf_counter)

    @classmethod
    def start(cls, out_dir: pathlib.Path, target: str, settings: type[S], *, quick: bool,
              seed: int) -> tuple[Job, S]:
        out = pathlib.Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        config = settings.quick() if quick else settings()
        return cls(out, target, bool(quick), int(seed)), config

    @property
    def elapsed(self) -> float:
        """Seconds since :meth:`start`."""
        return time.perf_counter() - self.started

    def finish(self, *, markdown: str, data: dict[str, Any]) -> dict[str, Any]:
        """:func:`write_outputs` for this job."""
        return write_outputs(self.out_dir, self.target, markdown=markdown, data=data,
                             quick=self.quick, seed=self.seed, elapsed=self.elapsed)


def spawn_generators(seed: int | Sequence[int], n: int) -> list[np.random.Generator]:
    """``n`` independent generators from ``np.random.SeedSequence(seed).spawn(n)``.

    ``seed`` may be a sequence of ints (e.g. ``[seed, crc32(name)]``) to give each part of an
    experiment its own stream that does not depend on which other parts run.
    """
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def stream_key(name: str) -> int:
    """A stable integer for ``name`` (CRC-32), to key per-item random streams."""
    return zlib.crc32(name.encode())


def write_json(path: pathlib.Path, data: dict[str, Any]) -> pathlib.Path:
    """Write ``data`` (converted by :func:`~nmpc_gap.certify.records.to_jsonable`) as JSON."""
    path = pathlib.Path(path)
    path.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")
    return path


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
