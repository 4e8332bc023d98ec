"""``--family module:attribute`` of ``calibrate`` and ``validate`` (the arena the default).

The module is found as ``python -m`` finds one: the current folder is searched first (put on
``sys.path[0]`` for the run, and so for the spawned workers, which inherit ``sys.path``), then
the installed packages. Whatever goes wrong while the family is loaded -- no such module, a
``SyntaxError`` in it, an exception raised on import, a factory or ``identity()`` /
``configuration()`` that raises -- is one line naming ``--family`` (exit status 2), never a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Any

HELP = ("problem family to certify: MODULE:ATTRIBUTE naming a family object or a zero-argument "
        "callable (e.g. a class) returning one. MODULE is searched in the current folder first, "
        "as `python -m` does (so `--family quad:QuadObstacle` finds ./quad.py), then among the "
        "installed packages (e.g. nmpc_gap.families:BicycleCorridor). Default: the built-in "
        "arena")


def add_family_arg(p: argparse.ArgumentParser) -> None:
    """The ``--family`` option."""
    p.add_argument("--family", metavar="MODULE:ATTRIBUTE", default=None, help=HELP)


def _cwd_first() -> str:
    """Put the current folder on ``sys.path[0]`` (once) and return it."""
    cwd = os.getcwd()
    if not sys.path or os.path.abspath(sys.path[0] or os.curdir) != cwd:
        if cwd in sys.path:
            sys.path.remove(cwd)
        sys.path.insert(0, cwd)
    return cwd


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or "(no message)"
    return f"{type(exc).__name__}: {text}"


def import_family_module(text: str) -> None:
    """Import the module of ``module:attribute`` from the current folder or the installed
    packages; a ValueError (one line, naming the module and ``sys.path[0]``) if that fails."""
    module = str(text).partition(":")[0]
    if not module or ":" not in str(text):
        return  # load_family names the malformed value
    where = _cwd_first()
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as exc:
        missing = exc.name or module
        if missing == module or module.startswith(f"{missing}."):
            raise ValueError(
                f"--family {text}: no module named {missing!r} in the current folder "
                f"(sys.path[0] = {where}) nor among the installed packages; run from the folder "
                f"that holds {module.split('.')[0]}.py, or give an importable module") from None
        raise ValueError(f"--family {text}: importing {module!r} failed: it needs the module "
                         f"{missing!r}, which is not installed (sys.path[0] = {where})") from None
    except SyntaxError as exc:
        raise ValueError(f"--family {text}: module {module!r} has a SyntaxError: {exc.msg} "
                         f"({exc.filename}, line {exc.lineno})") from None
    except Exception as exc:  # noqa: BLE001 - the user's module raised on import
        raise ValueError(f"--family {text}: importing module {module!r} raised "
                         f"{_one_line(exc)}") from None


def family_from_args(args: argparse.Namespace) -> Any:
    """The family ``--family`` names (None when not given); a bad one is refused naming the
    flag."""
    text = getattr(args, "family", None)
    if text is None:
        return None
    from nmpc_gap.calibration.family import load_family
    from nmpc_gap.mpc.family import family_units, identity_hash, stated_configuration

    import_family_module(text)
    try:
        family = load_family(text)
    except (ValueError, TypeError) as exc:
        raise type(exc)(f"--family: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - the user's factory raised
        raise ValueError(f"--family {text}: making the family raised {_one_line(exc)}") from None
    for what, check in (("identity()", identity_hash), ("configuration()", stated_configuration),
                        ("units", family_units)):
        try:
            check(family)
        except Exception as exc:  # noqa: BLE001 - refused before any environment runs
            raise ValueError(f"--family {text}: the family's {what} raised "
                             f"{_one_line(exc)}") from None
    return family


def calibration_family(args: argparse.Namespace) -> Any:
    """The family ``calibrate`` certifies: ``--family``'s, or (the default) the arena of
    ``--problem`` and ``--states``, which apply to the arena only."""
    from nmpc_gap.commands.checks import problem_line_of_sight

    family = family_from_args(args)
    arena_flags = [flag for flag, given in (
        ("--problem paper", not problem_line_of_sight(args)),
        ("--states closed_loop", getattr(args, "states", "start") != "start")) if given]
    if family is None:  # the default: the arena of --problem and --states
        from nmpc_gap.arena.waypoint import MPCConfig
        from nmpc_gap.calibration.arena_family import ArenaFamily

        return ArenaFamily(config=MPCConfig(line_of_sight=problem_line_of_sight(args)),
                           states=getattr(args, "states", "start"))
    if arena_flags:
        raise ValueError(f"{' and '.join(arena_flags)}: the arena's waypoint problem and states; "
                         f"--family {args.family} defines its own")
    return family


def family_units_of(family: Any) -> str:
    """The units of a family's costs (``"cost"`` where it states none)."""
    from nmpc_gap.mpc.family import family_units

    return family_units(family) or "cost"


def reference_from_args(args: argparse.Namespace, family: Any) -> Any:
    """``--reference`` / ``--reference-samples`` / ``--top-k`` as the family's reference
    settings: the arena's CasADi search; for another family the constrained multistart
    (``default``) or the sampled search with its polished best ``top_k`` (``sampled``)."""
    from nmpc_gap.calibration.family_reference import FamilyReferenceSettings
    from nmpc_gap.calibration.structured_reference import StructuredReferenceSettings

    kind = getattr(family, "reference_settings_type", None)
    choice = getattr(args, "reference", "default")
    if kind is not None:  # the family's own settings (the arena's CasADi search)
        if choice != "default":
            raise ValueError(f"--reference {choice}: family {family.name!r} has its own "
                             "reference; use --reference-samples / --top-k")
        given = {k: v for k, v in (("n_samples", args.reference_samples),
                                   ("top_k", args.top_k)) if v is not None}
        return kind(**given)
    if choice == "sampled":
        given = {k: v for k, v in (("n_samples", args.reference_samples),
                                   ("top_k", args.top_k)) if v is not None}
        return FamilyReferenceSettings(**given)
    given = {k: v for k, v in (("n_samples", args.reference_samples),
                               ("n_best", args.top_k)) if v is not None}
    return StructuredReferenceSettings(**given)  # --top-k: its starts at the best samples
