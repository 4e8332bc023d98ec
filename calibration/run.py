"""The outcome of a calibration run, and its files (certificates, gaps, plot)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nmpc_gap.calibration.files import savez_atomic
from nmpc_gap.calibration.spec import RunSpec
from nmpc_gap.mpc.certificate import GAPS_FILE, CalibrationCertificate
from nmpc_gap.mpc.signing import SigningKey, as_signing_key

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

    def save(self, out_dir: str | os.PathLike[str], *, plot: bool = True,
             sign_key: SigningKey | bytes | str | os.PathLike[str] | None = None
             ) -> dict[str, Path]:
        """Write ``gaps.npz``, ``certificate_np{N_p}.json`` per N_p, ``calibration_gaps.png`` and
        the one-page ``calibration_summary.png`` (the plots unless ``plot=False``).

        With ``sign_key`` (:mod:`nmpc_gap.mpc.signing`: an HMAC secret or an Ed25519 private
        key) each written certificate carries a signature of its content digest. The gaps are
        written first: a certificate is checked against the ``gaps.npz`` beside it on load.
        """
        key = None if sign_key is None else as_signing_key(sign_key)
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths: dict[str, Path] = {"gaps": savez_atomic(out / GAPS_FILE, self.arrays())}
        for n, cert in self.certificates.items():
            p = out / f"certificate_np{n}.json"
            (cert if key is None else cert.signed(key)).to_json(p)
            paths[f"certificate_np{n}"] = p
        if plot:
            from nmpc_gap.calibration.plots import plot_calibration

            fig = plot_calibration(self)
            p = out / "calibration_gaps.png"
            fig.savefig(p, dpi=120)
            paths["plot"] = p
            from nmpc_gap.calibration.summary_plot import plot_calibration_summary

            p = out / "calibration_summary.png"
            plot_calibration_summary(self).savefig(p, dpi=100)
            paths["summary"] = p
        return paths
