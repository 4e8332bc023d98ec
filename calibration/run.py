"""The outcome of a calibration run, and its files (certificates, gaps, plot)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nmpc_gap.calibration.files import savez_atomic
from nmpc_gap.calibration.spec import RunSpec
from nmpc_gap.mpc.certificate import CalibrationCertificate

__all__ = ["CalibrationRun"]


@dataclass(frozen=True, eq=False)
class CalibrationRun:
    """Everything a calibration run produced.

    Attributes
    ----------
    spec : RunSpec
    records : tuple of dict
        One JSON-able record per environment, ordered by index (see
        :func:`~nmpc_gap.calibration.environments.compute_environment`).
    certificates : dict
        ``N_p -> CalibrationCertificate``.
    epsilon : float
    timing : dict
    """

    spec: RunSpec
    records: tuple[dict[str, Any], ...]
    certificates: dict[int, CalibrationCertificate]
    epsilon: float
    timing: dict[str, Any] = field(default_factory=dict)

    @property
    def certificate(self) -> CalibrationCertificate:
        """The certificate when the run had a single ``N_p``."""
        if len(self.certificates) != 1:
            raise ValueError(f"the run has {len(self.certificates)} certificates (N_p = "
                             f"{sorted(self.certificates)}); use .certificates[N_p]")
        return next(iter(self.certificates.values()))

    def gaps(self) -> np.ndarray:
        """``(len(n_samples), R)`` gaps, NaN where an environment failed."""
        out = np.full((len(self.spec.n_samples), len(self.records)), np.nan)
        for j, r in enumerate(self.records):
            if r.get("ok"):
                out[:, j] = r["gap"]
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """Per-environment arrays (no object dtype, loadable with ``allow_pickle=False``)."""
        n = len(self.records)
        m = len(self.spec.n_samples)
        pct = np.full((m, n), np.nan)
        ref = np.full((m, n), np.nan)
        best = np.full((m, n), np.nan)
        for j, r in enumerate(self.records):
            if r.get("ok"):
                pct[:, j] = r["percentile_cost"]
                ref[:, j] = r["reference"]
                best[:, j] = r["best_sample"]
        return {
            "n_samples": np.array(self.spec.n_samples, dtype=np.int64),
            "index": np.array([r["index"] for r in self.records], dtype=np.int64),
            "gaps": self.gaps(),
            "percentile_cost": pct,
            "reference": ref,
            "best_sample": best,
            "failed": np.array([not r.get("ok") for r in self.records]),
            "bound": np.array([self.certificates[n].bound for n in self.spec.n_samples]),
            "config_hash": np.array([self.certificates[n].config_hash
                                     for n in self.spec.n_samples]),
            "seed": np.array(self.spec.seed, dtype=np.int64),
            "epsilon": np.array(self.epsilon),
            "states": np.array(self.spec.states),
        }

    def save(self, out_dir: str | os.PathLike[str], *, plot: bool = True) -> dict[str, Path]:
        """Write ``certificate_np{N_p}.json`` per N_p, ``gaps.npz`` and ``calibration_gaps.png``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths: dict[str, Path] = {}
        for n, cert in self.certificates.items():
            p = out / f"certificate_np{n}.json"
            cert.to_json(p)
            paths[f"certificate_np{n}"] = p
        paths["gaps"] = savez_atomic(out / "gaps.npz", self.arrays())
        if plot:
            from nmpc_gap.calibration.plots import plot_calibration

            fig = plot_calibration(self)
            p = out / "calibration_gaps.png"
            fig.savefig(p, dpi=120)
            paths["plot"] = p
        return paths
