"""``nmpc-gap plan``: sample-size arithmetic of Theorem 1 / Theorem 3.

With ``--epsilon`` and ``--confidence`` it also prints the (R, k) table of a rank-k calibration
(:func:`~nmpc_gap.calibration.ranks.choose_rank`): for R = 459, 1000, 3000, 5000, 10000 (at
0.01 / 0.99; in general the rank-1 minimum and 10, 30, 50, 100 / epsilon) the largest rank k
whose confidence reaches the requested one, the quantile the k-th largest of R sits at, and what
the calibration costs here: R times the wall seconds per environment of the last calibration
(``--certificate FILE``'s ``timing``, else the newest certificate in ``./nmpc-gap-calibration/``)
or, with neither, :data:`ESTIMATED_SECONDS_PER_ENVIRONMENT` (said so).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from nmpc_gap.certify._validation import check_positive_int, check_probability
from nmpc_gap.certify.sample_size import confidence, epsilon_for, samples_needed

ESTIMATED_SECONDS_PER_ENVIRONMENT = 0.020
"""Wall seconds per calibration environment when nothing was measured: a start-pose calibration
of N_p = 200, 300, 500 (shared references, 10 % dense-checked) with 2 workers on this project's
2-core machine (R = 10 000 in 197 s; one N_p costs little less, the reference search
dominates)."""
TABLE_LIMIT = 10**8
"""No (R, k) table when the rank-1 minimum R is above this (not a calibration one runs)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="sample size for (epsilon, confidence), or what N samples give",
        description="Without --samples: the smallest N with 1-(1-epsilon)^N >= confidence. "
        "With --samples N: the confidence N samples give at --epsilon, and the epsilon they "
        "certify at --confidence.",
    )
    p.add_argument("--epsilon", type=float, default=None, help="percentile level, in (0, 1]")
    p.add_argument("--confidence", type=float, default=None, help="confidence, in (0, 1)")
    p.add_argument("--samples", type=int, default=None, help="number of samples N")
    p.add_argument(
        "--rank",
        type=int,
        default=1,
        help="use the r-th best/largest sample (order statistic); 1 = the extreme",
    )
    p.add_argument("--certificate", type=Path, default=None, metavar="FILE",
                   help="a calibration certificate whose timing prices the (R, k) table "
                   "(default: the newest in ./nmpc-gap-calibration/, else an estimate)")
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    """Validate the flags, naming each one (``--epsilon must be in (0, 1], got 1.5``)."""
    if args.epsilon is not None:
        check_probability("--epsilon", args.epsilon)
    if args.confidence is not None:
        check_probability("--confidence", args.confidence, high_open=True)
    check_positive_int("--rank", args.rank)
    if args.certificate is not None:
        from nmpc_gap.commands.checks import input_file

        input_file("--certificate", args.certificate)
    if args.samples is not None:
        check_positive_int("--samples", args.samples)
        if args.rank > args.samples:
            raise ValueError(f"--rank must be <= --samples, got --rank {args.rank} with "
                             f"--samples {args.samples}")


def run(args: argparse.Namespace) -> int:
    """Print the sample size (closed form, at once for any epsilon) or what N samples give."""
    _check(args)
    r = args.rank
    if args.samples is None:
        if args.epsilon is None or args.confidence is None:
            raise ValueError("plan needs --epsilon and --confidence, or --samples")
        n = samples_needed(args.epsilon, args.confidence, rank=r)
        print(
            f"samples needed: {n}  (epsilon={args.epsilon}, confidence={args.confidence}, "
            f"achieved confidence={confidence(n, args.epsilon, rank=r):.6f})"
        )
        print_rank_table(args.epsilon, args.confidence, r, n, args.certificate)
        return 0
    if args.epsilon is None and args.confidence is None:
        raise ValueError("plan --samples needs --epsilon and/or --confidence")
    if args.epsilon is not None:
        print(
            f"confidence with {args.samples} samples at epsilon={args.epsilon}: "
            f"{confidence(args.samples, args.epsilon, rank=r):.6f}"
        )
    if args.confidence is not None:
        print(
            f"epsilon certified by {args.samples} samples at confidence={args.confidence}: "
            f"{epsilon_for(args.samples, args.confidence, rank=r):.6g}"
        )
    return 0


def measured_cost(certificate: Path | None) -> tuple[float, str]:
    """``(wall seconds per environment, where it comes from)`` for the (R, k) table."""
    from nmpc_gap.commands.calibrate import DEFAULT_OUT

    if certificate is None:
        found = sorted(DEFAULT_OUT.glob("certificate_np*.json"), key=lambda p: p.stat().st_mtime)
        if not found:
            return ESTIMATED_SECONDS_PER_ENVIRONMENT, (
                f"estimate ({ESTIMATED_SECONDS_PER_ENVIRONMENT * 1e3:.0f} ms per environment: "
                "N_p = 200, 300, 500 on 2 cores; no calibration in ./"
                f"{DEFAULT_OUT}/, pass --certificate to use a measured one)")
        certificate, flag = found[-1], None
    else:
        flag = "--certificate"
    try:
        timing = json.loads(certificate.read_text())["timing"]
        per_env = float(timing["wall_seconds"]) / int(timing["environments_computed"])
        n_p = json.loads(certificate.read_text()).get("n_samples")
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError) as exc:
        if flag is not None:
            raise ValueError(f"--certificate: {certificate} has no usable timing (wall_seconds "
                             f"and environments_computed): {type(exc).__name__}: {exc}") from None
        return ESTIMATED_SECONDS_PER_ENVIRONMENT, (
            f"estimate ({ESTIMATED_SECONDS_PER_ENVIRONMENT * 1e3:.0f} ms per environment; "
            f"{certificate} has no usable timing)")
    return per_env, (f"measured: {per_env * 1e3:.1f} ms wall per environment in the "
                     f"calibration of {certificate} (N_p = {n_p} and the others of that run, "
                     f"{timing.get('executor', '?')})")


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def print_rank_table(epsilon: float, conf: float, rank: int, needed: int,
                     certificate: Path | None) -> None:
    """The (R, k) table of a rank-k calibration at ``(epsilon, conf)`` (module docstring)."""
    from nmpc_gap.calibration.ranks import choose_rank, table_sizes
    from nmpc_gap.reporting import markdown_table

    if epsilon >= 1.0 or needed > TABLE_LIMIT:
        return
    sizes = table_sizes(epsilon, conf)
    if rank > 1 and needed not in sizes:
        sizes = sorted({*sizes, needed})
    per_env, source = measured_cost(certificate)
    rows = []
    for n in sizes:
        c = choose_rank(n, epsilon, conf)
        rows.append([n, c.rank, f"{c.confidence:.6f}", f"{c.quantile_level:.4f}",
                     _duration(n * per_env)])
    print(f"\nrank-k calibration (nmpc-gap calibrate --environments R --confidence {conf:g}): "
          f"the k-th largest of R gaps bounds the {1 - epsilon:g} quantile")
    print(markdown_table(["R", "rank k", "confidence", "k-th largest sits at quantile",
                          "calibration wall time"], rows))
    print(f"cost: {source}")
