"""The generic sampling MPC (issue 12): the contract, the parameterisations, per-step params,
the fallback, bad input, Theorem 1 on its steps and certificate attachment."""

from __future__ import annotations

import doctest
import importlib
import json
import warnings

import numpy as np
import pytest
from scipy import stats

from nmpc_gap import (
    Box,
    CalibrationCertificate,
    CertificateMismatchError,
    SamplingMPC,
    confidence,
    control_sequence_space,
    control_sequences,
    percentile_minimize,
    rollout,
)
from nmpc_gap.mpc.certificate import config_hash

DT, H = 0.1, 5
U = Box([-1.0], [1.0])


def integrator(X, U):
    """1-D integrator ``x' = x + dt u``."""
    return X + DT * U


def to_goal(traj, Z):
    return (traj[:, -1, 0] - 0.25) ** 2


def below(traj, Z):
    """``(n, H)``: every predicted state stays <= 0.3."""
    return 0.3 - traj[:, 1:, 0]


def make(**kw):
    args = dict(horizon=H, constraints=[below], n_samples=200, rng=0)
    args.update(kw)
    return SamplingMPC(integrator, to_goal, control_sequence_space([-1.0], [1.0], H), **args)


# ---------------------------------------------------------------- the contract
def test_contract_on_a_1d_integrator():
    mpc = make()
    sol = mpc.solve([0.0])
    z = sol.decision
    assert z is sol.waypoint and z.shape == (H,)
    assert sol.feasible and not sol.fallback
    assert sol.control.shape == (1,) and U.contains(sol.control)[0]
    assert sol.control[0] == z[0]
    # the augmented cost of the decision, computed by hand from the model
    path = DT * np.cumsum(z)
    assert np.all(path <= 0.3)
    assert sol.cost == pytest.approx((path[-1] - 0.25) ** 2, rel=1e-12)
    assert sol.cost == mpc.problem([0.0]).cost(z[None, :])[0]
    assert sol.result.n_samples == 200 and sol.gap_bound is None
    assert mpc.last_solution is sol


def test_augmented_cost_is_the_cost_where_feasible_else_infeasible_cost():
    prob = make(infeasible_cost=7.5).problem([0.0])
    Z = prob.space.sample(500, np.random.default_rng(1))
    traj = DT * np.cumsum(Z, axis=1)
    ok = np.all(traj <= 0.3, axis=1)
    assert 0 < ok.sum() < 500
    expect = np.where(ok, (traj[:, -1] - 0.25) ** 2, 7.5)
    np.testing.assert_allclose(prob.cost(Z), expect, rtol=1e-12)
    np.testing.assert_array_equal(prob.feasible(Z), ok)


def test_solve_is_percentile_minimize_of_the_problem():
    mpc = make()
    prob = mpc.problem([0.05])
    res = percentile_minimize(prob.cost, prob.space, 200, rng=3)
    sol = mpc.solve([0.05], rng=3)
    np.testing.assert_array_equal(sol.decision, res.x)
    assert sol.cost == res.cost


@pytest.mark.parametrize("module", ["sampling", "rollouts", "control_sequence"])
def test_docstring_examples_run(module):
    result = doctest.testmod(importlib.import_module(f"nmpc_gap.mpc.{module}"))
    assert result.attempted > 0 and result.failed == 0


def test_top_level_names():
    import nmpc_gap

    for name in ("SamplingMPC", "Box", "StepProblem", "rollout", "control_sequence_space"):
        assert name in nmpc_gap.__all__


# ---------------------------------------------------------------- parameterisations
def test_default_policy_slices_the_control_sequence():
    seen = []

    def record(X, U):
        seen.append(U.copy())
        return X + U.sum(axis=1, keepdims=True)

    Z = np.arange(24, dtype=float).reshape(2, 12)  # nu = 2, horizon 6
    traj = rollout(record, None, [0.0], Z, 6)
    assert traj.shape == (2, 7, 1)
    for j, u in enumerate(seen):
        np.testing.assert_array_equal(u, Z[:, 2 * j : 2 * j + 2])
    np.testing.assert_array_equal(control_sequences(Z, 6)[:, 3], Z[:, 6:8])
    sol = SamplingMPC(lambda X, U: X + U.sum(1, keepdims=True), lambda t, Z: t[:, -1, 0] ** 2,
                      control_sequence_space([-1, -2], [1, 2], 3), horizon=3, rng=0).solve([1.0])
    np.testing.assert_array_equal(sol.control, sol.decision[:2])


