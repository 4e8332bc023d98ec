"""The faster reference search against nmpc-gap 0.1.0's (kept in ``reference_v1``): the same
geometry, bit for bit, and a reference value never above the old one (to 1e-9)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import reference_v1 as v1

from nmpc_gap.arena.scene import Scene, SceneDistribution
from nmpc_gap.arena.waypoint import MPCConfig, WaypointProblem
from nmpc_gap.calibration import environments
from nmpc_gap.calibration.reference import (
    ReferenceSettings,
    local_search,
    project,
    reference_optimum,
)
from nmpc_gap.calibration.spec import PERCENTILE_STREAM, REFERENCE_STREAM, SCENE_STREAM, make_spec


def _v1_settings(s: ReferenceSettings) -> v1.ReferenceSettings:
    fields = v1.ReferenceSettings.__dataclass_fields__
    return v1.ReferenceSettings.from_dict({k: v for k, v in s.to_dict().items() if k in fields})


def _problems(n: int, seed: int) -> list[WaypointProblem]:
    dist = SceneDistribution()
    out = []
    for i in range(n):
        s = dist.sample(np.random.default_rng([seed, i]))
        out.append(WaypointProblem(s, s.agent, s.other_positions, MPCConfig()))
    return out


def _edge_problems() -> list[WaypointProblem]:
    """Robots at a wall, in a corner (clipped annuli) and in the open."""
    scene = Scene(obstacles=((3, 3),), goals=((4, 7),), agent=(1.0, 1.0, 0.0), others=())
    lo, hi = scene.workspace_low, scene.workspace_high
    poses = [(lo[0] + 0.01, 1.0, 0.0), (lo[0] + 1e-7, lo[1] + 0.03, 1.0),
             (hi[0] - 0.05, hi[1] - 0.19, 2.0), (0.5 * (lo[0] + hi[0]), 0.4, -1.0)]
    return [WaypointProblem(scene, p, others=np.empty((0, 2))) for p in poses]


def test_project_is_bit_identical_to_v1():
    rng = np.random.default_rng(0)
    for prob in _edge_problems() + _problems(6, seed=1):
        c = prob.space.center
        pts = np.concatenate([
            c + rng.uniform(-0.4, 0.4, size=(3000, 2)),   # everywhere around the annulus
            c + rng.uniform(-0.03, 0.03, size=(300, 2)),  # inside r_min
            np.array([c, c, [np.nan, 0.0], [np.inf, 1.0], [-np.inf, -np.inf]]),
        ])
        with np.errstate(invalid="ignore"):  # the infinite points (both warn alike)
            Q, inside = project(prob, pts)
            Q1, inside1 = v1.project(prob, pts)
        assert np.array_equal(Q, Q1, equal_nan=True)
        assert np.array_equal(inside, inside1)
        assert not inside[-3:].any() and inside.any() and not inside.all()


def test_local_search_is_bit_identical_to_v1():
    for k, prob in enumerate(_edge_problems() + _problems(4, seed=2)):
        X = prob.space.sample(400, k)
        J = prob.cost(X)
        idx = np.argsort(J, kind="stable")[:5]
        kw = {"radius": 0.01, "rounds": 10, "n_samples": 32}
        a = local_search(prob, X[idx], J[idx], np.random.default_rng(k), **kw)
        b = v1.local_search(prob, X[idx], J[idx], np.random.default_rng(k), **kw)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_without_local_search_the_reference_is_v1_bit_for_bit():
    """``local_candidates = 0``: IPOPT from the best distinct samples and rim points, as before
    (the candidate selection takes the 256 best of 2 000 + 1 024 without sorting them all)."""
    s = ReferenceSettings(local_candidates=0, top_k=3)
    for i, prob in enumerate(_problems(6, seed=3)):
        a = reference_optimum(prob, settings=s, rng=i)
        b = v1.reference_optimum(prob, settings=_v1_settings(s), rng=i)
        assert a.value == b.value and np.array_equal(a.x, b.x) and a.source == b.source
        assert a.best_sample_value == b.best_sample_value
        assert [r.status for r in a.refinements] == [r.status for r in b.refinements]
        assert np.array_equal(a.refined_values, b.refined_values)
        assert a.n_evaluations == b.n_evaluations


def test_reference_is_never_above_v1():
    """The default search (zoom, polish, IPOPT only where it can win) against the old one
    (IPOPT from the 5 best samples, then the zoom) on the same problems and streams."""
    s = ReferenceSettings()
    lower = 0
    for i, prob in enumerate(_problems(40, seed=4)):
        new = reference_optimum(prob, settings=s, rng=i)
        old = v1.reference_optimum(prob, settings=_v1_settings(s), rng=i)
        assert new.search_value <= old.search_value + 1e-9, (i, new.search_value - old.value)
        assert new.best_sample_value == old.best_sample_value  # the same 2000 samples
        lower += new.search_value < old.search_value - 1e-9
        # far fewer IPOPT runs
        assert len(new.refinements) <= len(old.refinements)
    assert lower > 0  # and it does better somewhere


def test_a_slow_descent_along_a_boundary_is_followed():
    """Validation environment 3043 (seed 0): the optimum lies on a constraint boundary the
    shrinking discs crawl along; the growing discs of the last stage reach v1's value."""
    spec = make_spec(3044, 300, kind="validation")
    arena = spec.family.obj
    scene = arena.scene_distribution.sample(spec.generator(3043, SCENE_STREAM))
    prob = WaypointProblem(scene, scene.agent, scene.other_positions, arena.config)
    s = ReferenceSettings()
    g = [spec.generator(3043, REFERENCE_STREAM) for _ in range(2)]
    old = v1.reference_optimum(prob, settings=_v1_settings(s), rng=g[0])
    new = reference_optimum(prob, settings=s, rng=g[1])
    assert new.search_value <= old.search_value + 1e-9


