"""The calibration certificate an MPC carries at run time (Theorem 3 over sampled environments).

Produced offline by :func:`nmpc_gap.calibration.calibrate`, loaded here with numpy alone so that
:class:`nmpc_gap.PercentileMPC` can attach it in any stack. The certificate records the
configuration it was made for (``config``) and its SHA-256 (``config_hash``): controller settings
(N_p, horizon, radii, dt, margins, gains, prediction mode), scene-distribution parameters and the
package version. An MPC whose configuration differs refuses the certificate and names the fields.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, ClassVar

from nmpc_gap.certify.records import CertificateError, SerializableCertificate

__all__ = [
    "CalibrationCertificate",
    "CertificateMismatchError",
    "config_hash",
    "diff_configs",
]


class CertificateMismatchError(CertificateError):
    """A certificate was made for another controller / scene distribution / package version."""


def _canonical(config: dict[str, Any]) -> str:
    return json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)


def config_hash(config: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a configuration dict (key order does not matter)."""
    return hashlib.sha256(_canonical(config).encode()).hexdigest()


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def diff_configs(expected: dict[str, Any], actual: dict[str, Any]) -> list[str]:
    """Human-readable differences ``"mpc.n_samples: certificate 300, controller 500"``."""
    a, b = _flatten(expected), _flatten(actual)
    lines = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key, "<missing>"), b.get(key, "<missing>")
        if _canonical({"v": va}) != _canonical({"v": vb}):
            lines.append(f"{key}: certificate {va!r}, controller {vb!r}")
    return lines


@dataclass(frozen=True, eq=False)
class CalibrationCertificate(SerializableCertificate):
    """Theorem 3 for the percentile MPC: per-step gap <= ``bound`` w.p. ``1 - epsilon``.

    Attributes
    ----------
    bound : float
        ``Gamma*_R``: the ``rank``-th largest of the R per-environment gaps (metres of path).
    epsilon, confidence : float
        ``P[gap <= bound] >= 1 - epsilon`` holds with confidence ``confidence``
        (``1 - (1-epsilon)**R`` for rank 1).
    n_environments : int
        R, the number of sampled environments whose gaps were all computed.
    n_samples : int
        N_p of the controller the bound is for.
    rank : int
        Order statistic used for the bound (1 = the paper's maximum).
    config_hash : str
        SHA-256 of ``config``; the MPC compares it with its own.
    config : dict
        Controller settings, scene-distribution parameters and package version.
    states : str
        Where the problems were posed: ``"start"`` (the paper: start poses) or
        ``"closed_loop"`` (states met by the controller in closed loop).
    seed : int
        Root seed; environment ``i`` uses ``SeedSequence(seed).spawn(R)[i]``.
    package_version : str
    failures : int
        Environments whose gap could not be computed (a certificate with failures > 0 cannot be
        attached; it is kept only to report them).
    failed : list
        ``[index, reason]`` of each failure.
    gap_summary : dict
        Quantiles of the gaps (for reports; per-environment gaps live in ``gaps.npz``).
    reference : dict
        Reference-optimum quality figures (refinement improvements, IPOPT failures, dense check).
    timing : dict
        Wall-clock figures; not part of the certified content (see :meth:`content`).
    """

    bound: float
    epsilon: float
    confidence: float
    n_environments: int
    n_samples: int
    config_hash: str
    config: dict[str, Any]
    rank: int = 1
    states: str = "start"
    seed: int = 0
    package_version: str = ""
    failures: int = 0
    failed: list[Any] = field(default_factory=list)
    gap_summary: dict[str, Any] = field(default_factory=dict)
    reference: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)

    KIND: ClassVar[str] = "nmpc_gap.CalibrationCertificate"
    SCHEMA_VERSION: ClassVar[int] = 1

    @classmethod
    def validate_dict(cls, data: Any) -> None:
        super().validate_dict(data)
        if config_hash(data["config"]) != data["config_hash"]:
            raise CertificateError(
                "CalibrationCertificate: config_hash does not match config (edited or corrupted)"
            )
        if not 0 < data["epsilon"] <= 1:
            raise CertificateError(
                f"CalibrationCertificate: epsilon must be in (0, 1], got {data['epsilon']!r}"
            )

    def content(self) -> dict[str, Any]:
        """The certified content: the dict form without ``timing`` (equal across executors)."""
        d = self.to_dict()
        d.pop("timing")
        return d

    def check_usable(self) -> None:
        """Raise unless every environment's gap was computed."""
        if self.failures:
            raise CertificateError(
                f"certificate has {self.failures} failed environment(s) (first: "
                f"{self.failed[:3]}); a bound with missing gaps is not a certificate"
            )

    def check_matches(self, config: dict[str, Any]) -> None:
        """Raise :class:`CertificateMismatchError` naming the differing fields."""
        if config_hash(config) != self.config_hash:
            diffs = diff_configs(self.config, config)
            raise CertificateMismatchError(
                "certificate was made for another configuration; differing fields: "
                + ("; ".join(diffs) if diffs else "(hash differs)")
            )

    def summary(self) -> str:
        """A few readable lines."""
        return (
            f"per-step optimality gap <= {self.bound:.4g} m with probability >= "
            f"{1 - self.epsilon:.4g} at confidence {self.confidence:.4g}\n"
            f"  R = {self.n_environments} environments ({self.states} states), N_p = "
            f"{self.n_samples}, rank {self.rank}, failures {self.failures}\n"
            f"  config {self.config_hash[:12]}, nmpc-gap {self.package_version}, seed {self.seed}"
        )
