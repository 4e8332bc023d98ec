"""``nmpc-gap calibrate``: certify the MPC's per-step optimality gap (Theorem 3, Sec. IV-C).

Without ``--confidence`` the bound is the largest of R = 459 gaps (the paper). ``--confidence C``
certifies the k-th largest gap, k the largest rank with ``P[Bin(R, epsilon) >= k] >= C`` (k = 34
at R = 5000 for 0.01 / 0.99: a bound near the 99 % point of the gaps instead of their maximum);
``--rank K --confidence C`` takes the smallest R at which rank K reaches C (printed). An
unreachable request is refused before anything runs.

Writes, into ``--out`` (default ``./nmpc-gap-calibration/``; not ``calibration/``, which is the
package's source directory in a checkout):

* ``certificate_np{N_p}.json`` for each ``--samples`` value — the
  :class:`~nmpc_gap.mpc.certificate.CalibrationCertificate` that
  ``PercentileMPC.from_certificate`` loads (signed with ``--sign-key FILE``: an Ed25519
  private key or an explicit HMAC-SHA256 key file, see :mod:`nmpc_gap.mpc.signing`);
* ``gaps.npz`` — per-environment gaps, percentile costs and references
  (``np.load(..., allow_pickle=False)``);
* ``calibration_gaps.png`` — the gap distribution per N_p with the bound;
* ``calibration_summary.png`` — one page: certificates, gaps, bound vs rank, reference quality,
  timing;
* ``checkpoint.jsonl`` — finished batches; ``--resume`` continues an interrupted run from it.

Exit status 0 on success, 1 if any environment failed (the certificates are written, marked with
their failures, and refused by the MPC) or a worker process kept dying, 2 on bad arguments
(checked before any file is touched: an existing checkpoint survives them), 130 on Ctrl-C. After
a crash or Ctrl-C the checkpoint keeps every finished batch, and ``--resume`` continues.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import time
from collections.abc import Iterator
from concurrent.futures import Executor
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nmpc_gap.commands.checks import add_problem_arg
from nmpc_gap.commands.family_arg import (
    add_family_arg,
    calibration_family,
    family_units_of,
    reference_from_args,
)
from nmpc_gap.commands.guard import output_lock, sigterm_as_interrupt

if TYPE_CHECKING:  # pragma: no cover - typing only
    from nmpc_gap.calibration.ranks import RankChoice

DEFAULT_OUT = Path("nmpc-gap-calibration")


def add_execution_args(p: argparse.ArgumentParser) -> None:
    """``--workers`` / ``--scheduler``, ``--batch-size``, ``--resume``, ``--no-progress``."""
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=-1,
                    help="worker processes (default -1: every available CPU; 1: in-process)")
    ex.add_argument("--scheduler", metavar="ADDRESS", default=None,
                    help="run on a Dask distributed cluster, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--batch-size", type=int, default=None,
                   help="environments per submitted task (default: ~8 batches per worker)")
    p.add_argument("--resume", action="store_true",
                   help="continue from the checkpoint in --out (default: start afresh)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


SCHEDULER_TIMEOUT = 8.0
"""Seconds ``--scheduler ADDRESS`` waits for a Dask scheduler to answer (the command then
reports within 10 s)."""


def dense_threshold(units: str) -> str:
    """The dense check's threshold (:data:`~nmpc_gap.calibration.aggregate.DENSE_THRESHOLD`)
    in the run's units, e.g. ``"0.0001 m (0.1 mm)"`` for the arena, ``"0.0001 cost"``."""
    from nmpc_gap.calibration.aggregate import DENSE_THRESHOLD

    return f"{DENSE_THRESHOLD:g} {units}" + (" (0.1 mm)" if units == "m" else "")


def check_execution_args(args: argparse.Namespace) -> None:
    """Refuse a bad ``--workers`` / ``--batch-size``, naming the flag (nothing is touched)."""
    from nmpc_gap.calibration.executors import resolve_workers
    from nmpc_gap.certify._validation import check_positive_int

    if args.scheduler is None:
        resolve_workers(args.workers, name="--workers")
    if args.batch_size is not None:
        check_positive_int("--batch-size", args.batch_size)


@contextlib.contextmanager
def execution_workers(args: argparse.Namespace) -> Iterator[int | Executor]:
    """``workers=`` for ``--workers N`` or, with ``--scheduler ADDRESS``, a Dask cluster's
    executor (closed on exit), after :func:`check_execution_args`. An address where no
    scheduler answers within :data:`SCHEDULER_TIMEOUT` seconds is refused naming
    ``--scheduler``."""
    check_execution_args(args)
    if args.scheduler is None:
        yield args.workers
        return
    from nmpc_gap.calibration.executors import DaskExecutor

    try:
        executor = DaskExecutor(args.scheduler, timeout=SCHEDULER_TIMEOUT)
    except (ConnectionError, TypeError, ValueError) as exc:
        raise ValueError(f"--scheduler: {exc}") from None
    with executor:
        yield executor


