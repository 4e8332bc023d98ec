"""Issue 24's acceptance: a validation that can refute, and a certificate that knows its code."""

from __future__ import annotations

import numpy as np
import pytest
from test_families import QUICK, Integrator

from nmpc_gap.calibration import (
    FamilyReferenceSettings,
    StrongCheckSettings,
    StrongReference,
    calibrate,
    validate,
)
from nmpc_gap.calibration.spec import DenseCheckSettings
from nmpc_gap.families import Doorway
from nmpc_gap.mpc.certificate import CertificateMismatchError


@pytest.mark.slow
def test_a_strong_validation_refutes_a_weak_reference_on_the_doorway():
    """A deliberately weak reference (the best of 40 uniform samples, no polish) on the narrow
    doorway understates the gaps; validated with its own reference the certificate looks
    consistent, validated against the independent strong search it is refuted."""
    weak = FamilyReferenceSettings(n_samples=40, top_k=0, local_rounds=0)
    cert = calibrate(30, 100, 0.1, family=Doorway(), reference=weak, seed=7,
                     dense_check=0.0, progress=False)
    own = validate(cert, 20, family=Doorway(), progress=False)
    strong = validate(cert, 20, family=Doorway(), progress=False, reference=StrongReference(
        StrongCheckSettings(n_samples=3000, n_starts=4, n_clusters=4, n_random=2)))
    assert own.consistent  # its own reference cannot see what it misses
    assert not strong.consistent and strong.fraction_under < own.fraction_under
    assert strong.reference["method"] == StrongReference.method


class OtherDynamics(Integrator):
    """The same name and identity(), another model: x' = x + 0.2 u."""

    def controller(self, n_samples, rng=None):
        from test_families import integrator_cost

        from nmpc_gap import SamplingMPC, control_sequence_space

        return SamplingMPC(lambda X, U: X + 0.2 * U, integrator_cost,
                           control_sequence_space([-1.0], [1.0], self.horizon),
                           horizon=self.horizon, n_samples=n_samples, rng=rng)


def test_the_certificate_records_the_code_and_attach_compares_the_controller():
    fam = Integrator()
    cert = calibrate(6, 30, 0.3, family=fam, seed=1, reference=QUICK["reference"],
                     dense_check=0.0, progress=False)
    fp = cert.config["family"]["fingerprint"]
    assert {"dynamics", "cost", "constraints", "space", "horizon"} <= set(fp)
    fam.controller(30).attach(cert, family=fam)  # the certified controller
    other = OtherDynamics()
    assert other.name == fam.name and other.identity() == fam.identity()
    with pytest.raises(CertificateMismatchError, match="fingerprint"):
        other.controller(30).attach(cert, family=other)  # the family's code changed
    with pytest.raises(CertificateMismatchError, match="dynamics"):
        other.controller(30).attach(cert, family=fam)  # a controller with another model
    with pytest.raises(CertificateMismatchError, match="fingerprint"):
        validate(cert, 2, family=other, progress=False)


def test_the_default_family_reference_is_the_checked_constrained_multistart():
    run = calibrate(4, 30, 0.3, family=Integrator(), seed=2, progress=False,
                    dense_check=DenseCheckSettings(fraction=0.5, n_points=1000))
    assert run.reference["settings"]["kind"] == "structured"
    assert run.reference["dense_check"]["n_checked"] == 2
    assert run.reference["dense_check"]["threshold"] == StrongCheckSettings().abs_tol
    assert "search" in run.reference
    assert np.isfinite(run.bound)
