"""The sampling MPC, independent of any robot world: the step's solution record and the
calibration certificate a controller carries (:mod:`.certificate`)."""

from __future__ import annotations

from nmpc_gap.mpc.certificate import CalibrationCertificate, CertificateMismatchError
from nmpc_gap.mpc.solution import MPCSolution

__all__ = ["MPCSolution", "CalibrationCertificate", "CertificateMismatchError"]