def test_control_sequence_space_tiles_the_bounds():
    box = control_sequence_space([-1.0, -0.5], [1.0, 0.5], 3)
    np.testing.assert_array_equal(box.low, [-1.0, -0.5] * 3)
    with pytest.raises(ValueError, match="low and high"):
        control_sequence_space([-1.0, 0.0], [1.0], 3)


def test_custom_policy_and_state_dependent_space():
    seen_j = []

    def toward(X, Z, j):  # decision: a set-point held over the horizon
        seen_j.append(j)
        return np.clip(Z - X, -1.0, 1.0)

    mpc = SamplingMPC(integrator, to_goal, lambda x: Box(x - 0.5, x + 0.5), horizon=H,
                      policy=toward, rng=0)
    sol = mpc.solve([1.0])
    assert seen_j[:H] == list(range(H))
    assert 0.5 <= sol.decision[0] <= 1.5 and sol.control.shape == (1,)
    assert sol.control[0] == pytest.approx(np.clip(sol.decision[0] - 1.0, -1, 1))


def test_constraints_of_shape_n_and_n_by_horizon_are_both_honoured():
    up_down = np.array([[1.0, 1.0, 1.0, 1.0, -1.0]])  # x: .1 .2 .3 .4 .3
    final_only = SamplingMPC(integrator, to_goal, control_sequence_space([-1], [1], H),
                             horizon=H, constraints=[lambda t, Z: 0.35 - t[:, -1, 0]])
    every_step = make()
    assert final_only.problem([0.0]).feasible(up_down)[0]  # (n,): the final state only
    assert not every_step.problem([0.0]).feasible(up_down)[0]  # (n, H): step 4 violates
    both = make(constraints=[below, lambda t, Z: Z[:, 0]])  # and u_0 >= 0
    assert not both.problem([0.0]).feasible([[-0.1, 0, 0, 0, 0]])[0]
    assert both.problem([0.0]).feasible([[0.1, 0, 0, 0, 0]])[0]


def test_tie_break_among_exact_ties():
    flat = SamplingMPC(integrator, lambda t, Z: np.zeros(len(Z)), U, horizon=1, rng=0,
                       tie_break=lambda Z: np.abs(Z[:, 0] - 0.5))
    sol = flat.solve([0.0])
    samples = sol.result.samples
    assert sol.result.index == int(np.argmin(np.abs(samples[:, 0] - 0.5)))
    plain = SamplingMPC(integrator, lambda t, Z: np.zeros(len(Z)), U, horizon=1, rng=0)
    assert plain.solve([0.0]).result.index == 0


# ---------------------------------------------------------------- per-step params
def test_params_reach_the_cost_without_rebuilding():
    def cost(traj, Z, params):
        return (traj[:, -1, 0] - params["goal"]) ** 2

    mpc = SamplingMPC(integrator, cost, control_sequence_space([-1], [1], H), horizon=H,
                      params={"goal": 0.0, "unused": 1}, rng=0)
    up, down = mpc.solve([0.0], params={"goal": 0.4}), mpc.solve([0.0], params={"goal": -0.4})
    assert DT * up.decision.sum() > 0.3 and DT * down.decision.sum() < -0.3
    assert abs(DT * mpc.solve([0.0]).decision.sum()) < 0.1  # the default goal
    assert mpc.problem([0.0], params={"goal": 2.0}).params == {"goal": 2.0, "unused": 1}


def test_params_reach_space_constraints_and_kwargs_callables():
    got = {}

    def space(x, params):
        got["space"] = params["k"]
        return Box(x - 1, x + 1)

    def h(traj, Z, **kw):
        got["h"] = kw["params"]["k"]
        return np.ones(len(Z))

    mpc = SamplingMPC(integrator, to_goal, space, horizon=1, policy=lambda X, Z, j: Z - X,
                      constraints=[h], rng=0)
    mpc.solve([0.0], params={"k": 3})
    assert got == {"space": 3, "h": 3}


def test_params_that_no_callable_takes_are_refused():
    with pytest.raises(ValueError, match="no callable takes them"):
        make().solve([0.0], params={"goal": 1.0})
    with pytest.raises(ValueError, match="no callable takes them"):
        make(params={"goal": 1.0})


# ---------------------------------------------------------------- fallback
def all_infeasible(**kw):
    """Every sample infeasible; the margin grows with x_1, so the safest has the largest u_0."""
    return make(constraints=[lambda t, Z: t[:, 1, 0] - 10.0], **kw)


