"""Reference optimum (CasADi/IPOPT refinement + exact local search) and the dense check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmpc_gap.arena.scene import Scene, sample_scene
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, WaypointProblem
from nmpc_gap.calibration import nlp
from nmpc_gap.calibration.reference import (
    ReferenceSettings,
    dense_check,
    project,
    reference_optimum,
)


def _problems(n: int, seed: int = 3) -> list[WaypointProblem]:
    out = []
    for i in range(n):
        s = sample_scene(np.random.default_rng([seed, i]))
        out.append(WaypointProblem(s, s.agent))
    return out


def test_reference_never_above_percentile_and_samples(fast_reference):
    for i, prob in enumerate(_problems(8)):
        sol = PercentileMPC(MPCConfig(n_samples=300)).solve(prob.state, prob.scene, rng=i)
        ref = reference_optimum(prob, settings=fast_reference, rng=i,
                                candidates=[sol.result.x])
        assert ref.value <= sol.cost
        assert ref.value <= ref.search_value <= ref.best_sample_value
        assert ref.improvement >= 0
        # the reported value is the numpy J at a point of the waypoint set
        assert prob.space.contains(ref.x[None])[0]
        assert prob.cost(ref.x[None])[0] == pytest.approx(ref.value, abs=1e-12)


def test_reference_is_deterministic_given_rng(fast_reference):
    prob = _problems(1)[0]
    a = reference_optimum(prob, settings=fast_reference, rng=5)
    b = reference_optimum(prob, settings=fast_reference, rng=5)
    assert a.value == b.value and np.array_equal(a.x, b.x)
    assert [r.status for r in a.refinements] == [r.status for r in b.refinements]


def test_reference_beats_paper_style_reference_on_average():
    paper = ReferenceSettings(n_samples=2000, rim_points=0, local_candidates=0, top_k=1)
    ours = ReferenceSettings()
    worse = 0
    for i, prob in enumerate(_problems(6, seed=11)):
        a = reference_optimum(prob, settings=paper, rng=i)
        b = reference_optimum(prob, settings=ours, rng=i)
        worse += b.value > a.value + 1e-9
    assert worse == 0


def test_zero_cost_stops_the_search(fast_reference):
    # the robot next to a goal cell: S = 0 inside the annulus, nothing to refine
    scene = Scene(obstacles=((0, 0),), goals=((2, 4),), agent=(0.05, 0.0, 0.0), others=())
    prob = WaypointProblem(scene, scene.agent)
    ref = reference_optimum(prob, settings=fast_reference, rng=0)
    assert ref.value == 0.0 and ref.refinements == ()


def test_project_lands_in_the_waypoint_set():
    prob = WaypointProblem(sample_scene(1), (1.55, 1.15, 0.0), others=np.empty((0, 2)))
    pts = np.random.default_rng(0).uniform(-2, 2, size=(500, 2))
    Q, inside = project(prob, pts)
    assert inside.mean() > 0.95
    assert prob.space.contains(Q[inside]).all()


def test_dense_check_is_exact():
    prob = _problems(1, seed=7)[0]
    ref = reference_optimum(prob, settings=ReferenceSettings(n_samples=50, rim_points=0,
                                                             local_candidates=0, top_k=0), rng=0)
    dc = dense_check(prob, ref.value, n_points=30_000, rng=4, chunk=7_000)
    # brute force with the same points
    g = np.random.default_rng(4)
    pts = np.concatenate([prob.space.sample(m, g) for m in (7000, 7000, 7000, 7000, 2000)])
    best = prob.cost(pts).min()
    assert dc.beaten_by == pytest.approx(max(0.0, ref.value - best), abs=1e-15)
    assert dc.n_points == 30_000


def test_dense_check_rejects_bad_reference():
    prob = _problems(1)[0]
    with pytest.raises(ValueError, match="reference"):
        dense_check(prob, math.nan)


def test_nlp_is_built_once_per_structure():
    nlp._CACHE.clear()  # the test reads the process-wide cache it empties
    probs = _problems(30)
    by_key: dict[nlp.NLPStructure, list[WaypointProblem]] = {}
    for p in probs:
        by_key.setdefault(nlp.NLPStructure.of(p, nlp.IpoptSettings()), []).append(p)
    a, b = max(by_key.values(), key=len)[:2]
    ra = nlp.get_refiner(a)
    assert nlp.get_refiner(b) is ra  # same structure: reused, scene data are parameters
    assert len(by_key) < len(probs) / 2  # a few structures serve many problems
    near = np.array([[b.state[0] + 0.2, b.state[1]]])  # an agent within reach: its constraints
    c = WaypointProblem(b.scene, b.state, others=near)
    d = WaypointProblem(b.scene, b.state, others=np.empty((0, 2)))
    assert nlp.screen(c).agents.tolist() == [0] and nlp.screen(d).agents.size == 0
    assert nlp.get_refiner(c) is not nlp.get_refiner(d)


def test_screened_out_constraints_hold_for_every_waypoint():
    """screen() may only drop constraints that no waypoint of the box can violate."""
    rng = np.random.default_rng(0)
    checked = 0
    for prob in _problems(60, seed=21):
        a = nlp.screen(prob)
        r = nlp.get_refiner(prob)
        lo, hi = r.box(prob)
        W = rng.uniform(lo, hi, size=(400, 2))
        P = prob.rollout(W)  # (H, n, 2)
        margin = prob.config.barrier_margin
        traj = prob.others_trajectory  # (H, m, 2)
        for k in sorted(set(range(traj.shape[1])) - set(a.agents.tolist())):
            dist = np.linalg.norm(P - traj[:, None, k, :], axis=2)
            assert dist.min() > margin
        if not a.workspace:
            assert prob.scene.in_workspace(P.reshape(-1, 2)).all()
        kept_roll = {tuple(c) for c in np.round(a.rollout_cells[:, :2], 9).tolist()}
        kept_wp = {tuple(c) for c in np.round(a.waypoint_cells[:, :2], 9).tolist()}
        for row, col in prob.scene.obstacles:
            low, high = prob.scene.cell_bounds(row, col)
            key = tuple(np.round(0.5 * (low + high), 9).tolist())
            if key not in kept_roll:
                inside = np.all((P > low) & (P < high), axis=-1)
                assert not inside.any()
            if key not in kept_wp:  # waypoints of the disc ||w - p|| <= r_max
                disc = W[np.linalg.norm(W - prob.state[:2], axis=1) <= prob.config.r_max]
                assert not np.all((disc > low) & (disc < high), axis=-1).any()
        checked += 1
    assert checked == 60


def test_screen_is_tight_enough_to_matter_and_never_drops_a_reachable_constraint():
    """Robot driving straight at an agent / an obstacle edge from distances swept across the
    screening threshold: whatever is screened out is never met, and something is kept."""
    cfg = MPCConfig()
    reach = cfg.horizon * cfg.dt * 0.2
    ahead = np.array([[cfg.r_max, 0.0]])
    kept_agents = kept_cells = 0
    for d in np.linspace(0.0, 2.0 * reach, 41):
        # an agent at margin + d straight ahead
        scene = Scene(obstacles=(), goals=((4, 7),), agent=(0.0, 0.0, 0.0), others=())
        prob = WaypointProblem(scene, (0.0, 0.0, 0.0), others=[[cfg.barrier_margin + d, 0.0]])
        a = nlp.screen(prob)
        P = prob.rollout(prob.state[:2] + ahead)
        if a.agents.size:
            kept_agents += 1
        else:
            assert np.linalg.norm(P[:, 0] - prob.others[0], axis=1).min() > cfg.barrier_margin
        # an obstacle cell whose left edge is d ahead
        cell = (2, 4)
        low, _ = Scene(obstacles=(cell,), goals=((4, 7),), agent=(0.0, 0.0, 0.0),
                       others=()).cell_bounds(*cell)
        start = (float(low[0] - d - 1e-9), float(low[1] + 0.2), 0.0)
        scene = Scene(obstacles=(cell,), goals=((4, 7),), agent=start, others=())
        prob = WaypointProblem(scene, start, others=np.empty((0, 2)))
        a = nlp.screen(prob)
        P = prob.rollout(prob.state[:2] + ahead)
        if a.rollout_cells.shape[0]:
            kept_cells += 1
        else:
            assert not scene.in_obstacle(P[:, 0]).any()
    assert 0 < kept_agents < 41 and 0 < kept_cells < 41


def test_nlp_objective_is_the_distance_field_in_the_box():
    rng = np.random.default_rng(1)
    for prob in _problems(10, seed=4):
        r = nlp.get_refiner(prob)
        lo, hi = r.box(prob)
        for w in rng.uniform(lo, hi, size=(20, 2)):
            assert r.objective(prob, w) == pytest.approx(float(prob.field(w[None])[0]),
                                                         abs=1e-12)


def test_nlp_constraints_agree_with_numpy_feasibility():
    prob = _problems(1, seed=5)[0]
    r = nlp.get_refiner(prob)
    lbg, ubg = r.bounds
    W = prob.space.sample(200, 0)
    feas = prob.feasible(W)
    smooth = np.array([np.all((g >= lbg - 1e-9) & (g <= ubg + 1e-9))
                       for g in (r.constraint_values(prob, w) for w in W)])
    assert (smooth == feas).mean() > 0.97


def test_ipopt_exception_is_recorded_not_raised():
    prob = _problems(1)[0]
    r = nlp.get_refiner(prob)
    p = r.parameters(prob)
    p[:3] = np.nan  # a NaN state makes every function evaluation fail
    out = r.refine(prob, np.array([[0.0, 0.0]]), parameters=p)
    assert len(out) == 1 and not out[0].success


def test_settings_validate_their_fields():
    with pytest.raises(ValueError, match="distinct_radius"):
        ReferenceSettings(distinct_radius=0.0)
    with pytest.raises(ValueError, match="max_iter"):
        nlp.IpoptSettings(max_iter=0)
    s = ReferenceSettings()
    assert ReferenceSettings.from_dict(s.to_dict()) == s


def test_nan_cost_raises_with_a_clear_reason(fast_reference, monkeypatch):
    prob = _problems(1)[0]
    real = prob.cost

    def nan_sometimes(W):
        out = real(W).copy()
        out[::7] = np.nan
        return out

    monkeypatch.setattr(prob, "cost", nan_sometimes)
    with pytest.raises(ValueError, match="non-finite"):
        reference_optimum(prob, settings=fast_reference, rng=0)
