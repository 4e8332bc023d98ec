"""One pipeline (issue 23): the arena is one family, the waypoint MPC one SamplingMPC preset,
the reference one protocol."""

from __future__ import annotations

import numpy as np
import pytest
from test_families import QUICK, Integrator, exact_optimum

from nmpc_gap import MPCConfig, PercentileMPC, SamplingMPC, control_sequence_space, sample_scene
from nmpc_gap.arena.scene import SceneDistribution
from nmpc_gap.arena.shape_scenes import ShapeSceneDistribution, distribution_from_dict
from nmpc_gap.calibration import (
    ArenaFamily,
    Reference,
    ReferenceResult,
    calibrate,
    default_reference,
    run_calibration,
    validate,
)
from nmpc_gap.calibration.family import FamilySpec, Posed
from nmpc_gap.calibration.spec import make_spec
from nmpc_gap.calibration.streams import SCENE_STREAM


# ----------------------------------------------------------------- the preset is a SamplingMPC
def test_percentile_mpc_is_a_sampling_mpc_with_named_backends():
    assert issubclass(PercentileMPC, SamplingMPC)
    mpc = PercentileMPC(rng=0)
    assert isinstance(mpc, SamplingMPC) and mpc.backends == ("numba", "numpy")
    assert mpc.n_samples == mpc.config.n_samples and mpc.horizon == mpc.config.horizon
    assert PercentileMPC(kernel="numpy").backend == "numpy"  # the former name still works
    assert PercentileMPC(backend="numpy").backend_in_use == "numpy"
    with pytest.raises(ValueError, match="backend must be one of"):
        SamplingMPC(lambda X, U: X + U, lambda t, Z: Z[:, 0] ** 2,
                    control_sequence_space([-1.0], [1.0], 1), horizon=1, backend="jax")


@pytest.mark.parametrize("seed", range(6))
def test_both_backends_give_the_same_samples_choice_and_control(seed):
    """The compiled step and the numpy step of the preset: identical samples, index and cost
    (the compiled step repeats the numpy path's operations in order, tested bit for bit on one
    machine), controls equal within 1e-12 (one clip and a few products apart)."""
    scene = sample_scene(seed)
    numba, numpy_ = PercentileMPC(backend="auto"), PercentileMPC(backend="numpy")
    a = numba.solve(scene.agent, scene, rng=seed)
    b = numpy_.solve(scene.agent, scene, rng=seed)
    np.testing.assert_allclose(a.result.samples, b.result.samples, rtol=0, atol=1e-12)
    assert a.result.index == b.result.index and a.feasible == b.feasible
    np.testing.assert_allclose(a.control, b.control, rtol=0, atol=1e-12)


def test_one_configuration_schema():
    mpc = PercentileMPC()
    assert mpc.configuration() == {**mpc.certified_settings(),
                                   "package_version": mpc.configuration()["package_version"]}
    generic = SamplingMPC(lambda X, U: X + U, lambda t, Z: Z[:, 0] ** 2,
                          control_sequence_space([-1.0], [1.0], 1), horizon=1)
    assert set(generic.configuration()) == {*generic.certified_settings(), "package_version"}


# ----------------------------------------------------------------- the reference protocol
class ExactIntegratorReference:
    """An independent reference: the integrator family's exact optimum (closed form)."""

    method = "closed form"
    calls = 0

    def optimum(self, problem, rng):
        type(self).calls += 1
        a = problem.params["goal"] - problem.x[0]
        return ReferenceResult(exact_optimum(a), x=None, source="exact",
                               figures={"best_sample": exact_optimum(a)})

    def to_dict(self):
        return {"kind": "exact"}


