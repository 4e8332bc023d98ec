"""calibrate() / run_calibration(): Theorem 3 certificates, determinism across workers, files,
failures, argument errors."""

from __future__ import annotations

import importlib
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC
from nmpc_gap.calibration import DaskExecutor, calibrate, run_calibration
from nmpc_gap.certify.records import CertificateError
from nmpc_gap.mpc.certificate import CalibrationCertificate, CertificateMismatchError

R = 14
reference_module = importlib.import_module("nmpc_gap.calibration.arena_reference")


@pytest.fixture(scope="module")
def serial_run():
    from nmpc_gap.calibration import DenseCheckSettings
    from nmpc_gap.calibration.nlp import IpoptSettings
    from nmpc_gap.calibration.reference import ReferenceSettings

    ref = ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3, local_rounds=5,
                            local_samples=24, top_k=2, ipopt=IpoptSettings(max_iter=10))
    kwargs = {"reference": ref, "dense_check": DenseCheckSettings(0.25, 20_000),
              "progress": False}
    return kwargs, run_calibration(R, [200, 300], 0.01, seed=3, batch_size=4, **kwargs)


def test_certificate_is_theorem_3(serial_run):
    _, run = serial_run
    for k, n in enumerate((200, 300)):
        cert = run.certificates[n]
        gaps = run.gaps()[k]
        assert np.all(gaps >= 0)
        assert cert.bound == gaps.max()
        assert cert.n_environments == R and cert.n_samples == n
        assert cert.confidence == pytest.approx(1 - 0.99**R)
        assert cert.failures == 0
        cert.check_usable()
        d = cert.to_dict()
        for key in ("schema_version", "bound", "epsilon", "confidence", "n_environments",
                    "n_samples", "config_hash", "failures"):
            assert key in d
        ref = cert.reference
        assert ref["dense_check"]["n_checked"] == 3  # floor(14 * 0.25)
        assert ref["ipopt"]["solves"] > 0
    # every gap is measured against a reference no higher than the percentile cost
    for r in run.records:
        assert all(p >= q for p, q in zip(r["percentile_cost"], r["reference"], strict=True))


def test_certificate_matches_the_controller(serial_run, tmp_path):
    _, run = serial_run
    paths = run.save(tmp_path)
    cert = run.certificates[300]
    assert cert.config == PercentileMPC(config=MPCConfig(n_samples=300)).configuration()
    mpc = PercentileMPC.from_certificate(paths["certificate_np300"])
    assert mpc.config.n_samples == 300 and mpc.certificate.bound == cert.bound
    loaded = CalibrationCertificate.from_json(paths["certificate_np300"])
    assert loaded.content() == cert.content()
    with pytest.raises(CertificateMismatchError, match="mpc.n_samples"):
        PercentileMPC(config=MPCConfig(n_samples=500)).attach(paths["certificate_np300"])


def test_npz_loads_without_pickle(serial_run, tmp_path):
    _, run = serial_run
    paths = run.save(tmp_path, plot=False)
    with np.load(paths["gaps"], allow_pickle=False) as z:
        assert z["gaps"].shape == (2, R)
        assert list(z["n_samples"]) == [200, 300]
        np.testing.assert_array_equal(z["gaps"], run.gaps())
        assert not z["failed"].any()
        assert z["bound"][1] == run.certificates[300].bound


def test_n_samples_share_environments(serial_run):
    kwargs, run = serial_run
    single = calibrate(R, 300, 0.01, seed=3, **kwargs)
    assert isinstance(single, CalibrationCertificate)
    np.testing.assert_array_equal(
        [r["gap"][0] for r in run_calibration(R, 300, 0.01, seed=3, **kwargs).records],
        run.gaps()[1])
    assert single.bound == run.certificates[300].bound


def test_process_pool_and_executor_equal_serial(serial_run):
    kwargs, run = serial_run
    pooled = run_calibration(R, [200, 300], 0.01, seed=3, workers=2, batch_size=3, **kwargs)
    with ProcessPoolExecutor(max_workers=2) as ex:
        given = run_calibration(R, [200, 300], 0.01, seed=3, workers=ex, batch_size=5,
                                **kwargs)
    assert given.timing["executor"] == "ProcessPoolExecutor (caller's)"
    for n in (200, 300):
        assert pooled.certificates[n].content() == run.certificates[n].content()
        assert given.certificates[n].content() == run.certificates[n].content()


