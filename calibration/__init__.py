"""Offline gap calibration of the percentile MPC (installed as ``nmpc_gap.calibration``).

Paper Section III-B (Theorem 3) and IV-C. The main entry points:

* :func:`calibrate` — certify the per-step optimality gap over R sampled environments, one
  :class:`~nmpc_gap.mpc.certificate.CalibrationCertificate` per N_p;
* :func:`validate` — check a certificate on fresh environments (the paper's Fig. 4);
* :func:`reference_optimum` — the reference ``J*`` of one MPC problem (samples, rim grid, IPOPT
  refinement with CasADi, exact local search) and :func:`dense_check` for its quality.

CasADi, Gymnasium, Dask and matplotlib are imported only when needed; importing this package
loads none of them. (``calibrate`` and ``validate`` are both submodules and functions; the
functions are bound here eagerly so that ``nmpc_gap.calibration.calibrate`` is always the
function, whichever import happens first.)

Example::

    from nmpc_gap.calibration import calibrate, validate
    cert = calibrate(459, 300, 0.01, workers=2)     # Theorem 3, R = 459, N_p = 300
    print(cert.summary())
    print(validate(cert, 5000, workers=2).summary())
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from nmpc_gap.calibration.calibrate import (
    CalibrationRun,
    ClosedLoopSettings,
    DenseCheckSettings,
    calibrate,
    run_calibration,
)
from nmpc_gap.calibration.checkpoint import Checkpoint, CheckpointError
from nmpc_gap.calibration.validate import (
    ValidationResult,
    clopper_pearson,
    save_validation,
    validate,
)

if TYPE_CHECKING:  # pragma: no cover
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.plots import plot_calibration, plot_gap_distribution, plot_validation
    from nmpc_gap.calibration.reference import (
        DenseCheck,
        ReferenceResult,
        ReferenceSettings,
        dense_check,
        reference_optimum,
    )

_LAZY = {
    "bounds_data": "bounds_provider",
    "reference_optimum": "reference",
    "dense_check": "reference",
    "ReferenceSettings": "reference",
    "ReferenceResult": "reference",
    "DenseCheck": "reference",
    "IpoptSettings": "nlp",
    "plot_gap_distribution": "plots",
    "plot_validation": "plots",
    "plot_calibration": "plots",
}

__all__ = [
    "bounds_data",
    "CalibrationRun",
    "Checkpoint",
    "CheckpointError",
    "ClosedLoopSettings",
    "DenseCheck",
    "DenseCheckSettings",
    "IpoptSettings",
    "ReferenceResult",
    "ReferenceSettings",
    "ValidationResult",
    "calibrate",
    "clopper_pearson",
    "dense_check",
    "plot_calibration",
    "plot_gap_distribution",
    "plot_validation",
    "reference_optimum",
    "run_calibration",
    "save_validation",
    "validate",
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
