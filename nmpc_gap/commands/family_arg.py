"""``--family module:attribute`` of ``calibrate`` and ``validate`` (the arena the default)."""

from __future__ import annotations

import argparse
from typing import Any


def add_family_arg(p: argparse.ArgumentParser) -> None:
    """The ``--family`` option."""
    p.add_argument("--family", metavar="MODULE:ATTRIBUTE", default=None,
                   help="problem family to certify: a family object or a zero-argument "
                   "callable returning one, e.g. nmpc_gap.families:BicycleCorridor (default: "
                   "the built-in arena)")


def family_from_args(args: argparse.Namespace) -> Any:
    """The family ``--family`` names (None when not given); a bad one is refused naming the
    flag."""
    text = getattr(args, "family", None)
    if text is None:
        return None
    from nmpc_gap.calibration.family import load_family

    try:
        return load_family(text)
    except (ValueError, TypeError) as exc:
        raise type(exc)(f"--family: {exc}") from None


def calibration_family(args: argparse.Namespace) -> Any:
    """The family ``calibrate`` certifies: ``--family``'s, or (the default) the arena of
    ``--problem`` and ``--states``, which apply to the arena only."""
    from nmpc_gap.commands.checks import problem_line_of_sight

    family = family_from_args(args)
    arena_flags = [flag for flag, given in (
        ("--problem paper", not problem_line_of_sight(args)),
        ("--states closed_loop", getattr(args, "states", "start") != "start")) if given]
    if family is None:
        from nmpc_gap.arena.waypoint import MPCConfig
        from nmpc_gap.calibration.arena_family import ArenaFamily

        return ArenaFamily(config=MPCConfig(line_of_sight=problem_line_of_sight(args)),
                           states=getattr(args, "states", "start"))
    if arena_flags:
        raise ValueError(f"{' and '.join(arena_flags)}: the arena's waypoint problem and states; "
                         f"--family {args.family} defines its own")
    return family


def reference_from_args(args: argparse.Namespace, family: Any) -> Any:
    """``--reference-samples`` / ``--top-k`` as the family's reference settings (the arena's
    CasADi reference or the sampled default: samples, then the polished best ``top_k``)."""
    from nmpc_gap.calibration.family_reference import FamilyReferenceSettings

    kind = getattr(family, "reference_settings_type", FamilyReferenceSettings)
    return kind(n_samples=args.reference_samples, top_k=args.top_k)
