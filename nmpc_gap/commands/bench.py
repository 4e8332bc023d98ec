"""``nmpc-gap bench {core, mpc, calibration, env, mujoco}``: speed measurements (BENCHMARKS.md)."""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

TARGETS = {  # module with run(*, quick) -> dict and report(dict) -> Markdown
    "core": "nmpc_gap.bench.core",
    "mpc": "nmpc_gap.bench.mpc",
    "calibration": "nmpc_gap.bench.calibration",
    "env": "nmpc_gap.bench.env",
    "mujoco": "nmpc_gap.bench.mujoco",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="speed benchmarks (not tests); prints Markdown",
        description="Run a speed benchmark and print a Markdown table of medians "
        "and ratios, as recorded in BENCHMARKS.md.",
    )
    p.add_argument("target", choices=sorted(TARGETS), help="what to time")
    p.add_argument("--json", type=Path, default=None, help="also write the numbers as JSON")
    p.add_argument("--quick", action="store_true", help="fewer repeats (smoke test)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the states, scenes and draws timed (default 0); another seed "
                        "is an independent side-by-side check")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from nmpc_gap.commands.checks import output_file

    if args.json is not None:  # refused before the benchmark runs, not after
        output_file("--json", args.json)
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    try:
        module = importlib.import_module(TARGETS[args.target])
    except ModuleNotFoundError as exc:
        raise ValueError(f"bench target {args.target!r} is not available: {exc}") from exc
    res = module.run(quick=args.quick, seed=args.seed)
    res["seed"] = args.seed
    print(module.report(res))
    print(f"Seed: {args.seed} (`nmpc-gap bench {args.target} --seed {args.seed}`).")
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    return 0