def test_a_user_reference_plugs_in_and_is_recorded():
    ref = ExactIntegratorReference()
    assert isinstance(ref, Reference)
    cert = calibrate(12, 30, 0.2, family=Integrator(), reference=ref, seed=3,
                     dense_check=QUICK["dense_check"], progress=False)
    assert ExactIntegratorReference.calls == 12
    assert cert.reference["method"] == "closed form"
    assert cert.reference["settings"] == {"kind": "exact"}
    assert cert.reference["source_counts"].keys() <= {"exact", "percentile"}
    # the default reference would never be below the exact optimum
    spec = make_spec(2, 30, family=Integrator(), reference=ref)
    assert spec.key()["reference_method"] == "closed form"


def test_default_reference_is_public_for_any_family_problem():
    problem = Integrator().sample(np.random.default_rng(1))
    res = default_reference(problem, rng=0)
    a = problem.params["goal"] - problem.x[0]
    assert res.value >= exact_optimum(a) - 1e-9
    assert res.value <= exact_optimum(a) + 1e-3
    assert res.x.shape == (problem.space.dim,)
    assert np.isclose(problem.cost(res.x[None])[0], res.value, rtol=0, atol=1e-12)


def test_a_reference_result_must_be_finite():
    with pytest.raises(ValueError, match="finite"):
        ReferenceResult(float("nan"))


# ----------------------------------------------------------------- families take over steps
class PerSampleIntegrator(Integrator):
    """A family posing each N_p its own problem (as the arena does in closed loop)."""

    name = "integrator-per-np"

    def pose(self, streams, n_samples):
        out = []
        for n in n_samples:
            problem = self.sample(streams.generator(SCENE_STREAM, n))
            out.append(Posed(problem, (n,), context={"n": n}))
        return out

    def describe(self, posed, reference_x):
        return {"posed_for": posed.context["n"]}


def test_a_family_may_pose_one_problem_per_np():
    run = run_calibration(5, [20, 40], 0.2, family=PerSampleIntegrator(), seed=1, **QUICK)
    recs = run.records
    assert all(r["ok"] for r in recs)
    assert [r["posed_for"] for r in recs] == [[20, 40]] * 5
    # different problems per N_p: different references
    assert any(r["search_value"][0] != r["search_value"][1] for r in recs)


def test_arena_keywords_with_another_family_are_refused():
    with pytest.raises(ValueError, match="states is the arena's keyword"):
        make_spec(3, 30, family=Integrator(), states="closed_loop")


def test_the_arena_and_a_user_family_run_the_same_code():
    arena = make_spec(2, 30)
    family = make_spec(2, 30, family=Integrator())
    assert isinstance(arena.family, FamilySpec) and isinstance(family.family, FamilySpec)
    assert arena.family.obj == ArenaFamily() and set(arena.key()) == set(family.key())


# ----------------------------------------------------------------- general scenes
def test_general_scenes_calibrate_and_validate_through_the_same_path(fast_kwargs):
    dist = ShapeSceneDistribution(n_rectangles=1, n_circles=1, n_others=0)
    cert = calibrate(3, 50, 0.3, scene_distribution=dist, seed=4, **fast_kwargs)
    assert cert.failures == 0
    assert cert.config["scene_distribution"]["kind"] == "nmpc_gap.ShapeSceneDistribution"
    res = validate(cert, 3, progress=False)
    assert res.n_environments == 3
    PercentileMPC(MPCConfig(n_samples=50), scene_distribution=dist).attach(cert)


def test_scene_distributions_round_trip_their_dicts():
    for d in (SceneDistribution(), SceneDistribution(grid_shape=(4, 6), n_obstacles=3),
              ShapeSceneDistribution(n_goals=2)):
        assert distribution_from_dict(d.to_dict()) == d
        assert type(d).from_dict(d.to_dict()) == d
    with pytest.raises(ValueError, match="kind"):
        SceneDistribution.from_dict(ShapeSceneDistribution().to_dict())
    with pytest.raises(ValueError, match="unknown scene distribution kind"):
        distribution_from_dict({"kind": "other"})