def test_dask_local_cluster_equals_serial(serial_run):
    distributed = pytest.importorskip("dask.distributed")
    kwargs, run = serial_run
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        res = run_calibration(R, [200, 300], 0.01, seed=3, workers=client.get_executor(),
                              batch_size=4, **kwargs)
        with DaskExecutor(cluster.scheduler_address) as ex:
            by_address = run_calibration(R, [200, 300], 0.01, seed=3, workers=ex, batch_size=7,
                                         **kwargs)
        assert by_address.timing["executor"].startswith("dask ")
    for n in (200, 300):
        assert res.certificates[n].content() == run.certificates[n].content()
        assert by_address.certificates[n].content() == run.certificates[n].content()


def test_failures_are_recorded_and_refused(fast_kwargs, monkeypatch):
    real = reference_module.reference_optimum
    calls = {"n": 0}

    def flaky(problem, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("injected IPOPT crash")
        return real(problem, **kw)

    monkeypatch.setattr(reference_module, "reference_optimum", flaky)
    cert = calibrate(6, 300, 0.01, seed=1, **fast_kwargs)
    assert cert.failures == 1
    assert cert.failed[0][0] == 2 and "injected IPOPT crash" in cert.failed[0][1]
    assert cert.n_environments == 5
    with pytest.raises(CertificateError, match="failed environment"):
        cert.check_usable()
    with pytest.raises(CertificateError):
        PercentileMPC().attach(cert)


def test_nan_cost_is_a_failure(fast_kwargs, monkeypatch):
    from nmpc_gap.arena.waypoint import WaypointProblem

    real = WaypointProblem.cost

    def nan_cost(self, W):
        out = real(self, W)
        if self.state[0] > 0:
            out = out.copy()
            out[:] = np.nan
        return out

    monkeypatch.setattr(WaypointProblem, "cost", nan_cost)
    run = run_calibration(6, 300, 0.01, seed=1, **fast_kwargs)
    failed = [r for r in run.records if not r["ok"]]
    assert failed and all(r["reason"] for r in failed)
    cert = run.certificate
    assert cert.failures == len(failed)
    assert np.isnan(run.gaps()[0][[r["index"] for r in failed]]).all()


def test_closed_loop_states(fast_kwargs):
    from nmpc_gap.calibration import ClosedLoopSettings

    run = run_calibration(3, 300, 0.01, seed=2, states="closed_loop",
                          closed_loop=ClosedLoopSettings(max_steps=40), **fast_kwargs)
    cert = run.certificate
    assert cert.states == "closed_loop" and cert.failures == 0
    steps = [r["step"][0] for r in run.records]
    assert all(0 <= s < 41 for s in steps)
    assert cert.reference["closed_loop"]["max_steps"] == 40


def test_argument_errors_name_the_parameter(fast_kwargs):
    with pytest.raises(ValueError, match="states"):
        calibrate(3, 300, states="middle", **fast_kwargs)
    with pytest.raises(ValueError, match="epsilon"):
        calibrate(3, 300, epsilon=1.5, **fast_kwargs)
    with pytest.raises(ValueError, match="n_samples"):
        run_calibration(3, [300, 300], **fast_kwargs)
    with pytest.raises(ValueError, match="workers"):
        calibrate(3, 300, workers=0, **fast_kwargs)
    with pytest.raises(TypeError, match="workers"):
        calibrate(3, 300, workers="2", **fast_kwargs)


def test_one_return_type_and_one_parallelism_argument(fast_kwargs):
    # calibrate certifies one N_p; several go through run_calibration
    with pytest.raises(TypeError, match="run_calibration"):
        calibrate(3, [200, 300], **fast_kwargs)
    # workers is the only parallelism argument; the removed ones say what to use instead
    with pytest.raises(TypeError, match="workers="):
        run_calibration(3, 300, executor=None, **fast_kwargs)
    with pytest.raises(TypeError, match="DaskExecutor"):
        calibrate(3, 300, scheduler="tcp://127.0.0.1:1", **fast_kwargs)
    with pytest.raises(TypeError, match="'n_workers'"):
        calibrate(3, 300, n_workers=2, **fast_kwargs)