def choose_rank_args(args: argparse.Namespace) -> RankChoice:
    """``(R, k)`` for ``--environments`` / ``--confidence`` / ``--rank``, errors naming them."""
    from nmpc_gap.calibration.ranks import choose_rank
    from nmpc_gap.certify._validation import check_positive_int, check_probability

    if args.environments is not None:
        check_positive_int("--environments", args.environments)
    if args.confidence is not None:
        check_probability("--confidence", args.confidence, high_open=True)
    if args.rank is not None:
        check_positive_int("--rank", args.rank)
    try:
        return choose_rank(args.environments, args.epsilon, args.confidence, args.rank)
    except ValueError as exc:
        text = str(exc).replace("n_environments", "--environments")
        raise type(exc)(f"--confidence/--rank/--environments: {text}") from None


def check_arguments(args: argparse.Namespace) -> RankChoice:
    """Refuse bad ``calibrate`` arguments, naming the flag, before any file is touched; return
    the resolved ``(R, rank)``."""
    from nmpc_gap.arena.waypoint import MPCConfig
    from nmpc_gap.certify._validation import check_positive_int, check_probability
    from nmpc_gap.commands.checks import (
        ENVIRONMENT_BYTES,
        check_count_fits,
        check_samples_fit,
        check_seed,
        input_file,
        output_dir,
    )

    output_dir("--out", args.out)
    check_probability("--epsilon", args.epsilon, high_open=True)
    check_seed("--seed", args.seed)
    choice = choose_rank_args(args)
    check_count_fits("--environments", choice.n_environments,
                     ENVIRONMENT_BYTES * max(1, len(args.samples)))
    horizon = MPCConfig().horizon
    for n in args.samples:
        check_samples_fit("--samples", check_positive_int("--samples", n), horizon)
    if args.reference_samples is not None:
        check_samples_fit("--reference-samples",
                          check_positive_int("--reference-samples", args.reference_samples),
                          horizon)
    if getattr(args, "sign_key", None) is not None:
        input_file("--sign-key", args.sign_key)
    check_execution_args(args)
    return choice


def checked_family(args: argparse.Namespace, load: Any = calibration_family) -> Any:
    """``load(args)`` (the family of ``--family``, whose loader already runs its
    ``identity()``, ``configuration()`` and ``units``), with any error of the family's code
    that escapes it (e.g. a ``SystemExit``) as one ValueError naming ``--family``, before
    anything runs."""
    try:
        family = load(args)
    except (KeyboardInterrupt, MemoryError):
        raise
    except BaseException as exc:  # noqa: BLE001 - the family's own code: reported by name
        text = str(exc)
        if text.startswith("--") or getattr(args, "family", None) is None:
            raise ValueError(text) from None
        raise ValueError(f"--family {args.family}: {type(exc).__name__}: {exc}") from None
    return family


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="certify the MPC's per-step optimality gap over R environments (Theorem 3)",
        description="Sample R environments, solve each MPC problem with the percentile "
        "controller (N_p samples) and against a CasADi-refined reference optimum, and certify "
        "the largest gap: a fresh step's gap is below it with probability 1-epsilon at "
        "confidence 1-(1-epsilon)^R. With --confidence C the k-th largest gap for the largest "
        "k with P[Bin(R, epsilon) >= k] >= C (near the 1-epsilon quantile for large R). "
        "Writes certificate_np{N_p}.json, gaps.npz and a plot.",
    )
    p.add_argument("--environments", type=int, default=None, metavar="R",
                   help="number of environments R (default 459: confidence 0.99 at 0.01 with "
                   "rank 1; with --confidence and --rank: the smallest R that reaches it)")
    p.add_argument("--confidence", type=float, default=None, metavar="C",
                   help="required confidence: certify the k-th largest gap for the largest k "
                   "with P[Bin(R, epsilon) >= k] >= C (tighter as R grows; default: rank 1, "
                   "the paper)")
    p.add_argument("--rank", type=int, default=None, metavar="K",
                   help="certify the K-th largest gap (1 = the maximum); with --confidence, R "
                   "defaults to the smallest that reaches it")
    p.add_argument("--samples", type=int, nargs="+", default=[300], metavar="N_p",
                   help="N_p of the controller; several values share environments (default 300)")
    p.add_argument("--epsilon", type=float, default=0.01, help="probability level (0.01)")
    p.add_argument("--states", choices=("start", "closed_loop"), default="start",
                   help="pose problems at start poses (paper) or at closed-loop states")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT,
                   help=f"output directory (default ./{DEFAULT_OUT}/)")
    p.add_argument("--dense-check", type=float, default=0.1, metavar="FRACTION",
                   help="share of environments whose reference is checked by a 200000-point "
                   "dense search (default 0.1)")
    p.add_argument("--reference", choices=("default", "sampled"), default="default",
                   help="reference optimum of a --family: 'default' a constrained multistart "
                   "on the explicit constraints (checked by an independent larger one), "
                   "'sampled' the best samples polished by scipy (nmpc-gap <= 0.1); the arena "
                   "has its own (CasADi/IPOPT)")
    p.add_argument("--reference-samples", type=int, default=None,
                   help="uniform samples of the reference search (default 2000, the paper's; "
                   "4000 for the constrained multistart)")
    p.add_argument("--top-k", type=int, default=None,
                   help="arena: most IPOPT refinements per environment, run only from "
                   "local-search results still descending (default 5); a --family: the starts "
                   "at the best distinct samples (default 8; --reference sampled: 5)")
    p.add_argument("--sign-key", type=Path, default=None, metavar="FILE",
                   help="sign each certificate: an Ed25519 private key (PEM, DER or OpenSSH; "
                   "openssl genpkey -algorithm ed25519) or an HMAC-SHA256 key file "
                   "('hmac:<hex>' or all hex, >= 32 bytes)")
    add_problem_arg(p)
    add_family_arg(p)
    add_execution_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    choice = check_arguments(args)
    family = checked_family(args)
    if not getattr(family, "is_the_papers", False) and choice.how == "paper":
        choice = dataclasses.replace(choice, how="the largest gap")  # rank 1 is the paper's
    from nmpc_gap.commands.checks import key_arg

    sign_key = None
    if args.sign_key is not None:  # a bad key is refused before anything is computed
        sign_key = key_arg("--sign-key", args.sign_key, sign=True)
    out: Path = args.out
    # the scheduler first (nothing is created if it does not answer), then one run per --out
    with execution_workers(args) as workers, output_lock("--out", out), \
            sigterm_as_interrupt():
        return _run(args, choice, family, sign_key, out, workers)


