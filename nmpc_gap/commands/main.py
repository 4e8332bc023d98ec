"""Command-line interface: ``nmpc-gap <command>`` (same as ``python -m nmpc_gap``).

Each subcommand lives in ``nmpc_gap.commands.<name>`` and exposes ``register(subparsers)``,
which adds its parser and sets ``func(args) -> int``. Registering is cheap: heavy imports
(gymnasium, casadi, matplotlib) happen inside ``func``.

A command checks its arguments (paths with :mod:`nmpc_gap.commands.checks`) before it touches
a file; :func:`main` prints a refused argument (ValueError, TypeError, OSError, MemoryError) as
one line ``nmpc-gap <command>: error: ...`` with exit status 2, and a run stopped by dying
worker processes (ChildProcessError) as one line with exit status 1. Code that calls
``sys.exit`` inside a run (a ``--family``'s, a library's) is reported as one line with exit
status 2, not ended silently; Ctrl-C exits 130, SIGTERM / SIGHUP (during a pool run) 143 / 129.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from nmpc_gap._version import __version__

SUBCOMMANDS = ("plan", "simulate", "calibrate", "validate", "reproduce", "bench", "figures")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nmpc-gap",
        description="Certified percentile optimisation and sampling-based NMPC "
        "(Akella & Ames, Theorems 1-3).",
    )
    parser.add_argument("--version", action="version", version=f"nmpc-gap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"nmpc_gap.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SystemExit as exc:  # sys.exit inside the run (a family's or a library's code)
        print(f"nmpc-gap {args.command}: error: the run was ended by SystemExit({exc.code!r}) "
              "raised inside it (a --family's code or a library calling sys.exit); finished "
              "batches are kept in the checkpoint", file=sys.stderr)
        return 2
    except (ValueError, TypeError) as exc:
        print(f"nmpc-gap {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ChildProcessError as exc:  # worker processes kept dying (WorkerCrashError)
        print(f"nmpc-gap {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # a path that is a directory, unreadable, read-only, under a file
        where = f": {exc.filename}" if exc.filename else ""
        print(f"nmpc-gap {args.command}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"nmpc-gap {args.command}: error: not enough memory for these arguments "
              "(fewer samples, environments or a smaller batch size)", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", 2)  # executors.Terminated: SIGTERM / SIGHUP
        print(f"nmpc-gap {args.command}: interrupted" + ("" if signum == 2 else f" ({exc})"),
              file=sys.stderr)
        return 128 + signum


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
