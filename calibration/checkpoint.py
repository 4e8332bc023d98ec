"""Append-only checkpoint of finished batches, for resumable calibration / validation runs.

File format (JSON lines, UTF-8):

* line 1, the header: ``{"kind": "nmpc_gap.calibration.checkpoint", "format": 2,
  "key_hash": sha256, "key": {...}}`` where ``key`` is the run's configuration (controller
  settings, scene distribution, seed, number of environments, N_p values, states, reference and
  dense-check settings, package version). Resuming with any other key is refused, naming the
  differing fields.
* one line per finished batch: ``{"indices": [...], "records": [...], "sha256": ...}``, the hash
  being a chain: the SHA-256 of the canonical JSON of ``{"previous": <the previous line's hash,
  the header's key_hash for the first line>, "indices": ..., "records": ...}``. Editing a line
  therefore means recomputing the hash of it and of every later line, and a line cannot be
  moved between runs. Each line is written with a single ``os.write`` on a descriptor opened
  with ``O_APPEND`` and then ``fsync``-ed, so a batch is either in the file completely or not at
  all — except that a process killed *during* that write can leave a partial last line.

Loading: a final line without its newline (the trace of a kill during a write) is discarded and
the file truncated back to the last complete line; the batch is simply recomputed. Anything else
— an unparsable or hash-mismatching complete line, a bad header, an index out of range or seen
twice — raises :class:`CheckpointError`: a corrupted checkpoint is never used silently.
Records are plain JSON (floats round-trip exactly), so a resumed run produces the same
certificate as an uninterrupted one.

The chain catches mistakes and partial edits, but the format is public: a deliberate edit can
recompute every hash. Resuming therefore also recomputes a few finished environments chosen at
random from the operating system's entropy (:meth:`Checkpoint.spot_check`; the forger cannot
know which) and refuses the checkpoint unless their records are reproduced: strings, booleans,
integers and the structure exactly, floats within :data:`SPOT_RTOL` / :data:`SPOT_ATOL` (on the
machine that wrote the checkpoint they come out bit for bit; another CPU's SIMD kernels, e.g.
a resume on another machine or a Dask worker with another CPU, round sin/cos/exp differently in
the last bit). An edit of every record (e.g. every gap set to 0) is always caught; an edit of
``m`` of ``R`` records is caught with probability ``1 - C(R - m, k) / C(R, k)`` for ``k`` =
:data:`SPOT_CHECKS` checks (about ``k m / R``; 3/459 for a single edited record of the paper's
run).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nmpc_gap.calibration.files import FileLock, write_text_atomic
from nmpc_gap.mpc.certificate import diff_configs

__all__ = ["Checkpoint", "CheckpointError", "canonical_json", "differing_fields", "key_hash",
           "line_digest", "SPOT_ATOL", "SPOT_CHECKS", "SPOT_RTOL", "open_checkpoint",
           "lock_path"]

KIND = "nmpc_gap.calibration.checkpoint"
FORMAT = 2
SPOT_CHECKS = 3
"""Finished environments recomputed on resume (:meth:`Checkpoint.spot_check`)."""
UNCHECKED_FIELDS = ("seconds", "reference_seconds")
"""Record fields that differ between two computations of one environment (wall clock)."""
SPOT_RTOL = 1e-9
SPOT_ATOL = 1e-12
"""How far a recomputed float may be from its record (``|new - old| <= atol + rtol |old|``).

