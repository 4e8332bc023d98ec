"""Atomic writes of the run's output files (a file is either complete or absent)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["write_text_atomic", "savez_atomic"]


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def savez_atomic(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """``np.savez(path, **arrays)`` through a temporary file and ``os.replace``."""
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return path
