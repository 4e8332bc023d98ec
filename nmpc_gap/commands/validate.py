"""``nmpc-gap validate CERT...``: check certificates on fresh environments (paper Fig. 4).

Writes into ``--out`` (default: the first certificate's directory) ``validation_np{N_p}.json``,
``validation_gaps.npz``, ``validation_gaps.png`` and ``validation_checkpoint.jsonl``. Several
certificates (one per N_p of one calibration) share environments and references. Exit status 0
when every certified bound is consistent with the validation (the Clopper-Pearson interval of
P[gap <= bound] reaches 1 - epsilon), 1 otherwise or if environments failed, 2 on a refused
certificate or bad arguments.

Every certificate is checked before anything is computed (:mod:`nmpc_gap.mpc.certificate`:
recomputed fields, ``gaps.npz`` beside it, content digest; with ``--verify-key FILE`` its
signature). Computed results are never lost to a save error: the summaries are printed first,
and if ``--out`` cannot take the files they are written to a fresh temporary directory, whose
path is reported (exit 2).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from nmpc_gap.commands.calibrate import (
    add_execution_args,
    check_execution_args,
    checked_family,
    execution_workers,
)
from nmpc_gap.commands.family_arg import add_family_arg, family_from_args
from nmpc_gap.commands.guard import output_lock, sigterm_as_interrupt

PAPER_ENVIRONMENTS = 50_000
"""The paper's validation size (Fig. 4), ``validate``'s default for the arena."""
FAMILY_ENVIRONMENTS = 1000
"""``validate``'s default for a ``--family``: minutes, not hours (a family's reference costs
~0.1-1 s per environment). With no gap above the bound the 95 % Clopper-Pearson interval of
``P[gap <= bound]`` then reaches down to 0.9963 > 0.99, so a wrong bound at epsilon = 0.01 can
already show."""


def environments(args: argparse.Namespace, family: Any) -> int:
    """``--environments``, or the certified family's default (``validation_environments``: the
    arena's is the paper's :data:`PAPER_ENVIRONMENTS`; else :data:`FAMILY_ENVIRONMENTS`),
    checked, naming the flag."""
    from nmpc_gap.certify._validation import check_positive_int

    if args.environments is not None:
        return check_positive_int("--environments", args.environments)
    return int(getattr(family, "validation_environments", FAMILY_ENVIRONMENTS))


def validation_reference(args: argparse.Namespace) -> Any:
    """``--reference``: None (the calibration's own) or the independent strong search."""
    if getattr(args, "reference", "calibration") == "calibration":
        return None
    from nmpc_gap.calibration.checked_reference import StrongReference

    return StrongReference()


def paper_scale_hint(args: argparse.Namespace, n: int) -> str:
    """One line: the command of the paper-scale validation, with an estimate of its time from
    the first certificate's calibration timing (which includes the dense check: an upper
    figure)."""
    import json

    from nmpc_gap.reporting import duration

    per = None
    try:
        timing = json.loads(Path(args.certificates[0]).read_text()).get("timing", {})
        per = float(timing.get("seconds_per_environment") or "nan")
        workers = int(str(timing.get("executor", "")).partition("(")[2].split()[0] or 1)
    except (OSError, ValueError, TypeError, IndexError, AttributeError):
        workers = 1
    certs = " ".join(str(c) for c in args.certificates)
    when = "" if per is None or per != per else (
        f" (about {duration(PAPER_ENVIRONMENTS * per / max(workers, 1))} at the calibration's "
        f"{per:.2g} s per environment on {max(workers, 1)} worker(s))")
    return (f"nmpc-gap validate: {n} environments (the default for a --family); the paper's "
            f"{PAPER_ENVIRONMENTS}: nmpc-gap validate {certs} --family {args.family} "
            f"--environments {PAPER_ENVIRONMENTS}{when}")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="validate calibration certificates on fresh environments (paper Fig. 4)",
        description="Draw fresh environments (a seed stream disjoint from the calibration's), "
        "compute the percentile solution's gap in each exactly as during calibration, and "
        "report the empirical 1-epsilon cutoff and the fraction of gaps under the certified "
        "bound with a Clopper-Pearson interval.",
    )
    p.add_argument("certificates", nargs="+", type=Path, metavar="CERT",
                   help="certificate_np{N_p}.json file(s) of one calibration")
    p.add_argument("--environments", type=int, default=None,
                   help=f"fresh environments (default: {PAPER_ENVIRONMENTS}, the paper's, for "
                   f"the arena; {FAMILY_ENVIRONMENTS} for a --family, a run of minutes, and the "
                   "command of the paper-scale run is printed)")
    p.add_argument("--seed", type=int, default=None,
                   help="root seed (default: the certificate's; streams stay disjoint)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: the first certificate's directory)")
    p.add_argument("--dense-check", type=float, default=0.0, metavar="FRACTION",
                   help="share of environments whose reference gets the dense check (0)")
    p.add_argument("--reference", choices=("calibration", "strong"), default="calibration",
                   help="reference optimum of the validation gaps: 'calibration' the "
                   "certificate's own (checks the sampling, not the reference), 'strong' an "
                   "independent larger constrained multistart (also checks the reference: a "
                   "certificate whose reference misses optima is refuted)")
    p.add_argument("--verify-key", type=Path, default=None, metavar="FILE",
                   help="key that must verify each certificate's signature: an Ed25519 public "
                   "key (PEM, DER or OpenSSH) or the HMAC key file (an unsigned certificate "
                   "is refused)")
    add_family_arg(p)
    add_execution_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from nmpc_gap.calibration.validation import save_validation, validate_many
    from nmpc_gap.commands.checks import (
        ENVIRONMENT_BYTES,
        check_count_fits,
        check_seed,
        input_file,
        key_arg,
        output_dir,
    )

    for cert in args.certificates:  # refused naming the argument, before any file is touched
        input_file("CERT", cert)
    check_execution_args(args)
    if args.seed is not None:
        check_seed("--seed", args.seed)
    key = None if args.verify_key is None else key_arg("--verify-key", args.verify_key)
    family = checked_family(args, load=family_from_args)
    from nmpc_gap.calibration.validation import certificate_family
    from nmpc_gap.mpc.certificate import CalibrationCertificate

    out = output_dir("--out", args.out if args.out is not None else args.certificates[0].parent)
    loaded = [CalibrationCertificate.from_json(cert, verify_key=key)  # every check first
              for cert in args.certificates]
    certified = certificate_family(loaded[0], family)  # the family, or the certificate's arena
    n_environments = environments(args, certified)
    check_count_fits("--environments", n_environments,
                     ENVIRONMENT_BYTES * len(args.certificates))
    if args.environments is None and not getattr(certified, "is_the_papers", False):
        print(paper_scale_hint(args, n_environments), file=sys.stderr)
    with execution_workers(args) as workers, output_lock("--out", out), \
            sigterm_as_interrupt():
        return _run(args, n_environments, key, family, out, save_validation, validate_many,
                    workers)