A record is a few thousand cost evaluations, a local search and a few IPOPT solves: another
CPU's last-bit differences (numpy's SIMD ``sin``/``cos``/``exp`` differ by a few ulp between
AVX-512, AVX2 and the x86-64-v2 baseline) move its floats by ~1e-15 relative, far inside
``1e-9``, while an edit that matters to a certificate (a gap changed, by a forger or another
version of the code) moves them by far more. Integers (iteration and evaluation counts),
strings (which search found the reference) and booleans must match exactly: they change only at
a near tie of the recorded search, and such a checkpoint is refused (start without resume)."""


class CheckpointError(ValueError):
    """A checkpoint is corrupted or was written by a run with another configuration."""


def canonical_json(obj: Any) -> str:
    """Key-sorted compact JSON (the form that is hashed)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def key_hash(key: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a run key."""
    return hashlib.sha256(canonical_json(key).encode()).hexdigest()


def line_digest(previous: str, indices: list[int], records: list[dict[str, Any]]) -> str:
    """The chained hash of a batch line (module docstring)."""
    text = canonical_json({"previous": previous, "indices": indices, "records": records})
    return hashlib.sha256(text.encode()).hexdigest()


def _same(old: Any, new: Any, rtol: float, atol: float) -> bool:
    """JSON values equal: structure, strings, booleans and integers exactly, floats within
    ``atol + rtol |old|`` (an integral float may be written as an int by another encoder)."""
    if isinstance(old, dict):
        return (isinstance(new, dict) and old.keys() == new.keys()
                and all(_same(old[k], new[k], rtol, atol) for k in old))
    if isinstance(old, list):
        return (isinstance(new, list) and len(old) == len(new)
                and all(_same(a, b, rtol, atol) for a, b in zip(old, new, strict=True)))
    if isinstance(old, float) or isinstance(new, float):
        if isinstance(old, bool) or isinstance(new, bool) or not (
                isinstance(old, int | float) and isinstance(new, int | float)):
            return False
        return old == new or math.isclose(new, old, rel_tol=rtol, abs_tol=atol)
    return type(old) is type(new) and old == new


def differing_fields(old: dict[str, Any], new: dict[str, Any], *, rtol: float = SPOT_RTOL,
                     atol: float = SPOT_ATOL) -> list[str]:
    """The top-level fields where two records differ beyond :data:`SPOT_RTOL` /
    :data:`SPOT_ATOL` (see :func:`_same`), sorted."""
    return sorted(k for k in old.keys() | new.keys()
                  if k not in old or k not in new or not _same(old[k], new[k], rtol, atol))


def _comparable(record: dict[str, Any]) -> dict[str, Any]:
    rec = json.loads(canonical_json(record))
    for name in UNCHECKED_FIELDS:
        rec.pop(name, None)
    return rec


class Checkpoint:
    """An open checkpoint file; see the module docstring for the format.

    Parameters
    ----------
    path : path-like
        The file (created with its header if it does not exist).
    key : dict
        The run's configuration; must equal the header's for an existing file.
    n_environments : int
        Valid indices are ``0 .. n_environments - 1``.
    """

    def __init__(self, path: str | os.PathLike[str], key: dict[str, Any],
                 n_environments: int) -> None:
        self.path = Path(path)
        self.key = json.loads(canonical_json(key))
        self.n_environments = int(n_environments)
        self.records: dict[int, dict[str, Any]] = {}
        self.discarded_partial_line = False
        self.spot_checked: list[int] = []
        self._last = key_hash(self.key)  # hash the next line chains to
        if self.path.exists() and self.path.stat().st_size > 0:
            self._load()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            header = {"kind": KIND, "format": FORMAT, "key_hash": self._last, "key": self.key}
            write_text_atomic(self.path, canonical_json(header) + "\n")

    # ------------------------------------------------------------------ loading
    def _load(self) -> None:
        data = self.path.read_bytes()
        good_end = data.rfind(b"\n") + 1
        if good_end < len(data):
            if good_end == 0:
                raise CheckpointError(f"checkpoint {self.path} is corrupted: its header line is "
                                      "incomplete")
            warnings.warn(f"checkpoint {self.path}: discarding an incomplete last line "
                          f"({len(data) - good_end} bytes, a write interrupted by a kill); "
                          "that batch is recomputed", RuntimeWarning, stacklevel=3)
            with open(self.path, "r+b") as fh:
                fh.truncate(good_end)
            self.discarded_partial_line = True
            data = data[:good_end]
        lines = data.decode("utf-8", errors="replace").split("\n")[:-1]
        try:
            header = json.loads(lines[0])
        except json.JSONDecodeError as exc:
            raise CheckpointError(f"checkpoint {self.path} is corrupted: header is not JSON "
                                  f"({exc})") from None
        kind = header.get("kind") if isinstance(header, dict) else None
        if kind != KIND:
            raise CheckpointError(f"{self.path} is not an nmpc-gap calibration checkpoint "
                                  f"(kind {kind!r})")
        if header.get("format") != FORMAT:
            raise CheckpointError(f"checkpoint {self.path} has format {header.get('format')!r}, "
                                  f"this version reads format {FORMAT} (a hash chain); start "
                                  "afresh (without resume)")
        old_key = header.get("key")
        if not isinstance(old_key, dict) or header.get("key_hash") != key_hash(old_key):
            raise CheckpointError(f"checkpoint {self.path} is corrupted: header key and hash "
                                  "disagree")
        if header["key_hash"] != key_hash(self.key):
            diffs = diff_configs(old_key, self.key)
            raise CheckpointError(
                f"checkpoint {self.path} belongs to a run with another configuration; "
                "differing fields (checkpoint vs this run): "
                + ("; ".join(d.replace("certificate", "checkpoint").replace("controller", "run")
                             for d in diffs) if diffs else "(hash differs)")
                + ". Use another output directory or start afresh (without resume).")
        for lineno, line in enumerate(lines[1:], start=2):
            try:
                entry = json.loads(line)
                records = entry["records"]
                indices = entry["indices"]
                digest = line_digest(self._last, indices, records)
                ok = entry["sha256"] == digest
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
                raise CheckpointError(f"checkpoint {self.path} is corrupted at line {lineno}: "
                                      f"{type(exc).__name__}: {exc}") from None
            if not ok:
                raise CheckpointError(f"checkpoint {self.path} is corrupted at line {lineno}: "
                                      "batch hash mismatch (the hash chains to the previous "
                                      "line and the run key)")
            self._last = digest
            if [r.get("index") for r in records] != indices:
                raise CheckpointError(f"checkpoint {self.path} is corrupted at line {lineno}: "
                                      "indices do not match the records")
            for i, rec in zip(indices, records, strict=True):
                if not (isinstance(i, int) and 0 <= i < self.n_environments):
                    raise CheckpointError(f"checkpoint {self.path} line {lineno}: environment "
                                          f"index {i!r} outside 0..{self.n_environments - 1}")
                if i in self.records and self.records[i].get("ok"):
                    raise CheckpointError(f"checkpoint {self.path} line {lineno}: environment "
                                          f"{i} recorded twice")
                self.records[i] = rec  # a later line may retry a failed environment

    # ------------------------------------------------------------------ writing
    def append(self, records: list[dict[str, Any]]) -> None:
        """Append one finished batch (one line, one ``write``, then ``fsync``)."""
        if not records:
            return
        indices = [int(r["index"]) for r in records]
        for i in indices:
            if i in self.records and self.records[i].get("ok"):
                raise CheckpointError(f"environment {i} is already in checkpoint {self.path}")
        digest = line_digest(self._last, indices, records)
        line = canonical_json({"indices": indices, "records": records, "sha256": digest}) + "\n"
        payload = line.encode()
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
            try:
                view = memoryview(payload)
                while view:
                    n = os.write(fd, view)
                    view = view[n:]
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:  # e.g. a full disk; a partial line is discarded on load
            raise OSError(exc.errno, f"{exc.strerror or exc} (appending a batch to the "
                          "checkpoint)", str(self.path)) from None
        self._last = digest
        for i, rec in zip(indices, records, strict=True):
            self.records[i] = rec

    # ------------------------------------------------------------------ spot check
    def spot_check(self, recompute: Callable[[list[int]], list[dict[str, Any]]], *,
                   n: int = SPOT_CHECKS, rng: random.Random | None = None) -> list[int]:
        """Recompute ``n`` finished environments; refuse the checkpoint if a record differs
        (floats beyond :data:`SPOT_RTOL` / :data:`SPOT_ATOL`, anything else at all).

        ``recompute(indices)`` returns their records. The environments are drawn among the
        successful records by ``rng`` (default: the operating system's entropy, so the choice
        cannot be foreseen); fields in :data:`UNCHECKED_FIELDS` are not compared. Returns the
        checked indices (also in :attr:`spot_checked`).
        """
        done = sorted(i for i, r in self.records.items() if r.get("ok"))
        if not done or n <= 0:
            return []
        chosen = sorted((rng or random.SystemRandom()).sample(done, min(n, len(done))))
        for i, fresh in zip(chosen, recompute(chosen), strict=True):
            old, new = _comparable(self.records[i]), _comparable(fresh)
            fields = differing_fields(old, new)
            if fields:
                show = "gap" if "gap" in fields else fields[0]
                raise CheckpointError(
                    f"checkpoint {self.path}: spot check failed: environment {i}, recomputed, "
                    f"differs from its record in {fields} beyond rtol={SPOT_RTOL:g}, "
                    f"atol={SPOT_ATOL:g} ({show}: checkpoint "
                    f"{old.get(show)!r:.80}, recomputed {new.get(show)!r:.80}); the checkpoint "
                    "was edited or written by other code. Start afresh (without resume).")
        self.spot_checked = chosen
        return chosen

    def __len__(self) -> int:
        return len(self.records)

    def close(self) -> None:
        """Release the checkpoint's lock (:func:`open_checkpoint`); idempotent."""
        lock = getattr(self, "lock", None)
        if lock is not None:
            lock.release()

    def __repr__(self) -> str:
        return f"Checkpoint({str(self.path)!r}, {len(self)}/{self.n_environments} environments)"


def lock_path(path: str | os.PathLike[str]) -> Path:
    """The lock file of checkpoint ``path`` (``.NAME.lock`` beside it)."""
    p = Path(path)
    return p.with_name(f".{p.name}.lock")


def open_checkpoint(path: str | os.PathLike[str], key: dict[str, Any], n_environments: int,
                    *, resume: bool) -> Checkpoint:
    """Lock checkpoint ``path`` for this run, delete it unless ``resume``, and open it.

    The exclusive lock (:class:`~nmpc_gap.calibration.files.FileLock`) is taken *before* the
    old file is deleted, so a second run on one checkpoint is refused
    (:class:`~nmpc_gap.calibration.files.RunLockedError`) instead of deleting or interleaving
    the first run's batches; it is held until :meth:`Checkpoint.close` (or the object's end).
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(lock_path(p), f"checkpoint {p}")
    try:
        if not resume and p.exists():
            p.unlink()
        ckpt = Checkpoint(p, key, n_environments)
    except BaseException:
        lock.release()
        raise
    ckpt.lock = lock
    return ckpt
