"""``nmpc-gap bench mpc``: latency of one percentile-MPC step, against an IPOPT NMPC.

The states are those a closed-loop run of the percentile MPC meets (a few seeded episodes of
``nmpc_gap/UnicycleGrid-v0``). On every recorded state, in one run:

* the percentile MPC (N_p = 300, horizon 5) with the numpy feasibility path and with the optional
  compiled (numba) kernel — same samples, same results (checked here too);
* the same problem supplied as a user would, through the generic contract: the
  :class:`~nmpc_gap.SamplingMPC` of :func:`~nmpc_gap.waypoint_sampling_mpc` (same samples, same
  costs, checked), whose overhead over the preset's numpy path is the ratio reported
  (target <= :data:`GENERIC_TARGET`);
* an IPOPT NMPC for the same problem built with CasADi (eq. NMPC-A: minimise ``S(w)`` subject to
  the smooth rollout constraints, the parametric NLP of :mod:`nmpc_gap.calibration.nlp`),
  warm-started from the previous step's solution (the first step from the best of the
  percentile samples).

Reported: median / p95 latency of each, and the augmented cost ``J`` each achieves on the same
states (IPOPT's point re-scored with the controller's own ``J``; an IPOPT point that violates the
exact constraints scores 100).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, numba_kernels
from nmpc_gap.arena.waypoint_sampling import waypoint_sampling_mpc
from nmpc_gap.bench.timing import machine_info
from nmpc_gap.reporting import markdown_table

TARGET_MS = 0.2
GENERIC_TARGET = 1.5
"""Target of the generic path's median step time over the preset's numpy path."""
GENERIC = "generic SamplingMPC"


def _states(n_episodes: int, seed: int, max_steps: int) -> list[tuple[Any, np.ndarray, np.ndarray]]:
    from nmpc_gap.envs.simulation import episode_seeds, make_env, run_episode

    env = make_env()
    mpc = PercentileMPC(MPCConfig())
    out = []
    for s in episode_seeds(seed, n_episodes):
        rec = run_episode(mpc, env, seed=s, record=True, max_steps=max_steps).recording
        for k in range(rec.chosen.shape[0]):
            out.append((rec.scene, rec.agent[k].astype(float), rec.others[k][:, :2].astype(float)))
    env.close()
    return out


def run(*, quick: bool = False, n_episodes: int = 5, seed: int = 0) -> dict[str, Any]:
    """Time the percentile MPC (numpy / numba) and an IPOPT NMPC on the same closed-loop states."""
    from nmpc_gap.calibration.nlp import IpoptSettings, get_refiner

    states = _states(1 if quick else n_episodes, seed, 60 if quick else 400)
    kernels = ["numpy"] + (["numba"] if numba_kernels() is not None else [])
    mpcs = {k: PercentileMPC(MPCConfig(), kernel=k) for k in kernels}
    for m in mpcs.values():  # compile / warm caches outside the timing
        m.solve(states[0][1], states[0][0], states[0][2], rng=0)
    generic: dict[Any, Any] = {}  # one SamplingMPC per scene, built outside the timing
    for scene, _, _ in states:
        if scene not in generic:
            generic[scene] = waypoint_sampling_mpc(scene, MPCConfig())
    generic[states[0][0]].solve(states[0][1], rng=0, params={"others": states[0][2]})
    times: dict[str, list[float]] = {k: [] for k in [*kernels, GENERIC]}
    costs: dict[str, list[float]] = {k: [] for k in [*kernels, GENERIC]}
    identical = generic_identical = True
    ipopt_t: list[float] = []
    ipopt_cost: list[float] = []
    ipopt_ok: list[bool] = []
    settings = IpoptSettings(max_iter=100)
    warm: np.ndarray | None = None
    prev_scene = None
    clock = time.perf_counter
    for i, (scene, state, others) in enumerate(states):
        sols = {}
        for k in kernels:  # same seed: identical samples for both kernels
            g = np.random.default_rng(i)  # made outside the timed call
            t0 = clock()
            sols[k] = mpcs[k].solve(state, scene, others, rng=g)
            times[k].append(clock() - t0)
            costs[k].append(sols[k].cost)
        g = np.random.default_rng(i)
        t0 = clock()
        gen = generic[scene].solve(state, rng=g, params={"others": others})
        times[GENERIC].append(clock() - t0)
        costs[GENERIC].append(gen.cost)
        generic_identical &= bool(np.array_equal(gen.result.costs, sols["numpy"].result.costs))
        if len(kernels) == 2:
            identical &= bool(np.array_equal(sols["numpy"].result.costs,
                                             sols["numba"].result.costs))
        ref = sols[kernels[0]]
        prob = mpcs[kernels[0]].problem(state, scene, others)
        if warm is None or scene is not prev_scene or not prob.space.contains(warm)[0]:
            warm = ref.result.samples[np.argmin(ref.result.costs)]
        t0 = clock()
        nlp = get_refiner(prob, settings)
        r = nlp.refine(prob, warm[None])[0]
        ipopt_t.append(clock() - t0)
        x = r.x if r.x is not None else warm
        ipopt_cost.append(float(prob.cost(x[None])[0]))
        ipopt_ok.append(bool(r.success))
        warm, prev_scene = x, scene
    res: dict[str, Any] = {"n_states": len(states), "kernels": {}, "machine": machine_info()}
    for k in [*kernels, GENERIC]:
        t = np.array(times[k]) * 1e3
        res["kernels"][k] = {
            "median_ms": float(np.median(t)),
            "p95_ms": float(np.percentile(t, 95)),
            "mean_cost": float(np.mean(costs[k])),
        }
    ti = np.array(ipopt_t) * 1e3
    jp = np.array(costs[kernels[0]])
    ji = np.array(ipopt_cost)
    res["ipopt"] = {
        "median_ms": float(np.median(ti)),
        "p95_ms": float(np.percentile(ti, 95)),
        "mean_cost": float(np.mean(ji)),
        "success_rate": float(np.mean(ipopt_ok)),
        "infeasible_fraction": float(np.mean(ji >= MPCConfig().infeasible_cost)),
        "better_than_percentile": float(np.mean(ji < jp - 1e-9)),
        "median_cost_difference": float(np.median(ji - jp)),
    }
    res["kernels_identical"] = identical
    res["generic_identical"] = generic_identical
    res["generic_over_numpy"] = (res["kernels"][GENERIC]["median_ms"]
                                 / res["kernels"]["numpy"]["median_ms"])
    res["generic_target"] = GENERIC_TARGET
    res["target_ms"] = TARGET_MS
    return res


def report(res: dict[str, Any]) -> str:
    """Markdown summary of :func:`run`."""
    rows = []
    for k, r in res["kernels"].items():
        name = f"{k} (waypoint_sampling_mpc)" if k == GENERIC else f"percentile MPC, {k}"
        rows.append([name, f"{r['median_ms']:.3f}", f"{r['p95_ms']:.3f}",
                     f"{r['mean_cost']:.4f}", "yes" if r["median_ms"] <= TARGET_MS else "no"])
    ip = res["ipopt"]
    rows.append(["IPOPT NMPC (CasADi, warm start)", f"{ip['median_ms']:.3f}",
                 f"{ip['p95_ms']:.3f}", f"{ip['mean_cost']:.4f}", "-"])
    m = res["machine"]
    return (
        f"MPC step latency on {res['n_states']} closed-loop states (N_p = 300, horizon 5).\n\n"
        + markdown_table(["controller", "median (ms)", "p95 (ms)", "mean J", "<= 0.2 ms"], rows)
        + f"\n\nnumpy and numba kernels gave identical costs: {res['kernels_identical']}; the "
        f"generic SamplingMPC of the same problem gave the numpy path's costs: "
        f"{res['generic_identical']}, in {res['generic_over_numpy']:.2f}x its median step time "
        f"(target <= {res['generic_target']}x). "
        f"IPOPT: success {ip['success_rate']:.1%}, infeasible under the exact J "
        f"{ip['infeasible_fraction']:.1%}, lower J than the percentile MPC on "
        f"{ip['better_than_percentile']:.1%} of states, median J difference "
        f"{ip['median_cost_difference']:+.4f} m.\n\nMachine: {m['cpu']}, {m['cores']} cores, "
        f"Python {m['python']}, numpy {m['numpy']}.\n"
    )
