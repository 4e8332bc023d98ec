"""Offline gap calibration of the percentile MPC (installed as ``nmpc_gap.calibration``).

Paper Section III-B (Theorem 3) and IV-C. The main entry points:

* :func:`calibrate` — certify the per-step optimality gap over R sampled environments: one
  :class:`~nmpc_gap.mpc.certificate.CalibrationCertificate`; :func:`run_calibration` — several
  ``N_p`` on shared environments, the whole :class:`CalibrationRun` (records, gaps, ``save()``);
* ``family=`` (both) — certify your own controller: any object with ``name`` and
  ``sample(rng)`` returning a problem with ``.cost(Z)`` and ``.space``
  (:mod:`nmpc_gap.mpc.family`; :class:`ArenaFamily` is the built-in arena, the default);
* :func:`validate` — check a certificate on fresh environments (the paper's Fig. 4), one
  :class:`ValidationResult`; :func:`validate_many` — several certificates on shared
  environments;
* :func:`reference_optimum` — the reference ``J*`` of one MPC problem (samples, rim grid, exact
  local search and polish, IPOPT refinement with CasADi where a candidate still descends, a
  follow-up search) and :func:`dense_check` for its quality.

Parallelism is one argument, ``workers``: an int (a process pool; 1 = in-process, -1 = every
CPU) or any :class:`concurrent.futures.Executor` (:class:`DaskExecutor` for a Dask cluster).
The keyword options are listed once, in :class:`CalibrationOptions` and
:class:`ExecutionOptions`.

The modules, one job each: :mod:`.spec` (run spec and seeding), :mod:`.options` (the keyword
options), :mod:`.environments` (per-environment work), :mod:`.aggregate` (figures and
certificates), :mod:`.run` (the run object and its files), :mod:`.driver` (batches, checkpoint,
progress; :func:`calibrate`), :mod:`.validation`, :mod:`.reference` and :mod:`.nlp` (the
reference optimum), :mod:`.checkpoint`, :mod:`.executors`, :mod:`.plots` and :mod:`.summary_plot`,
:mod:`.bounds_provider`
(the NMPC gap pool of ``nmpc-gap reproduce bounds``).

CasADi, Gymnasium, Dask and matplotlib are imported only when needed; importing this package
loads none of them.

Example::

    from nmpc_gap.calibration import calibrate, validate
    cert = calibrate(459, 300, 0.01, workers=2)     # Theorem 3, R = 459, N_p = 300
    print(cert.summary())
    print(validate(cert, 5000, workers=2).summary())
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from nmpc_gap.calibration.arena_family import ArenaFamily, ClosedLoopSettings
from nmpc_gap.calibration.checked_reference import StrongReference, StructuredReference
from nmpc_gap.calibration.checkpoint import Checkpoint, CheckpointError
from nmpc_gap.calibration.driver import calibrate, run_calibration
from nmpc_gap.calibration.executors import DaskExecutor
from nmpc_gap.calibration.family import load_family
from nmpc_gap.calibration.family_reference import FamilyReferenceSettings
from nmpc_gap.calibration.options import CalibrationOptions, ExecutionOptions
from nmpc_gap.calibration.ranks import ConfidenceUnreachableError, RankChoice, choose_rank
from nmpc_gap.calibration.references import Reference, ReferenceResult
from nmpc_gap.calibration.run import CalibrationRun
from nmpc_gap.calibration.spec import DenseCheckSettings
from nmpc_gap.calibration.strong_check import StrongCheckSettings
from nmpc_gap.calibration.structured_reference import (
    StructuredReferenceSettings,
    default_reference,
)
from nmpc_gap.calibration.validation import (
    ValidationResult,
    save_validation,
    validate,
    validate_many,
)
from nmpc_gap.certify.binomial import clopper_pearson

if TYPE_CHECKING:  # pragma: no cover
    from nmpc_gap.calibration.arena_reference import ArenaReference
    from nmpc_gap.calibration.bounds_provider import bounds_data
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.plots import plot_calibration, plot_gap_distribution, plot_validation
    from nmpc_gap.calibration.reference import (
        ArenaSearchResult,
        DenseCheck,
        ReferenceSettings,
        dense_check,
        reference_optimum,
    )
    from nmpc_gap.calibration.summary_plot import plot_calibration_summary

_LAZY = {
    "bounds_data": "bounds_provider",
    "reference_optimum": "reference",
    "dense_check": "reference",
    "ReferenceSettings": "reference",
    "ArenaReference": "arena_reference",
    "ArenaSearchResult": "reference",
    "DenseCheck": "reference",
    "IpoptSettings": "nlp",
    "plot_gap_distribution": "plots",
    "plot_validation": "plots",
    "plot_calibration": "plots",
    "plot_calibration_summary": "summary_plot",
}

__all__ = [
    "ArenaFamily",
    "ArenaReference",
    "ArenaSearchResult",
    "Reference",
    "StrongCheckSettings",
    "StrongReference",
    "StructuredReference",
    "StructuredReferenceSettings",
    "default_reference",
    "FamilyReferenceSettings",
    "load_family",
    "bounds_data",
    "CalibrationOptions",
    "CalibrationRun",
    "Checkpoint",
    "CheckpointError",
    "ConfidenceUnreachableError",
    "ClosedLoopSettings",
    "DaskExecutor",
    "DenseCheck",
    "DenseCheckSettings",
    "ExecutionOptions",
    "IpoptSettings",
    "ReferenceResult",
    "ReferenceSettings",
    "RankChoice",
    "ValidationResult",
    "calibrate",
    "choose_rank",
    "clopper_pearson",
    "dense_check",
    "plot_calibration",
    "plot_calibration_summary",
    "plot_gap_distribution",
    "plot_validation",
    "reference_optimum",
    "run_calibration",
    "save_validation",
    "validate",
    "validate_many",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
