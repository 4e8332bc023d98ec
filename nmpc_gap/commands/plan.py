"""``nmpc-gap plan``: sample-size arithmetic of Theorem 1 / Theorem 3."""

from __future__ import annotations

import argparse

from nmpc_gap.certify._validation import check_positive_int, check_probability
from nmpc_gap.certify.sample_size import confidence, epsilon_for, samples_needed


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
    p.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    """Validate the flags, naming each one (``--epsilon must be in (0, 1], got 1.5``)."""
    if args.epsilon is not None:
        check_probability("--epsilon", args.epsilon)
    if args.confidence is not None:
        check_probability("--confidence", args.confidence, high_open=True)
    check_positive_int("--rank", args.rank)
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
