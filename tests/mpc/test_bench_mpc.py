"""``nmpc-gap bench mpc`` times the preset's paths and the generic SamplingMPC of the same
problem side by side, and checks that they agree; it puts the peers (do-mpc, pytorch_mppi) and
the batched robots beside them, and skips a peer that is not installed with a note."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")

from nmpc_gap.bench import batched, peers  # noqa: E402
from nmpc_gap.bench import mpc as bench_mpc  # noqa: E402


@pytest.fixture(scope="module")
def quick_run():
    res = bench_mpc.run(quick=True)
    return res, bench_mpc.report(res)


def test_bench_mpc_reports_the_generic_path_beside_the_preset(quick_run):
    res, md = quick_run
    assert {"numpy", bench_mpc.GENERIC} <= set(res["kernels"])
    assert res["generic_identical"] and res["kernels_identical"]
    k = res["kernels"]
    assert res["generic_over_numpy"] == k[bench_mpc.GENERIC]["median_ms"] / k["numpy"]["median_ms"]
    assert k[bench_mpc.GENERIC]["mean_cost"] == k["numpy"]["mean_cost"]
    assert "generic SamplingMPC (waypoint_sampling_mpc)" in md and "target <= 1.5x" in md


def test_bench_mpc_shows_ours_against_the_ipopt_nmpc_with_targets_pass_or_fail(quick_run):
    from nmpc_gap.arena.waypoint import numba_kernels

    res, md = quick_run
    default = "numba" if numba_kernels() is not None else "numpy"
    assert res["default_kernel"] == default
    sp = res["speedup_over_ipopt"]
    assert {name: s["kernel"] for name, s in sp.items()} == {"default": default, "numpy": "numpy"}
    assert sp["default"]["target"] == 50 and sp["numpy"]["target"] == 15
    for s in sp.values():
        assert s["ratio"] == res["ipopt"]["median_ms"] / res["kernels"][s["kernel"]]["median_ms"]
        assert s["pass"] == (s["ratio"] >= s["target"])
    verdict = {True: "pass", False: "fail"}
    assert (f"| ours ({default}, default) vs IPOPT NMPC | {sp['default']['ratio']:.1f}x | >= 50x "
            f"| {verdict[sp['default']['pass']]} |") in md
    assert (f"| ours (numpy) vs IPOPT NMPC | {sp['numpy']['ratio']:.1f}x | >= 15x "
            f"| {verdict[sp['numpy']['pass']]} |") in md
    assert res["ipopt"]["over_default"] == (res["ipopt"]["median_ms"]
                                            / res["kernels"][default]["median_ms"])


def test_bench_mpc_reports_the_step_against_its_compiled_call(quick_run):
    from nmpc_gap.arena.waypoint import numba_kernels

    res, md = quick_run
    if numba_kernels() is None:
        assert "floor" not in res
        return
    f = res["floor"]
    assert 0.0 < f["kernel_median_ms"] < f["step_median_ms"]
    assert 0.0 < f["rest_median_ms"] and f["kernel_median_ms"] < f["parts_median_ms"]
    assert f["step_median_ms"] == res["kernels"]["numba"]["median_ms"]
    assert f["rest_over_kernel"] == f["rest_median_ms"] / f["kernel_median_ms"]
    assert f["pass"] == (f["rest_median_ms"] <= f["target"] * f["kernel_median_ms"])
    assert f"= {f['rest_over_kernel']:.2f}x the compiled call (target <= 1x: " in md


def test_bench_mpc_puts_the_peers_side_by_side_or_says_why_not(quick_run):
    res, md = quick_run
    default_ms = res["kernels"][res["default_kernel"]]["median_ms"]
    dm = res["peers"][bench_mpc.DO_MPC]
    assert dm["available"] == peers.do_mpc_available()
    if dm["available"]:
        assert dm["over_default"] == dm["median_ms"] / default_ms
        assert 0.0 <= dm["violation_fraction"] <= 0.1
        assert dm["models_built"] >= 1 and dm["setup_s_total"] > 0
        assert dm["mean_cost"] < res["kernels"]["numpy"]["mean_cost"] + 0.05
        assert f"| {bench_mpc.DO_MPC} | {dm['median_ms']:.3f} |" in md
        assert "do-mpc model(s) built" in md
    mp = res["peers"][bench_mpc.MPPI]
    assert mp["available"] == peers.pytorch_mppi_available()
    if not mp["available"]:
        assert "skipped" in mp["note"] and mp["note"] in md


def test_bench_mpc_runs_without_do_mpc_and_says_so(monkeypatch):
    monkeypatch.setattr(peers, "do_mpc_available", lambda: False)
    res = bench_mpc.run(quick=True)
    dm = res["peers"][bench_mpc.DO_MPC]
    assert dm == {"available": False, "note": dm["note"]} and "nmpc-gap[peers]" in dm["note"]
    md = bench_mpc.report(res)
    assert dm["note"] in md and f"| {bench_mpc.DO_MPC} | - |" in md
    assert "ours (numpy) vs IPOPT NMPC" in md


def test_bench_mpc_times_the_batched_act_against_a_loop_and_rolls_out_make_vec(quick_run):
    res, md = quick_run
    b = res["batched"]
    assert b["num_envs"] == 16 and b["n_batches"] >= 1
    assert b["ratio"] == pytest.approx(b["loop_per_robot_ms"] / b["batched_per_robot_ms"])
    assert b["same_controls"]  # both controllers seeded alike
    ro = b["rollout"]
    assert 0 <= ro["successes"] <= ro["episodes_ended"]
    assert ro["robot_steps_per_s"] < min(ro["act_robot_steps_per_s"], ro["env_robot_steps_per_s"])
    assert f"{b['ratio']:.2f}x per robot (target >= 3x:" in md
    from nmpc_gap.arena.waypoint import numba_kernels

    if numba_kernels() is not None:  # the compiled share bounds what batching can gain
        assert 0.0 < b["compiled_per_robot_ms"] < b["batched_per_robot_ms"]
        assert b["bound"] == pytest.approx(b["loop_per_robot_ms"] / b["compiled_per_robot_ms"])
        assert f"more than {b['bound']:.2f}x slower" in md


def test_select_cuts_a_vector_env_batch_to_the_chosen_robots():
    import gymnasium as gym

    from nmpc_gap import PercentileMPC
    from nmpc_gap.arena.observations import split_batch
    from nmpc_gap.envs import UNICYCLE_GRID_ID

    envs = gym.make_vec(UNICYCLE_GRID_ID, num_envs=3, vectorization_mode="sync")
    try:
        obs, info = envs.reset(seed=3)
        obs, *_, info = envs.step(np.zeros((3, 2)))
    finally:
        envs.close()
    idx = np.array([0, 2])
    o, i = batched.select(obs, info, idx)
    assert o["agent"].shape == (2, 3) and np.array_equal(o["agent"], obs["agent"][idx])
    assert np.array_equal(i["agent_state"], info["agent_state"][idx])
    assert i["_agent_state"].shape == (2,) and list(i["scene"]) == list(info["scene"][idx])
    sub = PercentileMPC(rng=5).act(o, i)
    single = PercentileMPC(rng=5)
    whole = split_batch(obs, info, 3)
    assert np.array_equal(sub, np.array([single.act(*whole[j]) for j in idx]))


def _near_obstacle_states(n_scenes):
    """Steps with the robot 3 cm off a side of an obstacle cell, turned towards it, another
    robot 0.25 m to its side: the obstacle and agent constraints bind at some of them."""
    from nmpc_gap import sample_scene
    from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC

    mpc = PercentileMPC(MPCConfig(), kernel="numpy")
    out = []
    for k in range(n_scenes):
        scene = sample_scene(k)
        for r, c in scene.obstacles[:2]:
            lo, hi = map(np.asarray, scene.cell_bounds(r, c))
            for d in np.array([(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]):
                p = 0.5 * (lo + hi) + d * (0.5 * (hi - lo) + 0.03)
                if not scene.in_workspace(p[None])[0] or scene.in_obstacle(p[None])[0]:
                    continue
                state = np.array([*p, np.arctan2(-d[1], -d[0]) + 0.6])
                others = p[None] + 0.25 * np.array([[d[1], -d[0]]])
                sol = mpc.solve(state, scene, others, rng=k)
                if sol.feasible:
                    out.append((mpc.problem(state, scene, others),
                                sol.result.samples[np.argmin(sol.result.costs)]))
    return out


def test_do_mpc_peer_solves_the_same_problem_as_the_ipopt_nmpc():
    pytest.importorskip("do_mpc")
    from nmpc_gap.calibration.nlp import IpoptSettings, get_refiner

    settings = IpoptSettings(max_iter=100)
    states = _near_obstacle_states(6)
    assert len(states) == 30
    peer = peers.DoMPCWaypoint(states[0][0], settings)
    j_peer, j_ipopt = [], []
    for prob, warm in states:  # from the same start as the IPOPT NMPC
        w = peer.solve(prob, warm).waypoint
        x = get_refiner(prob, settings).refine(prob, warm[None])[0].x
        j_peer.append(prob.cost(w[None])[0])
        j_ipopt.append(prob.cost(x[None])[0])
    jp, ji = np.array(j_peer), np.array(j_ipopt)
    both = (jp < 100) & (ji < 100)
    # today: 26 / 30 feasible under the exact J (the 4 others end 1e-8 m inside a cell, on
    # IPOPT's tolerance), 25 / 30 on the IPOPT NMPC's J to 1e-6, 3e-5 m apart on average;
    # without the obstacle constraints 22 and 21, with the agents' coordinates mixed up 0.02 m
    assert np.mean(jp < 100) >= 0.8
    assert np.mean(np.abs(jp - ji) <= 1e-6) >= 0.75
    assert np.mean(np.abs(jp[both] - ji[both])) <= 1e-3


def test_do_mpc_peer_refuses_a_problem_of_another_structure():
    pytest.importorskip("do_mpc")
    from nmpc_gap import Scene

    prob, warm = _near_obstacle_states(1)[0]
    peer = peers.DoMPCWaypoint(prob)
    assert peer.key[:2] == (len(prob.scene.obstacles), prob.others.shape[0])
    assert peer.setup_seconds > 0
    bare = Scene(obstacles=(), goals=prob.scene.goals, agent=tuple(prob.state),
                 grid_shape=prob.scene.grid_shape)
    other = type(prob)(bare, prob.state, prob.others, prob.config)
    with pytest.raises(ValueError, match=r"structure \(0, 1\)"):
        peer.solve(other, warm)


def test_mppi_peer_returns_a_waypoint_near_the_robot():
    pytest.importorskip("torch")
    pytest.importorskip("pytorch_mppi")
    from nmpc_gap.arena.waypoint import MPCConfig

    prob, _ = _near_obstacle_states(1)[0]
    step = peers.MPPIWaypoint(MPCConfig(), seed=0).solve(prob)
    assert step.waypoint.shape == (2,)
    assert np.linalg.norm(step.waypoint - prob.state[:2]) <= MPCConfig().r_max * np.sqrt(2)