def test_ipopt_refines_only_candidates_still_descending():
    probs = _problems(12, seed=5)
    runs = {}
    for name, s in {"default": ReferenceSettings(),
                    "every candidate": ReferenceSettings(refine_radius=1e-300),
                    "no polish": ReferenceSettings(polish_rounds=0)}.items():
        refs = [reference_optimum(p, settings=s, rng=i) for i, p in enumerate(probs)]
        runs[name] = sum(len(r.refinements) for r in refs)
    # a polished candidate whose disc collapsed is not refined; without a polish (or with a
    # zero-width gate) every distinct candidate may be
    assert runs["default"] < runs["every candidate"]
    assert runs["no polish"] == runs["every candidate"] > 0


def test_new_settings_validate_and_old_records_load():
    for bad in ({"polish_rounds": -1}, {"polish_radius": 0.0}, {"refine_radius": -1.0},
                {"follow_rounds": -2}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ReferenceSettings(**bad)
    old = {k: v for k, v in ReferenceSettings().to_dict().items()
           if k not in ("polish_rounds", "polish_radius", "refine_radius", "follow_rounds")}
    assert ReferenceSettings.from_dict(old) == ReferenceSettings()  # a 0.1.0 certificate's


def test_shared_controller_gives_the_fresh_controllers_solution(fast_reference):
    spec = make_spec(3, [200, 300], reference=fast_reference)
    rec = environments.compute_environment(spec, 1)
    again = environments.compute_environment(spec, 1)  # the cached controllers, reused
    scene = spec.family.obj.scene_distribution.sample(spec.generator(1, SCENE_STREAM))
    for k, n in enumerate(spec.n_samples):
        fresh = spec.family.obj.controller(n).solve(scene.agent, scene, scene.other_positions,
                                         rng=spec.generator(1, PERCENTILE_STREAM, n))
        assert rec["percentile_cost"][k] == again["percentile_cost"][k] == float(fresh.cost)
        assert rec["percentile_x"][k] == np.asarray(fresh.result.x, dtype=float).tolist()
        # one in_obstacle call for every N_p's reference point, as one call per point
        x = np.asarray(rec["reference_x"][k], dtype=float)[None]
        assert rec["reference_in_obstacle"][k] == bool(scene.in_obstacle(x)[0])


def test_replace_keeps_the_settings_type():
    s = dataclasses.replace(ReferenceSettings(), polish_rounds=4)
    assert ReferenceSettings.from_dict(s.to_dict()) == s