def test_default_fallback_is_the_safest_samples_first_control():
    sol = all_infeasible().solve([0.0])
    assert sol.fallback and not sol.feasible and sol.cost == 100.0
    samples = sol.result.samples
    k = int(np.argmax(samples[:, 0]))
    np.testing.assert_array_equal(sol.decision, samples[k])
    np.testing.assert_array_equal(sol.control, samples[k, :1])


def test_user_fallback_control_or_callable():
    sol = all_infeasible(fallback=[0.0]).solve([0.0])
    assert sol.fallback and sol.control.tolist() == [0.0]
    sol = all_infeasible(fallback=lambda x: -x).solve([0.7])
    assert sol.control.tolist() == [-0.7]
    sol = all_infeasible(fallback=lambda x, params: params["brake"]).solve(
        [0.7], params={"brake": np.array([-0.25])})
    assert sol.control.tolist() == [-0.25]
    assert not make(fallback=[0.0]).solve([0.0]).fallback  # only when nothing is feasible
    with pytest.raises(ValueError, match=r"fallback must be a finite control of shape \(1,\)"):
        make(fallback=[0.0, 1.0])
    with pytest.raises(ValueError, match=r"fallback must return an array of shape \(1,\)"):
        all_infeasible(fallback=lambda x: np.zeros(2)).solve([0.0])


def test_infeasible_cost_below_a_feasible_cost_warns():
    mpc = SamplingMPC(integrator, lambda t, Z: np.full(len(Z), 5.0), U, horizon=1,
                      constraints=[lambda t, Z: Z[:, 0]], infeasible_cost=1.0, rng=0)
    with pytest.warns(RuntimeWarning, match="infeasible_cost=1.0"):
        assert mpc.solve([0.0]).fallback


# ---------------------------------------------------------------- bad input
def bad_dynamics(X, U):
    return X[:, 0]


BAD = [
    ("dynamics shape", dict(dynamics=bad_dynamics), ValueError,
     [r"dynamics 'bad_dynamics'", r"shape \(200, 1\)", r"got shape \(200,\)"]),
    ("dynamics non-array", dict(dynamics=lambda X, U: X.tolist()), TypeError,
     ["dynamics must return a numpy array", "got list"]),
    ("dynamics broadcast", dict(dynamics=lambda X, U: np.zeros(1)), ValueError,
     [r"dynamics must return .* \(200, 1\)", r"got shape \(1,\)"]),
    ("cost shape", dict(cost=lambda t, Z: t[:, -1]), ValueError,
     [r"cost must return an array of shape \(200,\)", r"got shape \(200, 1\)"]),
    ("cost NaN", dict(cost=lambda t, Z: np.where(Z[:, 0] > 0, np.nan, 0.0)), ValueError,
     ["cost returned", "non-finite"]),
    ("cost non-array", dict(cost=lambda t, Z: 1.0), TypeError, ["cost must return", "float"]),
    ("constraint shape", dict(constraints=[below, lambda t, Z: 0.3 - t[:, :, 0]]), ValueError,
     [r"constraints\[1\]", r"\(200,\) or \(200, 5\) \(one per step\)", r"got shape \(200, 6\)"]),
    ("constraint bool", dict(constraints=[lambda t, Z: t[:, -1, 0] < 0.3]), TypeError,
     [r"constraints\[0\] must return a real array", "margin"]),
    ("constraint NaN", dict(constraints=[lambda t, Z: np.full(len(Z), np.nan)]), ValueError,
     [r"constraints\[0\] returned 200 NaN"]),
    ("policy shape", dict(policy=lambda X, Z, j: Z[:, :2], space=Box([-1] * 5, [1] * 5), nu=1),
     ValueError, [r"policy must return an array of shape \(200, 1\)", r"got shape \(200, 2\)"]),
    ("policy changes nu", dict(policy=lambda X, Z, j: Z[:, : 1 + (j > 0)],
                               space=Box([-1] * 5, [1] * 5)),
     ValueError, [r"policy must return .* \(200, 1\) for 200 states at step 1"]),
    ("in place", dict(dynamics=lambda X, U: X.__iadd__(U)), ValueError,
     ["dynamics wrote into its input X"]),
]


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_callable_output_names_the_callable_and_shapes(case):
    _, overrides, error, fragments = case
    args = dict(dynamics=integrator, cost=to_goal, space=control_sequence_space([-1], [1], H),
                horizon=H, constraints=[below], n_samples=200, rng=0)
    args.update(overrides)
    mpc = SamplingMPC(args.pop("dynamics"), args.pop("cost"), args.pop("space"), **args)
    with pytest.raises(error) as info:
        mpc.solve([0.0])
    for fragment in fragments:
        assert info.match(fragment)


