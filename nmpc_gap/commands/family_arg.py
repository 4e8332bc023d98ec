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
    """The family ``--family`` names (None: the arena); a bad one is refused naming the flag."""
    text = getattr(args, "family", None)
    if text is None:
        return None
    from nmpc_gap.calibration.family import ArenaFamily, load_family

    try:
        family = load_family(text)
    except (ValueError, TypeError) as exc:
        raise type(exc)(f"--family: {exc}") from None
    return None if isinstance(family, ArenaFamily) and family == ArenaFamily() else family


def reference_from_args(args: argparse.Namespace, family: Any) -> Any:
    """``--reference-samples`` / ``--top-k`` as the arena's or a family's reference settings."""
    from nmpc_gap.calibration.family import ArenaFamily

    if family is None or isinstance(family, ArenaFamily):
        from nmpc_gap.calibration.reference import ReferenceSettings

        return ReferenceSettings(n_samples=args.reference_samples, top_k=args.top_k)
    from nmpc_gap.calibration.family_reference import FamilyReferenceSettings

    return FamilyReferenceSettings(n_samples=args.reference_samples, top_k=args.top_k)
