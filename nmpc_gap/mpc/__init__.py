"""The sampling MPC, independent of any robot world: the generic controller
(:mod:`.sampling`, :class:`SamplingMPC`), the step's problem (:mod:`.problem`), the one
vectorised rollout (:mod:`.rollouts`), control-sequence sampling (:mod:`.control_sequence`),
the user's callables bound once (:mod:`.callables`), the step's solution record, the
calibration certificate a controller carries (:mod:`.certificate`) and its optional signature
(:mod:`.signing`)."""

from __future__ import annotations

from nmpc_gap.mpc.certificate import CalibrationCertificate, CertificateMismatchError
from nmpc_gap.mpc.control_sequence import control_sequence_space, control_sequences
from nmpc_gap.mpc.problem import StepProblem
from nmpc_gap.mpc.rollouts import rollout
from nmpc_gap.mpc.sampling import SamplingMPC
from nmpc_gap.mpc.signing import SigningKey, load_signing_key
from nmpc_gap.mpc.solution import MPCSolution

__all__ = ["MPCSolution", "CalibrationCertificate", "CertificateMismatchError", "SigningKey",
           "load_signing_key", "SamplingMPC", "StepProblem", "rollout", "control_sequence_space",
           "control_sequences"]
