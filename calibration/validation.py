"""Empirical validation of a calibration certificate (paper Section IV-C, Fig. 4).

The paper checks Theorem 3 by drawing 50 000 further environments, computing the gap of the
percentile solution in each exactly as during calibration, and comparing the empirical
distribution with the certified bound: the bound should exceed the empirical 99 % cutoff.
:func:`validate` does that for a :class:`~nmpc_gap.mpc.certificate.CalibrationCertificate`
(:func:`validate_many` for several, one per ``N_p``, sharing environments and references) and
also reports the fraction of gaps at or under the bound with a Clopper-Pearson interval:
Theorem 3 claims
``P[gap <= bound] >= 1 - epsilon`` (with the certificate's confidence), so an interval lying
wholly below ``1 - epsilon`` would refute the certificate.

The validation problems are built from the certificate itself: controller settings, scene
distribution, states mode, reference settings (the same reference as the calibration; the run
is refused if this package's controller configuration does not hash to the certificate's).
Environments are fresh: validation environment ``j`` uses
``np.random.SeedSequence(seed, spawn_key=(2**31, j))`` (default ``seed`` = the certificate's),
disjoint from every calibration environment ``SeedSequence(seed, spawn_key=(i,))``,
``i < 2**31``.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Unpack

import numpy as np

from nmpc_gap.calibration.aggregate import gap_quantile, reference_figures, split_records
from nmpc_gap.calibration.arena_family import ArenaFamily
from nmpc_gap.calibration.driver import execute
from nmpc_gap.calibration.family import FamilySpec
from nmpc_gap.calibration.files import savez_atomic, write_text_atomic
from nmpc_gap.calibration.options import VALIDATION_DEFAULTS, ValidationOptions, split_options
from nmpc_gap.calibration.spec import DenseCheckSettings, RunSpec, as_reference, reference_method
from nmpc_gap.certify._validation import check_positive_int, check_probability
from nmpc_gap.certify.binomial import clopper_pearson
from nmpc_gap.certify.records import CertificateError, to_jsonable
from nmpc_gap.mpc.certificate import (
    CalibrationCertificate,
    CertificateMismatchError,
    KeySource,
    config_hash,
    diff_configs,
)
from nmpc_gap.mpc.family import check_family
from nmpc_gap.mpc.signing import as_signing_key

__all__ = ["ValidationResult", "validate", "validate_many", "save_validation",
           "spec_from_certificates"]

CertificateSource = CalibrationCertificate | str | os.PathLike[str]
"""A certificate, or the path of its JSON file."""


@dataclass(frozen=True, eq=False)
class ValidationResult:
    """Validation of one certificate (one ``N_p``) on fresh environments.

    Attributes
    ----------
    n_samples : int
        N_p.
    bound, epsilon, confidence : float
        From the certificate.
    n_environments : int
        Environments whose gap was computed.
    gaps : ndarray
        The validation gaps (failed environments excluded).
    cutoff : float
        Empirical ``1 - epsilon`` quantile of ``gaps`` (the paper's "true 99 % cutoff"), by
        :func:`~nmpc_gap.calibration.aggregate.gap_quantile` (numpy's ``method="higher"``).
    fraction_under : float
        Share of gaps ``<= bound``.
    interval : (float, float)
        Clopper-Pearson ``interval_level`` interval of that share.
    interval_level : float
    failures : int
        Environments whose gap could not be computed (``failed``: ``[index, reason]``).
    seed : int
    certificate_hash : str
        ``config_hash`` of the validated certificate.
    reference : dict
        Reference-quality figures of the validation run (as in the certificate).
    timing : dict
    """

    n_samples: int
    bound: float
    epsilon: float
    confidence: float
    n_environments: int
    gaps: np.ndarray
    cutoff: float
    fraction_under: float
    interval: tuple[float, float]
    interval_level: float
    failures: int
    failed: list[Any]
    seed: int
    certificate_hash: str
    reference: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)
    units: str = "m"
    """Units of the gaps and the bound (the certificate's ``units``)."""

    @property
    def bound_covers_cutoff(self) -> bool:
        """The paper's check: the certified bound is at or above the empirical cutoff."""
        return self.bound >= self.cutoff

    @property
    def consistent(self) -> bool:
        """The interval does not lie wholly below ``1 - epsilon`` (no refutation)."""
        return self.interval[1] >= 1.0 - self.epsilon

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (gaps are in the NPZ)."""
        g = self.gaps
        return {
            "kind": "nmpc_gap.ValidationResult",
            "schema_version": 1,
            "n_samples": self.n_samples,
            "units": self.units,
            "bound": self.bound,
            "epsilon": self.epsilon,
            "confidence": self.confidence,
            "n_environments": self.n_environments,
            "cutoff": self.cutoff,
            "fraction_under": self.fraction_under,
            "interval": list(self.interval),
            "interval_level": self.interval_level,
            "bound_covers_cutoff": self.bound_covers_cutoff,
            "consistent": self.consistent,
            "failures": self.failures,
            "failed": self.failed,
            "seed": self.seed,
            "certificate_hash": self.certificate_hash,
            "gap_summary": {
                "mean": float(g.mean()) if g.size else None,
                "median": float(gap_quantile(g, 0.5)) if g.size else None,
                "max": float(g.max()) if g.size else None,
                "n_zero": int(np.sum(g == 0.0)),
            },
            "reference": self.reference,
            "timing": self.timing,
        }

    def summary(self) -> str:
        """A few readable lines."""
        lo, hi = self.interval
        return (
            f"N_p = {self.n_samples}: certified bound {self.bound:.4g} {self.units} vs "
            f"empirical {100 * (1 - self.epsilon):.3g} % cutoff {self.cutoff:.4g} {self.units} "
            f"({'covered' if self.bound_covers_cutoff else 'NOT covered'})\n"
            f"  P[gap <= bound] = {self.fraction_under:.5f}, {100 * self.interval_level:.3g} % "
            f"Clopper-Pearson [{lo:.5f}, {hi:.5f}] vs 1 - epsilon = {1 - self.epsilon:.4g} "
            f"({'consistent' if self.consistent else 'REFUTED'}); "
            f"{self.n_environments} environments, {self.failures} failed"
        )


def _load(cert: CertificateSource, verify_key: KeySource | None = None
          ) -> CalibrationCertificate:
    """A certificate, checked (:mod:`nmpc_gap.mpc.certificate`) before anything is computed."""
    if not isinstance(cert, CalibrationCertificate):
        return CalibrationCertificate.from_json(cert, verify_key=verify_key)
    cert.check_consistent()
    if verify_key is not None:
        cert.verify(verify_key)
    return cert


def certificate_family(cert: CalibrationCertificate, family: Any) -> Any:
    """The family to validate ``cert`` with: ``family``, checked against the certificate (name,
    identity hash and, for a family other than the arena, its configuration); without one, the
    arena the certificate describes (the compatibility default of arena certificates)."""
    if family is None:  # the compatibility default: arena certificates name no family
        if cert.records_family:
            raise CertificateError(f"certificate was made for family {cert.family!r}: pass that "
                                   "family, validate(cert, n, family=...) (CLI: --family "
                                   "module:attribute)")
        family = ArenaFamily.from_certificate(cert)
    check_family(cert, family)
    return family


def spec_from_certificates(
    certificates: Sequence[CalibrationCertificate],
    n_environments: int,
    *,
    seed: int | None = None,
    dense_check: float | DenseCheckSettings = 0.0,
    family: Any = None,
    reference: Any = None,
) -> RunSpec:
    """The validation :class:`RunSpec` of certificates that differ only in ``N_p`` (of
    ``family``, which a family other than the arena's certificates need). The reference is the
    calibration's (rebuilt from the certificate's settings) unless ``reference`` is given."""
    first = certificates[0]
    for c in certificates:
        c.check_usable()
    fam = FamilySpec.of(certificate_family(first, family))
    if fam.states != first.states:
        raise CertificateMismatchError(f"certificate was made at states={first.states!r}, the "
                                       f"family poses its problems at {fam.states!r}")
    base = _without_n_samples(first.config)
    for c in certificates[1:]:
        certificate_family(c, fam.obj)
        diffs = diff_configs(base, _without_n_samples(c.config))
        if diffs or c.states != first.states or \
                c.reference.get("settings") != first.reference.get("settings"):
            raise ValueError("certificates validated together must differ only in N_p; "
                             f"N_p={c.n_samples} vs N_p={first.n_samples} differ in: "
                             + ("; ".join(diffs) or "states / reference settings"))
    if reference is None:
        try:
            reference = fam.reference_from_dict(first.reference["settings"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CertificateError(f"certificate has no usable reference settings ({exc}); it "
                                   "was not produced by nmpc_gap.calibration.calibrate") from None
        recorded = first.reference.get("method")
        if recorded is not None and recorded != reference_method(reference):
            raise CertificateError(
                f"the calibration's reference ({recorded!r:.80}) cannot be rebuilt from the "
                "certificate's settings: pass it, validate(..., reference=...), or a stronger "
                "one (StrongReference(), --reference strong)")
    spec = RunSpec(
        n_environments=check_positive_int("n_environments", n_environments),
        n_samples=tuple(int(c.n_samples) for c in certificates),
        seed=first.seed if seed is None else seed,
        family=fam,
        reference=as_reference(reference, fam),
        dense=DenseCheckSettings.for_certificate(dense_check, first.reference),
        kind="validation",
    )
    for c in certificates:
        mine = spec.controller_configuration(c.n_samples)
        if config_hash(mine) != c.config_hash:
            c.check_matches(mine)  # raises, naming the fields (e.g. package_version)
    return spec


def _without_n_samples(config: dict[str, Any]) -> dict[str, Any]:
    out = dict(config)
    out["mpc"] = {k: v for k, v in dict(out.get("mpc", {})).items() if k != "n_samples"}
    return out


def _result(cert: CalibrationCertificate, k: int, spec: RunSpec,
            records: list[dict[str, Any]], level: float,
            timing: dict[str, Any]) -> ValidationResult:
    """The validation of the ``k``-th certificate of the run."""
    ok, failed = split_records(records)
    gaps = np.array([r["gap"][k] for r in ok], dtype=float)
    if gaps.size:
        under = int(np.sum(gaps <= cert.bound))
        cutoff = float(gap_quantile(gaps, 1.0 - cert.epsilon))
        interval = clopper_pearson(under, gaps.size, level)
        frac = under / gaps.size
    else:
        cutoff, interval, frac = math.nan, (0.0, 1.0), math.nan
    return ValidationResult(
        n_samples=cert.n_samples,
        bound=cert.bound,
        epsilon=cert.epsilon,
        confidence=cert.confidence,
        n_environments=int(gaps.size),
        gaps=gaps,
        cutoff=cutoff,
        fraction_under=frac,
        interval=interval,
        interval_level=level,
        failures=len(failed),
        failed=failed,
        seed=spec.seed,
        certificate_hash=cert.config_hash,
        reference=reference_figures(records, k, spec),
        timing=dict(timing),
        units=cert.units,
    )


def _check_one_run(certs: Sequence[CalibrationCertificate]) -> None:
    """Certificates validated together must come from one calibration run: one per N_p, the
    same seed and number of environments (else results keyed by N_p would drop one; the rest
    of the configuration is compared by :func:`spec_from_certificates`)."""
    first = certs[0]
    seen: dict[int, int] = {}
    for j, c in enumerate(certs):
        if c.n_samples in seen:
            raise ValueError(f"certificates {seen[c.n_samples] + 1} and {j + 1} are both for "
                             f"N_p = {c.n_samples}: certificates validated together must come "
                             "from one run, one per N_p (validate them one at a time)")
        seen[c.n_samples] = j
        run = (c.seed, c.n_environments + c.failures)
        first_run = (first.seed, first.n_environments + first.failures)
        if run != first_run:
            raise ValueError(f"certificate {j + 1} (N_p = {c.n_samples}: seed {run[0]}, "
                             f"R = {run[1]}) is not from the run of certificate 1 (seed "
                             f"{first_run[0]}, R = {first_run[1]}): validate certificates of "
                             "different runs one at a time")


def validate_many(
    certificates: Sequence[CertificateSource],
    n_environments: int = 50_000,
    **options: Unpack[ValidationOptions],
) -> dict[int, ValidationResult]:
    """Validate certificates that differ only in ``N_p`` on shared fresh environments.

    The environments and (at start poses) the references are computed once for all of them;
    the result is ``N_p -> ValidationResult``. Arguments as for :func:`validate`.
    """
    if isinstance(certificates, (CalibrationCertificate, str, os.PathLike)):
        raise TypeError("validate_many takes a sequence of certificates; use validate for one")
    settings = {k: options.pop(k, v) for k, v in VALIDATION_DEFAULTS.items()}
    verify_key = settings["verify_key"]
    key = None if verify_key is None else as_signing_key(verify_key)
    certs = [_load(c, key) for c in certificates]
    if not certs:
        raise ValueError("certificates must not be empty")
    _check_one_run(certs)
    level = check_probability("interval_level", settings["interval_level"], high_open=True)
    _, execution = split_options(dict(options), "validate_many", spec=False)
    spec = spec_from_certificates(certs, n_environments, seed=settings["seed"],
                                  dense_check=settings["dense_check"], family=settings["family"],
                                  reference=settings["reference"])
    records, timing = execute(spec, desc="validate", **execution)
    return {cert.n_samples: _result(cert, k, spec, records, level, timing)
            for k, cert in enumerate(certs)}


def validate(
    certificate: CertificateSource,
    n_environments: int = 50_000,
    **options: Unpack[ValidationOptions],
) -> ValidationResult:
    """Validate a certificate on ``n_environments`` fresh environments (paper Fig. 4).

    Parameters
    ----------
    certificate : CalibrationCertificate or path
        The certificate (several sharing environments: :func:`validate_many`).
    n_environments : int
        Fresh environments (paper: 50 000).
    **options
        :class:`~nmpc_gap.calibration.options.ValidationOptions`:
    seed : int, optional
        Root seed (default: the certificate's); environments are disjoint from calibration's.
    interval_level : float
        Level of the Clopper-Pearson interval of ``P[gap <= bound]`` (default 0.95).
    dense_check : float or DenseCheckSettings
        Share of validation environments whose reference gets the dense check (default none).
    verify_key : key file path, SigningKey or bytes, optional
        The certificate must be signed and its signature verify (:mod:`nmpc_gap.mpc.signing`).
        Every certificate is checked (:mod:`nmpc_gap.mpc.certificate`) before anything is
        computed.
    family : family object, optional
        The problem family of the certificate (:mod:`~nmpc_gap.calibration.family`); needed,
        and checked against the certificate (name, identity, configuration), for a family
        other than the arena.
    workers, checkpoint, resume, progress, batch_size
        The :class:`~nmpc_gap.calibration.options.ExecutionOptions`, as for
        :func:`~nmpc_gap.calibration.calibrate`.
    """
    if not isinstance(certificate, (CalibrationCertificate, str, os.PathLike)):
        raise TypeError(f"validate takes one certificate or path, got "
                        f"{type(certificate).__name__}; use validate_many for several")
    split_options({k: v for k, v in options.items() if k not in VALIDATION_DEFAULTS},
                  "validate", spec=False)
    results = validate_many([certificate], n_environments, **options)
    return next(iter(results.values()))


def save_validation(results: dict[int, ValidationResult] | ValidationResult,
                    out_dir: str | os.PathLike[str], *, plot: bool = True) -> dict[str, Path]:
    """Write ``validation_np{N_p}.json`` per N_p, ``validation_gaps.npz`` and a Fig. 4 plot.

    Each file is written atomically (complete or absent); non-finite numbers take the JSON form
    of :func:`~nmpc_gap.certify.records.to_jsonable`, so the JSON never fails on a NaN cutoff.
    The results (JSON and NPZ) are written before the plot.
    """
    res = {results.n_samples: results} if isinstance(results, ValidationResult) else results
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for n, r in res.items():
        paths[f"validation_np{n}"] = write_text_atomic(
            out / f"validation_np{n}.json",
            json.dumps(to_jsonable(r.to_dict()), indent=2, allow_nan=False) + "\n")
    arrays: dict[str, np.ndarray] = {"n_samples": np.array(sorted(res), dtype=np.int64)}
    for n, r in res.items():
        arrays[f"gaps_np{n}"] = r.gaps
        arrays[f"bound_np{n}"] = np.array(r.bound)
        arrays[f"cutoff_np{n}"] = np.array(r.cutoff)
    paths["gaps"] = savez_atomic(out / "validation_gaps.npz", arrays)
    if plot:
        from nmpc_gap.calibration.plots import plot_validation

        p = out / "validation_gaps.png"
        try:
            plot_validation(list(res.values())).savefig(p, dpi=120)
            paths["plot"] = p
        except (OSError, ValueError, RuntimeError) as exc:  # the results are written already
            warnings.warn(f"validation plot {p} not written ({type(exc).__name__}: {exc}); the "
                          "results are in the JSON and NPZ files", RuntimeWarning, stacklevel=2)
    return paths
