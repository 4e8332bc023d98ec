"""Certify your own controller: calibration, validation and attach for problem families.

Quick sizes throughout; the statistical test uses fixed seeds and a binomial tolerance.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from nmpc_gap import (
    MPCConfig,
    PercentileMPC,
    SamplingMPC,
    control_sequence_space,
    percentile_minimize,
)
from nmpc_gap.calibration import (
    ArenaFamily,
    FamilyReferenceSettings,
    calibrate,
    load_family,
    run_calibration,
    validate,
)
from nmpc_gap.calibration.spec import DenseCheckSettings
from nmpc_gap.certify.records import CertificateError
from nmpc_gap.families import BicycleCorridor, DoubleIntegratorObstacles
from nmpc_gap.mpc.certificate import (
    EMPTY_IDENTITY,
    CalibrationCertificate,
    CertificateMismatchError,
)

QUICK = {"reference": FamilyReferenceSettings(n_samples=300, top_k=2, max_iter=30),
         "dense_check": DenseCheckSettings(fraction=0.25, n_points=4000), "progress": False}


# --------------------------------------------------------------------------- a contract family
class Integrator:
    """Written only against the contract: a 1-D integrator steered to a drawn goal in H steps.

    ``J(U) = |x_H - goal| + 0.01 sum U^2`` with ``x_H = x0 + 0.1 sum U``, ``U in [-1, 1]^H``:
    convex, so with ``a = goal - x0`` the exact optimum (equal controls) is ``0.2 a^2`` for
    ``|a| <= 0.5 (H / 5)`` ... see :func:`exact_optimum` (H = 5).
    """

    name = "integrator-goal"
    horizon = 5

    def __init__(self, spread: float = 0.8) -> None:
        self.spread = spread

    def identity(self):
        return {"spread": self.spread}

    def controller(self, n_samples, rng=None):
        return SamplingMPC(lambda X, U: X + 0.1 * U, integrator_cost,
                           control_sequence_space([-1.0], [1.0], self.horizon),
                           horizon=self.horizon, n_samples=n_samples, rng=rng)

    def scenario(self, rng):
        return np.array([rng.uniform(-1, 1)]), {"goal": rng.uniform(-1, 1) * self.spread}

    def sample(self, rng):
        x0, params = self.scenario(rng)
        return self.controller(1).problem(x0, params=params)


def integrator_cost(traj, Z, params):
    return np.abs(traj[:, -1, 0] - params["goal"]) + 0.01 * (Z**2).sum(axis=1)


def exact_optimum(a: float) -> float:
    """``min_u |a - 0.5 u| + 0.05 u^2`` over ``u in [-1, 1]`` (H = 5 equal controls)."""
    a = abs(a)
    return 0.2 * a * a if a <= 0.5 else a - 0.5 + 0.05


class Broken:
    """A family whose ``sample`` raises, returns the wrong type or a wrongly shaped cost."""

    name = "broken"

    def __init__(self, mode: str) -> None:
        self.mode = mode

    def configuration(self):
        return {"horizon": 5}

    def sample(self, rng):
        u = rng.random()
        if u < 0.5:
            return Integrator().sample(rng)
        if self.mode == "raise":
            raise RuntimeError(f"scenario generator broke at u={u:.3f}")
        if self.mode == "type":
            return 42
        problem = Integrator().sample(rng)
        return _Wrong(problem)


class _Wrong:
    def __init__(self, problem):
        self.space = problem.space
        self._problem = problem

    def cost(self, Z):
        return self._problem.cost(Z)[:, None]  # (n, 1), not (n,)


# --------------------------------------------------------------------------- shipped families
@pytest.mark.parametrize("family", [BicycleCorridor(), DoubleIntegratorObstacles()],
                         ids=lambda f: f.name)
def test_shipped_family_calibrates_validates_and_attaches(family, tmp_path):
    run = run_calibration(12, 40, 0.2, family=family, workers=1, seed=0, **QUICK)
    cert = run.certificate
    assert cert.failures == 0 and cert.n_environments == 12
    assert cert.family == family.name and cert.family_identity != EMPTY_IDENTITY
    assert cert.config["mpc"] == {"n_samples": 40, "horizon": family.horizon,
                                  "infeasible_cost": family.infeasible_cost}
    assert cert.bound == max(run.gaps()[0]) and (run.gaps() >= 0).all()
    ref = cert.reference
    assert ref["dense_check"]["n_checked"] == 3 and ref["polish"]["runs"] == 24
    assert ref["improvement_mean"] >= 0.0
    paths = run.save(tmp_path, plot=False)
    loaded = CalibrationCertificate.from_json(paths["certificate_np40"])  # checked vs gaps.npz
    assert loaded.digest == cert.digest and loaded.family == family.name
    res = validate(paths["certificate_np40"], 30, family=family, workers=1, progress=False)
    assert res.failures == 0 and res.n_environments == 30 and res.consistent
    mpc = family.controller(40, rng=0)
    mpc.attach(paths["certificate_np40"], family=family)
    x0, params = family.scenario(np.random.default_rng(5))
    sol = mpc.solve(x0, params=params)
    assert sol.gap_bound == cert.bound and sol.epsilon == 0.2


def test_family_environment_follows_the_seeding_rule():
    fam = Integrator()
    run = run_calibration(4, [10, 20], 0.2, family=fam, seed=3, **QUICK)
    rec = run.records[2]
    problem = fam.sample(np.random.default_rng(np.random.SeedSequence(3, spawn_key=(2, 0))))
    for k, n in enumerate((10, 20)):
        g = np.random.default_rng(np.random.SeedSequence(3, spawn_key=(2, 3, n)))
        res = percentile_minimize(problem.cost, problem.space, n, rng=g)
        assert rec["percentile_cost"][k] == res.cost
    # the N_p = 20 gaps of a two-N_p run equal those of an N_p = 20 run
    alone = run_calibration(4, 20, 0.2, family=fam, seed=3, **QUICK)
    np.testing.assert_array_equal(alone.gaps()[0], run.gaps()[1])


def test_reference_never_above_the_percentile_and_polish_helps():
    run = run_calibration(20, 10, 0.2, family=Integrator(), seed=1, **QUICK)
    ref = run.certificate.reference
    assert (run.gaps() >= 0).all()
    assert ref["improved_fraction"] > 0.5  # the polish beat the best of 300 samples
    errors = []
    for r in run.records:  # the reference is at or near the exact optimum, never below it
        x0, params = Integrator().scenario(np.random.default_rng(
            np.random.SeedSequence(1, spawn_key=(r["index"], 0))))
        errors.append(r["search_value"][0] - exact_optimum(params["goal"] - x0[0]))
    assert min(errors) >= -1e-9 and np.median(errors) < 1e-6 and max(errors) < 1e-2


def test_family_reference_method_is_used_when_defined():
    class Exact(Integrator):
        name = "integrator-exact"

        def reference(self, problem, rng):
            return exact_optimum(problem.params["goal"] - problem.x[0])

    run = run_calibration(6, 20, 0.2, family=Exact(), **QUICK)
    ref = run.certificate.reference
    assert ref["method"].startswith("family.reference")
    assert set(ref["source_counts"]) <= {"family", "percentile"}
    assert (run.gaps() >= 0).all()


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("mode, reason", [("raise", "RuntimeError: scenario generator broke"),
                                          ("type", "TypeError: family.sample must return"),
                                          ("shape", "ValueError: problem.cost returned shape")])
def test_broken_family_environments_fail_and_the_certificate_is_refused(mode, reason, tmp_path):
    run = run_calibration(10, 20, 0.2, family=Broken(mode), **QUICK)
    cert = run.certificate
    assert 0 < cert.failures < 10 and cert.n_environments == 10 - cert.failures
    assert all(reason in why for _, why in cert.failed)
    with pytest.raises(CertificateError, match="failed environment"):
        cert.check_usable()
    with pytest.raises(CertificateError, match="failed environment"):
        Integrator().controller(20).attach(cert, family=Broken(mode))


def test_family_arguments_are_checked():
    with pytest.raises(ValueError, match="reserved"):
        calibrate(3, 10, family=type("A", (), {"name": "arena", "sample": lambda s, r: 0})())
    with pytest.raises(TypeError, match="sample"):
        calibrate(3, 10, family=type("N", (), {"name": "no-sample"})())
    with pytest.raises(ValueError, match="states is the arena's keyword"):
        calibrate(3, 10, family=Integrator(), states="closed_loop")
    with pytest.raises(TypeError, match="FamilyReferenceSettings"):
        from nmpc_gap.calibration import ReferenceSettings

        calibrate(3, 10, family=Integrator(), reference=ReferenceSettings())


# --------------------------------------------------------------------------- attach refusals
@pytest.fixture(scope="module")
def di_cert(tmp_path_factory):
    out = tmp_path_factory.mktemp("di")
    run = run_calibration(6, 30, 0.2, family=DoubleIntegratorObstacles(), **QUICK)
    return run.save(out, plot=False)["certificate_np30"]


def test_attach_refuses_another_family_identity_np_horizon(di_cert):
    fam = DoubleIntegratorObstacles()
    fam.controller(30).attach(di_cert, family=fam)  # the right one
    cases = [
        (fam.controller(30), BicycleCorridor(), "another family: certificate "
                                                "'double-integrator-obstacles'"),
        (fam.controller(30), DoubleIntegratorObstacles(n_obstacles=4), "identity"),
        (fam.controller(60), fam, r"N_p \(n_samples\): certificate 30, controller 60"),
        (DoubleIntegratorObstacles(horizon=12).controller(30), fam,
         "another horizon: certificate 10, controller 12"),
        (fam.controller(30), None, "attach it with that family"),
        (PercentileMPC(), None, "attach it with that family"),
    ]
    for mpc, family, message in cases:
        with pytest.raises(CertificateMismatchError, match=message):
            mpc.attach(di_cert, family=family)
        assert mpc.certificate is None


def test_a_family_certificate_edit_is_detected(di_cert, tmp_path):
    d = json.loads(open(di_cert).read())
    for key, value in (("family", "arena"), ("family_identity", EMPTY_IDENTITY)):
        bad = dict(d, **{key: value})
        with pytest.raises(CertificateError):
            CalibrationCertificate.from_dict(bad)
    stripped = {k: v for k, v in d.items() if k not in ("family", "family_identity")}
    with pytest.raises(CertificateError):  # becomes an arena certificate: config disagrees
        CalibrationCertificate.from_dict(stripped)


def test_validate_needs_the_family_and_refuses_another(di_cert):
    with pytest.raises(CertificateError, match="pass that family"):
        validate(di_cert, 5, progress=False)
    with pytest.raises(CertificateMismatchError, match="family"):
        validate(di_cert, 5, family=BicycleCorridor(), progress=False)


# --------------------------------------------------------------------------- the arena
def test_arena_is_a_family_and_its_certificates_are_unchanged(fast_kwargs):
    base = calibrate(3, 40, 0.2, seed=2, **fast_kwargs)
    via = calibrate(3, 40, 0.2, seed=2, family=ArenaFamily(), **fast_kwargs)
    assert base.content() == via.content()
    d = base.to_dict()
    assert "family" not in d and "family_identity" not in d  # the JSON as before families
    assert base.family == "arena" and base.family_identity == EMPTY_IDENTITY
    PercentileMPC(config=MPCConfig(n_samples=40)).attach(base, family=ArenaFamily())
    with pytest.raises(CertificateMismatchError, match="another family"):
        PercentileMPC().attach(base, family=BicycleCorridor())


def test_arena_family_problem_is_the_arena_problem():
    fam = ArenaFamily()
    problem = fam.sample(np.random.default_rng(0))
    Z = problem.space.sample(50, np.random.default_rng(1))
    assert problem.cost(Z).shape == (50,)
    assert fam.configuration() == PercentileMPC().configuration()


def test_load_family():
    assert isinstance(load_family("nmpc_gap.families:BicycleCorridor"), BicycleCorridor)
    assert load_family("nmpc_gap.calibration:ArenaFamily").name == "arena"
    for bad in ("nmpc_gap.families", "no_such_module_xyz:F", "nmpc_gap.families:Nope"):
        with pytest.raises(ValueError, match="family"):
            load_family(bad)


# --------------------------------------------------------------------------- the contract
def test_contract_family_on_two_workers_holds_on_fresh_instances():
    """Calibrated on 2 workers with the default reference; checked on fresh instances against
    the exact optimum (an independent reference): coverage >= 1 - epsilon within binomial
    noise, and attach refuses the certificate for another family."""
    fam, eps, n_p = Integrator(), 0.1, 30
    cert = calibrate(60, n_p, eps, family=fam, workers=2, seed=0, **{
        **QUICK, "reference": FamilyReferenceSettings()})  # QUICK's is beaten by its check
    assert cert.failures == 0 and cert.confidence > 0.99
    rng = np.random.default_rng(12345)
    n_fresh, gaps = 3000, []
    mpc = fam.controller(n_p, rng=rng)
    for _ in range(n_fresh):
        x0, params = fam.scenario(rng)
        sol = mpc.solve(x0, params=params)
        gaps.append(sol.cost - exact_optimum(params["goal"] - x0[0]))
    gaps = np.array(gaps)
    assert gaps.min() >= -1e-12
    coverage = np.mean(gaps <= cert.bound)
    assert coverage >= 1 - eps - 3 * np.sqrt(eps * (1 - eps) / n_fresh)
    mpc.attach(cert, family=fam)
    with pytest.raises(CertificateMismatchError, match="family"):
        fam.controller(n_p).attach(cert, family=DoubleIntegratorObstacles())


def test_cli_family(tmp_path, capsys):
    from nmpc_gap.commands.main import main

    out = tmp_path / "cal"
    common = ["--environments", "4", "--samples", "20", "--epsilon", "0.3", "--out", str(out),
              "--workers", "1", "--reference", "sampled", "--reference-samples", "200",
              "--top-k", "1",
              "--dense-check", "0", "--no-progress"]
    assert main(["calibrate", *common, "--family", "nmpc_gap.families:DoubleIntegratorObstacles"]
                ) == 0
    cert = out / "certificate_np20.json"
    assert json.loads(cert.read_text())["family"] == "double-integrator-obstacles"
    capsys.readouterr()
    v = ["validate", str(cert), "--environments", "4", "--workers", "1", "--no-progress"]
    assert main(v) == 2 and "pass that family" in capsys.readouterr().err
    assert main([*v, "--family", "nmpc_gap.families:DoubleIntegratorObstacles"]) in (0, 1)
    assert "N_p = 20" in capsys.readouterr().out
    assert main(["calibrate", *common, "--family", "nope_xyz:F"]) == 2
    assert "--family" in capsys.readouterr().err


def test_a_family_that_always_raises_fails_every_environment():
    class Always:
        name = "always-raises"

        def sample(self, rng):
            raise ValueError("no scenario today")

    cert = calibrate(5, 10, 0.2, family=Always(), **QUICK)
    assert cert.failures == 5 and cert.n_environments == 0
    assert cert.failed[0] == [0, cert.failed[0][1]] and "no scenario today" in cert.failed[0][1]
    with pytest.raises(CertificateError, match="5 failed"):
        cert.check_usable()


def test_local_family_class_runs_on_two_workers_and_resumes(tmp_path):
    class Local(Integrator):  # not importable by reference: pickled by value
        name = "integrator-local"

    kw = dict(QUICK, family=Local(), seed=4, batch_size=3)
    ckpt = tmp_path / "ckpt.jsonl"
    one = run_calibration(9, 15, 0.2, workers=1, **kw)
    two = run_calibration(9, 15, 0.2, workers=2, checkpoint=ckpt, **kw)
    assert one.certificate.content() == two.certificate.content()
    again = run_calibration(9, 15, 0.2, workers=2, checkpoint=ckpt, **kw)  # all resumed
    assert again.timing["environments_resumed"] == 9
    assert again.certificate.content() == one.certificate.content()
    other = dict(kw, family=Integrator(spread=0.5))
    with pytest.raises(ValueError, match="another configuration"):
        run_calibration(9, 15, 0.2, checkpoint=ckpt, **other)
