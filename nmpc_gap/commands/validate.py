"""``nmpc-gap validate CERT...``: check certificates on fresh environments (paper Fig. 4).

Writes into ``--out`` (default: the first certificate's directory) ``validation_np{N_p}.json``,
``validation_gaps.npz``, ``validation_gaps.png`` and ``validation_checkpoint.jsonl``. Several
certificates (one per N_p of one calibration) share environments and references. Exit status 0
when every certified bound is consistent with the validation (the Clopper-Pearson interval of
P[gap <= bound] reaches 1 - epsilon), 1 otherwise or if environments failed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from nmpc_gap.commands.calibrate import add_execution_args, execution_workers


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
    p.add_argument("--environments", type=int, default=50_000,
                   help="fresh environments (default 50000, the paper's)")
    p.add_argument("--seed", type=int, default=None,
                   help="root seed (default: the certificate's; streams stay disjoint)")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (default: the first certificate's directory)")
    p.add_argument("--dense-check", type=float, default=0.0, metavar="FRACTION",
                   help="share of environments whose reference gets the dense check (0)")
    add_execution_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from nmpc_gap.calibration.validation import save_validation, validate_many

    out: Path = args.out if args.out is not None else args.certificates[0].parent
    t0 = time.perf_counter()
    with execution_workers(args) as workers:
        results = validate_many(
            list(args.certificates),
            args.environments,
            seed=args.seed,
            workers=workers,
            checkpoint=out / "validation_checkpoint.jsonl",
            resume=args.resume,
            progress=not args.no_progress,
            dense_check=args.dense_check,
            batch_size=args.batch_size,
        )
    paths = save_validation(results, out)
    wall = time.perf_counter() - t0
    ok = True
    for r in results.values():
        print(r.summary())
        ok &= r.consistent and r.failures == 0
    print(f"-> {out} ({', '.join(p.name for p in paths.values())}; {wall:.1f} s)")
    if not ok:
        print("nmpc-gap validate: a certificate is refuted by the validation or environments "
              "failed", file=sys.stderr)
        return 1
    return 0
