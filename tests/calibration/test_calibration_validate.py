"""validate(): fresh environments, empirical cutoff, Clopper-Pearson interval (paper Fig. 4)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from nmpc_gap.calibration import (
    clopper_pearson,
    run_calibration,
    save_validation,
    validate,
    validate_many,
)
from nmpc_gap.calibration.spec import DenseCheckSettings, make_spec
from nmpc_gap.mpc.certificate import CertificateMismatchError, config_hash


@pytest.fixture(scope="module")
def calibrated():
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.reference import ReferenceSettings

    ref = ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3, local_rounds=5,
                            local_samples=24, top_k=2, ipopt=IpoptSettings(max_iter=10))
    # epsilon = 0.1 with R = 60: confidence 1 - 0.9**60 = 0.998
    return run_calibration(60, [200, 300], 0.1, seed=8, reference=ref,
                           dense_check=DenseCheckSettings(0.0), progress=False, workers=2)


def test_clopper_pearson_matches_scipy():
    for k, n in ((0, 10), (10, 10), (37, 50), (299, 300)):
        lo, hi = clopper_pearson(k, n, 0.95)
        ci = stats.binomtest(k, n).proportion_ci(0.95, method="exact")
        assert lo == pytest.approx(ci.low, abs=1e-12)
        assert hi == pytest.approx(ci.high, abs=1e-12)
    with pytest.raises(ValueError, match="successes must be <= trials"):
        clopper_pearson(5, 4)


def test_dense_settings_for_certificate_keep_its_n_points():
    recorded = {"dense_check": {"n_points": 4000}}
    assert DenseCheckSettings.for_certificate(0.5, recorded) == DenseCheckSettings(0.5, 4000)
    assert DenseCheckSettings.for_certificate(0.5, {}) == DenseCheckSettings(0.5, 200_000)
    given = DenseCheckSettings(0.2, 10)
    assert DenseCheckSettings.for_certificate(given, recorded) is given


def test_validation_environments_are_fresh():
    common = {"seed": 8, "states": "start", "config": None, "scene_distribution": None,
              "reference": None, "dense_check": 0.0, "closed_loop": None}
    cal = make_spec(5, 300, **common)
    val = make_spec(5, 300, kind="validation", **common)
    for i in range(5):
        a = cal.family.obj.scene_distribution.sample(cal.generator(i, 0))
        b = val.family.obj.scene_distribution.sample(val.generator(i, 0))
        assert a != b
    # calibration environment i is SeedSequence(seed).spawn(R)[i]
    ss = np.random.SeedSequence(8).spawn(5)[3]
    assert cal.seed_sequence(3).generate_state(4).tolist() == ss.generate_state(4).tolist()


def test_monte_carlo_validation(calibrated, tmp_path, coverage_check):
    certs = [calibrated.certificates[n] for n in (200, 300)]
    res = validate_many(certs, 150, workers=2, progress=False)
    assert set(res) == {200, 300}
    for n, r in res.items():
        cert = calibrated.certificates[n]
        assert r.n_environments == 150 and r.failures == 0
        assert np.all(r.gaps >= 0)
        k = int(np.sum(r.gaps <= cert.bound))
        assert r.fraction_under == k / 150
        assert r.interval == clopper_pearson(k, 150, 0.95)
        assert r.interval[0] <= r.fraction_under <= r.interval[1]
        assert r.cutoff == np.quantile(r.gaps, 0.9, method="higher")
        # Theorem 3: P[gap <= bound] >= 0.9 with confidence 0.998, so the validation count must
        # not be significantly below 0.9 (one-sided exact binomial test at 1e-3)
        assert r.confidence == pytest.approx(1 - 0.9**60)
        assert coverage_check(k, 150, 0.9)
        assert r.consistent == (r.interval[1] >= 0.9)
    paths = save_validation(res, tmp_path)
    with np.load(paths["gaps"], allow_pickle=False) as z:
        np.testing.assert_array_equal(z["gaps_np300"], res[300].gaps)
    assert paths["plot"].stat().st_size > 0
    # the single-certificate form returns one result and shares nothing with the other N_p
    one = validate(certs[1], 150, workers=2, progress=False)
    np.testing.assert_array_equal(one.gaps, res[300].gaps)


def test_validate_takes_one_certificate_and_validate_many_several(calibrated):
    certs = [calibrated.certificates[n] for n in (200, 300)]
    with pytest.raises(TypeError, match="validate_many"):
        validate(certs, 5, progress=False)
    with pytest.raises(TypeError, match="use validate for one"):
        validate_many(certs[0], 5, progress=False)
    with pytest.raises(TypeError, match="states"):  # validation takes its spec from the cert
        validate(certs[0], 5, progress=False, states="closed_loop")


def test_validation_refuses_other_controllers(calibrated):
    cert = calibrated.certificates[300]
    cfg = dict(cert.config)
    cfg["package_version"] = "0.0.0-other"
    other = dataclasses.replace(cert, config=cfg, config_hash=config_hash(cfg))
    with pytest.raises(CertificateMismatchError, match="package_version"):
        validate(other, 5, progress=False)
    failed = dataclasses.replace(cert, failures=1, failed=[[0, "boom"]])
    with pytest.raises(ValueError, match="failed environment"):
        validate(failed, 5, progress=False)
    with pytest.raises(ValueError, match="differ only in N_p"):
        validate_many([cert, dataclasses.replace(calibrated.certificates[200],
                                                 states="closed_loop")], 5, progress=False)
