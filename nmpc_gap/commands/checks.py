"""Up-front checks of the commands' path and size arguments, before any file is touched.

Each check raises ``ValueError("<flag>: <what is wrong>: <value>")``, which
:func:`nmpc_gap.commands.main.main` prints as one line with exit status 2. Nothing is created:
the command makes its directories after every argument passed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

__all__ = [
    "output_dir",
    "output_file",
    "input_file",
    "physical_memory",
    "sampling_bytes",
    "check_samples_fit",
    "check_seed",
    "check_count_fits",
    "key_arg",
    "SEED_LIMIT",
    "ENVIRONMENT_BYTES",
    "EPISODE_BYTES",
]

SEED_LIMIT = 2**63
"""Root seeds are integers in ``[0, 2**63)`` (they are stored as int64 in ``gaps.npz``)."""
ENVIRONMENT_BYTES = 8 * 1024
"""Upper estimate of the memory one environment's record takes per N_p (record, checkpoint
line, arrays)."""
EPISODE_BYTES = 16 * 1024
"""Upper estimate of the memory one simulated episode's result and seed take."""


def _dir_problem(path: Path) -> str | None:
    """Why ``path`` cannot be used (or created) as a writable directory; None if it can."""
    probe = path
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        return f"not a directory: {path}" + ("" if probe == path else f" ({probe} is a file)")
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"not writable: {probe}"
    return None


def output_dir(flag: str, path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path if it is, or can be created as, a writable directory."""
    p = Path(path)
    problem = _dir_problem(p)
    if problem is not None:
        raise ValueError(f"{flag}: {problem}")
    return p


def output_file(flag: str, path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path if a file can be written there (its directory may not exist yet)."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{flag}: is a directory: {p}")
    if p.exists() and not os.access(p, os.W_OK):
        raise ValueError(f"{flag}: not writable: {p}")
    problem = _dir_problem(p.parent)
    if problem is not None:
        raise ValueError(f"{flag}: cannot write {p}: {problem}")
    return p


def input_file(flag: str, path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path if it is an existing, readable regular file."""
    p = Path(path)
    if not p.exists():
        raise ValueError(f"{flag}: no such file: {p}")
    if p.is_dir():
        raise ValueError(f"{flag}: is a directory, not a file: {p}")
    if not p.is_file():  # stat only: a FIFO is refused without being opened
        raise ValueError(f"{flag}: not a regular file (a FIFO, device or socket): {p}")
    if not os.access(p, os.R_OK):
        raise ValueError(f"{flag}: not readable (permission denied): {p}")
    return p


def check_seed(flag: str, seed: Any) -> int:
    """``seed`` if it is an integer in ``[0, 2**63)``; else a ValueError naming ``flag``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"{flag}: must be an integer in [0, 2**63), got {seed!r:.40}")
    return seed


def check_count_fits(flag: str, count: int, bytes_each: int, *, share: float = 0.25) -> int:
    """Refuse ``count`` items of ``bytes_each`` that need more than ``share`` of the machine's
    memory, before anything is allocated (naming ``flag`` and the largest count that fits)."""
    total = physical_memory()
    need = int(count) * int(bytes_each)
    if total is not None and need > share * total:
        raise ValueError(f"{flag}: {count} need about {need / 2**30:.3g} GiB, more than "
                         f"{share:.0%} of this machine's {total / 2**30:.3g} GiB; use at most "
                         f"{int(share * total) // int(bytes_each)}")
    return int(count)


def key_arg(flag: str, path: Any, *, sign: bool = False) -> Any:
    """The key in file ``path`` (:func:`nmpc_gap.mpc.signing.load_signing_key`), refused naming
    ``flag``: not a key, a FIFO, too large, or (``sign``) a public key that cannot sign."""
    from nmpc_gap.mpc.signing import KeyFileError, load_signing_key

    input_file(flag, path)
    try:
        key = load_signing_key(path)
    except KeyFileError as exc:
        raise KeyFileError(f"{flag}: {exc}") from None
    if sign and not key.can_sign:
        raise KeyFileError(f"{flag}: {path} is an Ed25519 public key: it verifies, it cannot "
                           "sign (sign with the private key)")
    return key


def physical_memory() -> int | None:
    """Bytes of RAM of this machine (None where ``os.sysconf`` cannot tell)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return None


def sampling_bytes(n_samples: int, horizon: int) -> int:
    """Peak bytes of one waypoint-MPC step with ``N_p = n_samples`` (upper estimate).

    ``n * (160 + 72 H)``: the peak that ``tracemalloc`` measured for one numpy-path
    :meth:`~nmpc_gap.arena.waypoint.PercentileMPC.solve` was 163, 376, 736 and 1456 bytes per
    sample at horizons H = 1, 5, 10, 20 (the numba path needs 32).
    """
    return int(n_samples) * (160 + 72 * int(horizon))


def check_samples_fit(flag: str, n_samples: int, horizon: int, *,
                      share: float = 0.25) -> int:
    """Refuse an ``N_p`` whose arrays need more than ``share`` of the machine's memory."""
    need = sampling_bytes(n_samples, horizon)
    total = physical_memory()
    if total is not None and need > share * total:
        most = int(share * total) // sampling_bytes(1, horizon)
        raise ValueError(f"{flag}: {n_samples} samples need about {need / 2**30:.3g} GiB per "
                         f"step, more than {share:.0%} of this machine's "
                         f"{total / 2**30:.3g} GiB; use at most {most}")
    return int(n_samples)


PROBLEMS = ("line-of-sight", "paper")
"""``--problem``: the package's waypoint problem (the line-of-sight rule) or the paper's."""


def add_problem_arg(p: Any) -> None:
    """``--problem {line-of-sight, paper}`` for the commands that build the waypoint MPC."""
    p.add_argument("--problem", choices=PROBLEMS, default="line-of-sight",
                   help="the waypoint problem: 'line-of-sight' (default; a waypoint counts as "
                   "feasible only if the straight segment to it is clear of obstacles) or "
                   "'paper' (eq. NMPC-B as published)")


def problem_line_of_sight(args: Any) -> bool:
    """``MPCConfig.line_of_sight`` for the parsed ``--problem``."""
    return (getattr(args, "problem", None) or "line-of-sight") == "line-of-sight"
