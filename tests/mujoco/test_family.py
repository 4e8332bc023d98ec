"""The shipped MuJoCo family: the family contract, its reference, calibration and closed loop."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from nmpc_gap.calibration import calibrate  # noqa: E402
from nmpc_gap.mpc.certificate import CertificateMismatchError  # noqa: E402
from nmpc_gap.mujoco import ArmObstacleFamily, constrained_reference  # noqa: E402
from nmpc_gap.mujoco.arm import OBSTACLE_RADIUS, clear_of_obstacle  # noqa: E402
from nmpc_gap.mujoco.closed_loop import run_closed_loop  # noqa: E402


def test_family_contract_and_scenarios():
    fam = ArmObstacleFamily()
    assert pickle.loads(pickle.dumps(fam)) == fam
    assert fam.identity() == ArmObstacleFamily(nthread=2).identity()  # threads change nothing
    assert fam.identity() != ArmObstacleFamily(margin=0.03).identity()
    prob = fam.sample(np.random.default_rng(0))
    Z = prob.space.sample(50, np.random.default_rng(1))
    J = prob.cost(Z)
    assert J.shape == (50,) and np.all(np.isfinite(J))
    assert prob.horizon == 8 and prob.space.dim == 16
    for i in range(20):  # every drawn start is clear of the obstacle by 2 margins
        x0, params = fam.scenario(np.random.default_rng(i))
        clear = clear_of_obstacle(np.repeat(x0[None, None], 2, axis=1), None,
                                  {**params, "margin": 2 * fam.margin})
        assert clear.min() >= 0.0
        assert np.linalg.norm(params["target"] - params["obstacle"]) >= OBSTACLE_RADIUS + 0.05
    with pytest.raises(ValueError, match="horizon"):
        ArmObstacleFamily(horizon=0)


def test_reference_is_attained_and_beats_its_samples():
    fam = ArmObstacleFamily()
    prob = fam.sample(np.random.default_rng(3))
    ref = constrained_reference(prob, np.random.default_rng(4), n_samples=200, starts=1,
                                max_iter=15)
    # the value is a feasible decision's augmented cost, and SLSQP improved on the samples
    assert prob.cost(ref.x[None])[0] == pytest.approx(ref.value, abs=1e-12)
    assert prob.feasible(ref.x[None])[0]
    assert ref.value < ref.figures["best_sample"] - 1e-3
    from nmpc_gap.calibration.references import Reference
    from nmpc_gap.mujoco.reference import ConstrainedReference

    obj = ConstrainedReference(n_samples=200, starts=1, max_iter=15)
    assert isinstance(obj, Reference)
    assert obj.optimum(prob, np.random.default_rng(4)).value == ref.value  # same search


def test_calibrate_and_attach_through_the_family_path():
    fam = ArmObstacleFamily(reference_samples=100, reference_starts=0)  # a cheap reference
    cert = calibrate(3, 20, 0.5, family=fam, progress=False, workers=1)
    assert cert.family == fam.name and cert.config["units"] == "m"
    assert cert.bound >= 0.0
    mpc = fam.controller(20)
    mpc.attach(cert, family=fam)
    with pytest.raises(CertificateMismatchError, match="N_p"):
        fam.controller(30).attach(cert, family=fam)
    other = ArmObstacleFamily(margin=0.03)
    with pytest.raises(CertificateMismatchError, match="identity"):
        other.controller(20).attach(cert, family=other)


def test_closed_loop_detects_contact_and_runs_the_mpc():
    fam = ArmObstacleFamily(nthread=2)
    model = fam.rollout().model
    x0 = fam.rollout().initial_state()
    # an obstacle right in the sweep of link 1: full shoulder torque must hit it
    params = {"obstacle": np.array([0.15, 0.12]), "target": np.array([0.0, 0.45])}
    hit = run_closed_loop(lambda x, p: np.array([1.0, 0.0]), model, x0, params,
                          steps_per_control=5, max_controls=30)
    assert hit.max_contacts > 0 and not hit.success
    x0, params = fam.scenario(np.random.default_rng(0))
    mpc = fam.controller(64, rng=0)
    res = run_closed_loop(lambda x, p: mpc.solve(x, params=p).control, model, x0, params,
                          steps_per_control=5, max_controls=4)
    assert res.max_contacts == 0 and len(res.distances) == 4 and len(res.solve_seconds) == 4