def _run(args: argparse.Namespace, n_environments: int, key: Any, family: Any, out: Path,
         save_validation: Any, validate_many: Any, workers: Any) -> int:
    t0 = time.perf_counter()
    results = validate_many(
        list(args.certificates),
        n_environments,
        seed=args.seed,
        workers=workers,
        checkpoint=out / "validation_checkpoint.jsonl",
        resume=args.resume,
        progress=not args.no_progress,
        dense_check=args.dense_check,
        batch_size=args.batch_size,
        verify_key=key,
        family=family,
        reference=validation_reference(args),
    )
    wall = time.perf_counter() - t0
    ok = True
    for r in results.values():
        print(r.summary())
        ok &= r.consistent and r.failures == 0
    saved = _save(results, out, save_validation)
    if saved is None:
        return 2
    print(f"-> {saved[0]} ({', '.join(p.name for p in saved[1].values())}; {wall:.1f} s)")
    if not ok:
        print("nmpc-gap validate: a certificate is refuted by the validation or environments "
              "failed", file=sys.stderr)
        return 1
    return 0


def _save(results: dict[int, Any], out: Path, save: Any) -> tuple[Path, dict[str, Path]] | None:
    """Save into ``out``; on an error, into a fresh temporary directory (reported on stderr).

    Returns ``(directory, paths)`` when the results are in ``out``, None when they had to go
    elsewhere (or, should that fail too, are only in the printed summaries).
    """
    try:
        return out, save(results, out)
    except (OSError, ValueError) as exc:
        error = f"{type(exc).__name__}: {exc}"
    try:
        fallback = Path(tempfile.mkdtemp(prefix="nmpc-gap-validation-"))
        paths = save(results, fallback)
    except (OSError, ValueError) as exc:
        print(f"nmpc-gap validate: error: could not write the results to {out} ({error}) nor "
              f"to a temporary directory ({type(exc).__name__}: {exc}); the summaries above "
              "are the results", file=sys.stderr)
        return None
    print(f"nmpc-gap validate: error: could not write the results to {out} ({error}); they "
          f"are kept in {fallback} ({', '.join(p.name for p in paths.values())})",
          file=sys.stderr)
    return None