def _run(args: argparse.Namespace, choice: RankChoice, family: Any, sign_key: Any,
         out: Path, workers: int | Executor) -> int:
    from nmpc_gap.calibration.driver import run_calibration

    units = family_units_of(family)
    checkpoint = out / "checkpoint.jsonl"
    if args.resume and not checkpoint.exists():
        print(f"nmpc-gap calibrate: no checkpoint at {checkpoint}; starting afresh",
              file=sys.stderr)
    print(f"nmpc-gap calibrate: {choice.describe()}")
    t0 = time.perf_counter()
    try:
        res = run_calibration(
            choice.n_environments,
            args.samples,
            args.epsilon,
            rank=choice.rank,
            seed=args.seed,
            workers=workers,
            checkpoint=checkpoint,
            resume=args.resume,
            progress=not args.no_progress,
            reference=reference_from_args(args, family),
            family=family,
            dense_check=args.dense_check,
            batch_size=args.batch_size,
        )
    except KeyboardInterrupt:
        print(f"nmpc-gap calibrate: interrupted; finished batches are in {checkpoint}; run the "
              "same command with --resume to continue", file=sys.stderr)
        raise
    paths = res.save(out, sign_key=sign_key)
    wall = time.perf_counter() - t0
    for n in res.spec.n_samples:
        cert = res.certificates[n]
        print((cert if sign_key is None else cert.signed(sign_key)).summary())
        dc = cert.reference.get("dense_check", {})
        if dc.get("n_checked"):
            print(f"  reference check: a {dc['n_points']}-point dense search beat the reference "
                  f"by > {dense_threshold(units)} in {dc['beaten_count']}/{dc['n_checked']} "
                  f"environments (max {dc['max_beaten_by']:.2g} {units})")
        print(f"  -> {paths[f'certificate_np{n}']}")
    print(f"gaps: {paths['gaps']}  plot: {paths.get('plot')}  ({wall:.1f} s, "
          f"{res.timing['executor']})")
    first = next(iter(res.certificates.values()))
    if first.failures:
        print(f"nmpc-gap calibrate: {first.failures} environment(s) failed, e.g. "
              f"{first.failed[:3]}; the certificates are NOT usable (a bound with missing gaps "
              "is not a certificate)", file=sys.stderr)
        return 1
    refused = {n: c.reference_check_failure() for n, c in res.certificates.items()}
    refused = {n: why for n, why in refused.items() if why is not None}
    for n, why in refused.items():
        print(f"nmpc-gap calibrate: N_p = {n}: certificate written but NOT usable: {why}",
              file=sys.stderr)
    return 1 if refused else 0