# ----------------------------------------------------------------- the certificate knows no robot
def test_units_and_recalibration_come_from_the_family():
    from nmpc_gap.mpc import certificate as module

    cert = calibrate(4, 20, 0.3, family=Integrator(), seed=0, **QUICK)
    assert cert.units == "cost"
    data = {"n_environments": 4, "failures": 0, "n_samples": 20, "epsilon": 0.3, "seed": 0}
    assert "--family MODULE:ATTRIBUTE" in module._recalibrate_command({**data, "family": "x"})
    assert "--family" not in module._recalibrate_command({**data, "family": "arena"})
    assert module.FAMILY_TERMS["arena"].units == "m"


# ----------------------------------------------------------------- honest checks (issue 24)
def test_constant_velocity_prediction_is_not_certified_at_rest():
    with pytest.raises(ValueError, match="never exercised"):
        ArenaFamily(MPCConfig(others_prediction="constant_velocity"))
    ArenaFamily(MPCConfig(others_prediction="constant_velocity"), states="closed_loop")


class HalfReference:
    """A deliberately weak reference: the default one's value plus half a unit on a third of
    the problems (those whose goal is positive)."""

    method = "weak on purpose"

    def optimum(self, problem, rng):
        res = default_reference(problem, rng)
        weak = 0.5 if problem.params["goal"] > 0 else 0.0
        return ReferenceResult(res.value + weak, x=None, source="weak",
                               figures={"best_sample": res.value + weak})


def test_the_check_corrects_the_gaps_and_refuses_a_weak_reference():
    from nmpc_gap.calibration.spec import DenseCheckSettings
    from nmpc_gap.certify.records import CertificateError

    run = run_calibration(20, 30, 0.2, family=Integrator(), reference=HalfReference(), seed=2,
                          dense_check=DenseCheckSettings(fraction=1.0, n_points=4000),
                          progress=False)
    recs, cert = run.records, run.certificates[30]
    corrected = [r for r in recs if r["source"][0] == "check"]
    assert corrected, "the check beat the weak reference somewhere"
    for r in corrected:  # the check's value, not the weak one, is in the gap
        assert r["reference"][0] < r["search_value"][0] - 0.4
        assert r["gap"][0] < 0.5
    dc = cert.reference["dense_check"]
    assert dc["beaten_count"] == len(corrected)
    assert cert.reference_check_failure() is not None
    with pytest.raises(CertificateError, match="failed its check"):
        cert.check_usable()
    with pytest.raises(CertificateError, match="failed its check"):
        validate(cert, 3, family=Integrator(), progress=False)


def test_time_weighted_closed_loop_states_are_recorded(fast_kwargs):
    from nmpc_gap.calibration import ClosedLoopSettings

    cl = ClosedLoopSettings(max_steps=60, weighting="time")
    run = run_calibration(4, 50, 0.3, states="closed_loop", closed_loop=cl, seed=5,
                          **fast_kwargs)
    for r in run.records:
        assert r["ok"], r["reason"]
        assert r["attempts"][0] >= 1 and 0 <= r["step"][0] < r["episode_length"][0] <= 60
    cert = run.certificates[50]
    assert cert.reference["closed_loop"]["weighting"] == "time"
    episode = run_calibration(2, 50, 0.3, states="closed_loop", seed=5, **fast_kwargs,
                              closed_loop=ClosedLoopSettings(max_steps=60))
    assert episode.certificates[50].reference["closed_loop"]["weighting"] == "episode"
    assert "attempts" not in episode.records[0]
    with pytest.raises(ValueError, match="weighting"):
        ClosedLoopSettings(weighting="steps")


def test_validation_refuses_a_reference_it_cannot_rebuild():
    from nmpc_gap.certify.records import CertificateError

    cert = calibrate(4, 30, 0.3, family=Integrator(), reference=ExactIntegratorReference(),
                     seed=3, dense_check=0.0, progress=False)
    with pytest.raises(CertificateError, match="cannot be rebuilt"):
        validate(cert, 2, family=Integrator(), progress=False)
    res = validate(cert, 2, family=Integrator(), progress=False,
                   reference=ExactIntegratorReference())
    assert res.n_environments == 2