def test_bad_state_and_construction_arguments_are_named():
    mpc = make(nx=1)
    with pytest.raises(ValueError, match=r"x must be a state of shape \(1,\), got shape \(2,\)"):
        mpc.solve([0.0, 1.0])
    with pytest.raises(ValueError, match=r"x must be a state of shape \(nx,\)"):
        make().solve([[0.0]])
    with pytest.raises(ValueError, match="x must be finite"):
        mpc.solve([np.nan])
    with pytest.raises(ValueError, match="horizon \\* nu"):
        SamplingMPC(integrator, to_goal, Box([-1] * 7, [1] * 7), horizon=5)
    with pytest.raises(TypeError, match="space must be a Space"):
        SamplingMPC(integrator, to_goal, 3, horizon=5)
    with pytest.raises(TypeError, match=r"space\(x\) must return a Space"):
        SamplingMPC(integrator, to_goal, lambda x: [0, 1], horizon=5).solve([0.0])
    with pytest.raises(TypeError, match="cost must be callable"):
        SamplingMPC(integrator, None, U, horizon=1)
    with pytest.raises(ValueError, match="horizon must be >= 1"):
        make(horizon=0)
    with pytest.raises(TypeError, match="identity must be JSON-serialisable"):
        make(identity=object())


# ---------------------------------------------------------------- Theorem 1 on the steps
def test_solution_percentile_has_theorem_1_confidence(coverage_check):
    """``P[J(sol) <= q_eps] >= 1 - (1 - eps)^N`` (Theorem 1), counted over fresh samples."""
    eps, n, trials = 0.02, 50, 400
    mpc = make(n_samples=n, rng=11)
    prob = mpc.problem([0.0])
    fresh = np.sort(prob.cost(prob.space.sample(200_000, np.random.default_rng(12))))
    assert np.mean(fresh < 100.0) > 5 * eps  # the eps-quantile lies among the feasible costs
    costs = np.array([mpc.solve([0.0]).cost for _ in range(trials)])
    better = np.searchsorted(fresh, costs, side="left") / fresh.size  # fraction strictly better
    hits = int(np.count_nonzero(better <= eps))
    nominal = confidence(n, eps)
    assert coverage_check(hits, trials, nominal)
    # and not better than the theorem allows: the step uses exactly N samples
    assert hits <= stats.binom.ppf(1 - 1e-3, trials, min(1.0, nominal + 0.02))


# ---------------------------------------------------------------- certificates
def certificate_for(cfg, bound=0.04):
    n_p = cfg["mpc"]["n_samples"]
    return CalibrationCertificate(bound=bound, epsilon=0.01, confidence=confidence(459, 0.01),
                                  n_environments=459, n_samples=n_p,
                                  config_hash=config_hash(cfg), config=cfg)


def test_configuration_is_plain_json_with_identity():
    cfg = make(identity={"name": "integrator", "dt": DT}).configuration()
    assert json.loads(json.dumps(cfg)) == cfg
    assert cfg["mpc"] == {"n_samples": 200, "horizon": H, "infeasible_cost": 100.0}
    assert cfg["identity"] == {"name": "integrator", "dt": DT}


def test_attach_matching_certificate_fills_the_solution(tmp_path):
    mpc = make(identity="integrator")
    mpc.attach(certificate_for(mpc.configuration()))
    sol = mpc.solve([0.0])
    assert (sol.gap_bound, sol.epsilon) == (0.04, 0.01)
    assert sol.confidence == pytest.approx(1 - 0.99**459)
    path = tmp_path / "cert.json"
    certificate_for(mpc.configuration(), bound=0.03).to_json(path)
    assert make(identity="integrator", certificate=path).solve([0.0]).gap_bound == 0.03


@pytest.mark.parametrize("other", [dict(n_samples=300), dict(identity="another"),
                                   dict(horizon=4, space=control_sequence_space([-1], [1], 4))])
def test_mismatching_certificate_is_refused(other):
    cert = certificate_for(make(identity="integrator").configuration())
    args = dict(identity="integrator")
    args.update(other)
    space = args.pop("space", control_sequence_space([-1], [1], H))
    mpc = SamplingMPC(integrator, to_goal, space, **{"horizon": H, **args})
    with pytest.raises(CertificateMismatchError, match="differing fields"):
        mpc.attach(cert)
    assert mpc.certificate is None


def test_no_warning_on_a_normal_step():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make().solve([0.0])
