"""``nmpc-gap reproduce``: re-run the paper's experiments and write a report.

Targets (paper Section IV):

========== ============================================================== =====================
target     what                                                           module
========== ============================================================== =====================
tsp        Fig. tsp_examples: Theorem 2 on a 10-node TSP                  experiments/tsp.py
benchmarks Table benchmark data: Theorem 2 on 6 benchmark functions       experiments/benchmarks.py
subset     Fig. changing_V: p versus the subset fraction chi              experiments/subset.py
nmpc       Fig. mpc_gap_info: Theorem 3 for the unicycle NMPC             experiments/nmpc.py
bounds     bound checks                                                   experiments/bounds.py
all        every target whose module exists
========== ============================================================== =====================

Each target is a module ``nmpc_gap.experiments.<target>`` with ``run(out_dir, *, quick, seed,
progress) -> dict`` that writes ``<target>.md``, ``<target>.json`` and its PNGs into ``out_dir``
(see :mod:`nmpc_gap.experiments.report`). Adding a target means adding its module and, if it is
new, its name to :data:`TARGETS`. After the targets ran, ``out_dir/REPRODUCTION.md`` is written:
the sections of this run in :data:`TARGETS` order, followed by sections that earlier runs left
in ``out_dir`` (marked as such), so running the targets one at a time still gives a complete
report.
"""

from __future__ import annotations

import argparse
import importlib
import pathlib
import sys
from types import ModuleType

TARGETS: tuple[str, ...] = ("tsp", "benchmarks", "subset", "nmpc", "bounds")
"""Known reproduction targets, in report order."""

REPORT_NAME = "REPRODUCTION.md"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help="re-run the paper's experiments (TSP, benchmark table, subset study, ...)",
        description="Re-run experiments of Akella & Ames (Section IV). Each target writes a "
        "Markdown section DIR/<target>.md, its numbers DIR/<target>.json and PNG figures; "
        "DIR/REPRODUCTION.md collects the sections. Targets: "
        + ", ".join((*TARGETS, "all")) + ".",
    )
    p.add_argument("targets", nargs="+", metavar="TARGET",
                   help="one or more of " + ", ".join((*TARGETS, "all")))
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("nmpc-gap-reproduction"),
                   metavar="DIR", help="output directory (default: ./nmpc-gap-reproduction; "
                   "the committed results are regenerated with --out reproduction)")
    p.add_argument("--quick", action="store_true",
                   help="small versions that run in seconds (used by the test suite)")
    p.add_argument("--seed", type=int, default=0, help="root seed (default: 0)")
    p.add_argument("--no-progress", dest="progress", action="store_false",
                   help="do not show progress bars")
    p.set_defaults(func=run)


def load_target(name: str) -> ModuleType | None:
    """Import ``nmpc_gap.experiments.<name>``; None if that module does not exist (yet)."""
    modname = f"nmpc_gap.experiments.{name}"
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        if exc.name != modname:
            raise
        return None


def _resolve(requested: list[str]) -> tuple[list[tuple[str, ModuleType]], list[str]]:
    """Targets to run (with their modules) and notes on targets skipped by ``all``."""
    unknown = [t for t in requested if t not in (*TARGETS, "all")]
    if unknown:
        raise ValueError(
            f"unknown reproduce target(s) {', '.join(map(repr, unknown))}; "
            f"choose from {', '.join((*TARGETS, 'all'))}"
        )
    names: list[str] = []
    for t in requested:
        for n in TARGETS if t == "all" else (t,):
            if n not in names:
                names.append(n)
    chosen, notes = [], []
    for n in names:
        module = load_target(n)
        if module is None:
            if "all" in requested and n not in requested:
                notes.append(f"target '{n}' skipped: module nmpc_gap.experiments.{n} "
                             "is not available in this version")
                continue
            raise ValueError(
                f"reproduce target '{n}' is not available: module nmpc_gap.experiments.{n} "
                "does not exist in this version"
            )
        if not callable(getattr(module, "run", None)):
            raise TypeError(f"nmpc_gap.experiments.{n} has no run(out_dir, ...) function")
        chosen.append((n, module))
    return chosen, notes


def write_report(out_dir: pathlib.Path, ran: list[str], notes: list[str]) -> pathlib.Path:
    """Write ``out_dir/REPRODUCTION.md`` from the ``<target>.md`` sections present there."""
    parts = [
        "# Reproduction of Akella & Ames, Section IV",
        "",
        "Generated by `nmpc-gap reproduce`. Each section states the command that produced it; "
        "the numbers are in the matching `<target>.json`.",
        "",
    ]
    earlier = [t for t in TARGETS if t not in ran and (out_dir / f"{t}.md").is_file()]
    if earlier:
        parts += [
            "Sections from earlier runs in this directory (not re-run this time): "
            + ", ".join(f"`{t}`" for t in earlier) + ".",
            "",
        ]
    parts += [f"- {n}" for n in notes]
    if notes:
        parts.append("")
    for t in TARGETS:
        section = out_dir / f"{t}.md"
        if t in ran or t in earlier:
            parts += [section.read_text().rstrip("\n"), ""]
    path = out_dir / REPORT_NAME
    path.write_text("\n".join(parts).rstrip("\n") + "\n")
    return path


def run(args: argparse.Namespace) -> int:
    from nmpc_gap.commands.checks import output_dir

    chosen, notes = _resolve(list(args.targets))
    out_dir = output_dir("--out", args.out)
    for n in notes:
        print(f"nmpc-gap reproduce: {n}", file=sys.stderr)
    out_dir.mkdir(parents=True, exist_ok=True)
    ran: list[str] = []
    for name, module in chosen:
        print(f"nmpc-gap reproduce: running {name}{' (quick)' if args.quick else ''} ...",
              file=sys.stderr)
        module.run(out_dir, quick=bool(args.quick), seed=int(args.seed),
                   progress=bool(args.progress))
        if not (out_dir / f"{name}.md").is_file():
            raise FileNotFoundError(f"target '{name}' did not write {out_dir / (name + '.md')}")
        ran.append(name)
        print(f"nmpc-gap reproduce: wrote {out_dir / (name + '.md')}", file=sys.stderr)
    report = write_report(out_dir, ran, notes)
    print(f"nmpc-gap reproduce: wrote {report}", file=sys.stderr)
    return 0
