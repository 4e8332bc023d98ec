"""``nmpc-gap bench mpc``: latency of one percentile-MPC step, against an IPOPT NMPC.

The states are those a closed-loop run of the percentile MPC meets (a few seeded episodes of
``nmpc_gap/UnicycleGrid-v0``). On every recorded state, in one run:

* the percentile MPC (N_p = 300, horizon 5) with the numpy feasibility path and with the optional
  compiled (numba) kernel — same samples, same results (checked here too) — on the paper's
  problem (:data:`PROBLEM`), which every other controller here solves; and the package default
  (the line-of-sight rule) with the default kernel, for its own cost;
* the same problem supplied as a user would, through the generic contract: the
  :class:`~nmpc_gap.SamplingMPC` of :func:`~nmpc_gap.waypoint_sampling_mpc` (same samples, same
  costs, checked), whose overhead over the preset's numpy path is the ratio reported
  (target <= :data:`GENERIC_TARGET`);
* an IPOPT NMPC for the same problem built with CasADi (eq. NMPC-A: minimise ``S(w)`` subject to
  the smooth rollout constraints, the parametric NLP of :mod:`nmpc_gap.calibration.nlp`),
  warm-started from the previous step's solution (the first step from the best of the
  percentile samples).

* peers of the same problem (:mod:`nmpc_gap.bench.peers`): do-mpc (IPOPT through do-mpc's
  ``MPC``, one model per number of obstacle cells and agents with the scene's data as
  parameters, its set-up timed apart from the steps; skipped with a note without the ``peers``
  extra) and pytorch_mppi (skipped with a note unless it and torch can be imported).

* the MuJoCo peers (:func:`nmpc_gap.bench.mujoco.closed_loop_peers`: ours, MJPC's Predictive
  Sampling rule and pytorch_mppi on the shipped arm family in closed loop, each answer
  certified a posteriori), skipped with a note without the ``mujoco`` extra.

Reported: median / p95 latency of each, the augmented cost ``J`` each achieves on the same
states (every other solver's point re-scored with the controller's own ``J``; a point that
violates the exact constraints scores 100), the fraction of such violations, each one's median
over ours (default kernel), and ours against the IPOPT NMPC with the targets
(:data:`SPEEDUP_TARGETS`). Then the batched robots of :mod:`nmpc_gap.bench.batched`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, numba_kernels
from nmpc_gap.arena.waypoint_sampling import waypoint_sampling_mpc
from nmpc_gap.arena.waypoint_step import step_kernel
from nmpc_gap.bench import batched, peers
from nmpc_gap.bench.timing import machine_info
from nmpc_gap.certify._validation import as_generator
from nmpc_gap.certify.percentile import result_at
from nmpc_gap.mpc.solution import MPCSolution
from nmpc_gap.reporting import markdown_table

TARGET_MS = 0.2
GENERIC_TARGET = 1.5
"""Target of the generic path's median step time over the preset's numpy path."""
GENERIC = "generic SamplingMPC"
SPEEDUP_TARGETS = {"default": 50.0, "numpy": 15.0}
"""Targets of the IPOPT NMPC's median step time over ours (default kernel, numpy path)."""
FLOOR_TARGET = 1.0
"""Target of the default step's sampling and set-up (the step minus its compiled call, median
over the states) over the compiled call's median time."""
DO_MPC = "do-mpc (IPOPT)"
PROBLEM = MPCConfig(line_of_sight=False)
"""The problem every controller of the table solves: the paper's (eq. NMPC-B). The NLPs of the
IPOPT NMPC and do-mpc cannot state the package default's line-of-sight rule, which is timed in
its own row (:data:`LINE_OF_SIGHT`)."""
LINE_OF_SIGHT = "line-of-sight"
PASSES = 5
"""Passes of our controllers over the states (each state's time: the median of its passes)."""
MPPI = "pytorch_mppi"


def closed_loop_states(n_episodes: int, seed: int, max_steps: int
                       ) -> list[tuple[Any, np.ndarray, np.ndarray]]:
    """``(scene, pose, others' positions)`` at every step of ``n_episodes`` seeded episodes of
    the percentile MPC (at most ``max_steps`` each)."""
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


class _Peers:
    """The peers that can run here, each timed and re-scored on the same states as ours."""

    def __init__(self, settings: Any, seed: int) -> None:
        self.notes: dict[str, str] = {}
        self.do_mpc: dict[Any, peers.DoMPCWaypoint] | None = {}
        self.mppi: peers.MPPIWaypoint | None = None
        if not peers.do_mpc_available():
            self.do_mpc = None
            self.notes[DO_MPC] = 'skipped: do-mpc is not installed (pip install "nmpc-gap[peers]")'
        if peers.pytorch_mppi_available():
            self.mppi = peers.MPPIWaypoint(MPCConfig(), seed=seed)
        else:
            self.notes[MPPI] = ("skipped: pytorch_mppi (and torch) cannot be imported; this "
                                "project does not install torch")
        self.settings = settings
        self.setup_s: list[float] = []
        self.times: dict[str, list[float]] = {DO_MPC: [], MPPI: []}
        self.solver_s: list[float] = []
        self.costs: dict[str, list[float]] = {DO_MPC: [], MPPI: []}
        self.ok: dict[str, list[bool]] = {DO_MPC: [], MPPI: []}

    def step(self, prob: Any, warm: np.ndarray | None) -> None:
        clock = time.perf_counter
        if self.do_mpc is not None:
            key = peers.DoMPCWaypoint.structure(prob)
            if key not in self.do_mpc:  # set-up: outside the step timing
                self.do_mpc[key] = peers.DoMPCWaypoint(prob, self.settings)
                self.setup_s.append(self.do_mpc[key].setup_seconds)
            t0 = clock()
            r = self.do_mpc[key].solve(prob, warm)
            self.times[DO_MPC].append(clock() - t0)
            self.solver_s.append(r.solver_seconds)
            self.costs[DO_MPC].append(float(prob.cost(r.waypoint[None])[0]))
            self.ok[DO_MPC].append(r.success)
        if self.mppi is not None:
            t0 = clock()
            r = self.mppi.solve(prob)
            self.times[MPPI].append(clock() - t0)
            self.costs[MPPI].append(float(prob.cost(r.waypoint[None])[0]))
            self.ok[MPPI].append(r.success)

    def results(self, default_ms: float) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in (DO_MPC, MPPI):
            if not self.times[name]:
                out[name] = {"available": False, "note": self.notes.get(name, "not run")}
                continue
            out[name] = {"available": True, "note": "",
                         **_summary(self.times[name], self.costs[name], default_ms),
                         "success_rate": float(np.mean(self.ok[name]))}
        if self.times[DO_MPC]:
            out[DO_MPC].update({
                "models_built": len(self.setup_s),
                "setup_s_median": float(np.median(self.setup_s)),
                "setup_s_total": float(np.sum(self.setup_s)),
                "ipopt_wall_median_ms": float(np.nanmedian(self.solver_s) * 1e3),
            })
        return out


def _summary(seconds: list[float], costs: list[float], default_ms: float) -> dict[str, float]:
    """Median / p95 (ms), mean J, violation fraction and median over ours (default kernel)."""
    t = np.array(seconds) * 1e3
    j = np.array(costs)
    return {
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "mean_cost": float(np.mean(j)),
        "violation_fraction": float(np.mean(j >= MPCConfig().infeasible_cost)),
        "over_default": float(np.median(t) / default_ms),
    }


def step_split(mpc: PercentileMPC, states: list, passes: int) -> np.ndarray:
    """``(n_states, 2)`` ms: each state's default step split into its compiled call
    (:func:`~nmpc_gap.arena.numba_kernels.step_choose`, numba's argument unboxing included)
    and the rest (the generator's draw, input checks, set-up and the record). The parts are
    the calls :meth:`PercentileMPC.solve` makes, timed one by one in the same sequence and
    with the same draws (each state's median over ``passes``)."""
    kernel = step_kernel()
    assert kernel is not None
    clock = time.perf_counter
    cert, fill = mpc.certificate, mpc.config.infeasible_cost
    per_pass = []
    for _ in range(passes):
        parts = []
        for i, (scene, state, positions) in enumerate(states):
            g = np.random.default_rng(i)
            t0 = clock()
            compiled = mpc.compiled_steps()[0]
            assert compiled is not None
            pose, args = compiled.arguments(state, scene, positions, None, as_generator(g))
            t1 = clock()
            best = kernel(*args)
            t2 = clock()
            res = result_at(args[1], args[12], best)
            feasible = res.cost < fill
            MPCSolution.of_step(res.x, args[13], res.cost, feasible, res, cert)
            t3 = clock()
            parts.append((t2 - t1, (t1 - t0) + (t3 - t2)))
        per_pass.append(parts)
    return np.median(np.array(per_pass), axis=0) * 1e3


def run(*, quick: bool = False, n_episodes: int = 5, seed: int = 0) -> dict[str, Any]:
    """Time the percentile MPC (numpy / numba), an IPOPT NMPC and the peers on the same
    closed-loop states; then the batched robots (:func:`nmpc_gap.bench.batched.run`)."""
    from nmpc_gap.calibration.nlp import IpoptSettings, get_refiner

    states = closed_loop_states(1 if quick else n_episodes, seed, 60 if quick else 400)
    kernels = ["numpy"] + (["numba"] if numba_kernels() is not None else [])
    default = kernels[-1]  # kernel="auto": numba when installed
    mpcs = {k: PercentileMPC(PROBLEM, kernel=k) for k in kernels}
    mpcs[LINE_OF_SIGHT] = PercentileMPC(MPCConfig(), kernel=default)  # the package default
    for m in mpcs.values():  # compile / warm caches outside the timing
        m.solve(states[0][1], states[0][0], states[0][2], rng=0)
    generic: dict[Any, Any] = {}  # one SamplingMPC per scene, built outside the timing
    for scene, _, _ in states:
        if scene not in generic:
            generic[scene] = waypoint_sampling_mpc(scene, PROBLEM)
    generic[states[0][0]].solve(states[0][1], rng=0, params={"others": states[0][2]})
    rows = [*kernels, LINE_OF_SIGHT, GENERIC]
    times: dict[str, list[float]] = {k: [] for k in rows}
    costs: dict[str, list[float]] = {k: [] for k in rows}
    identical = generic_identical = True
    ipopt_t: list[float] = []
    ipopt_cost: list[float] = []
    ipopt_ok: list[bool] = []
    settings = IpoptSettings(max_iter=100)
    others = _Peers(settings, seed)
    warm: np.ndarray | None = None
    prev_scene = None
    clock = time.perf_counter
    # each controller over all states in turn (its steady state, as in a closed loop), the
    # same generator seed per state: identical samples for the kernels. A pass of ours over
    # the states lasts well under a second, so a burst of the machine's noise can move its
    # median: PASSES passes, each state's time the median of its passes (the same answers)
    last: dict[str, list[np.ndarray]] = {k: [] for k in rows}
    passes = 1 if quick else PASSES
    for k in rows:
        per_pass = []
        for r in range(passes):
            seconds = []
            for i, (scene, state, positions) in enumerate(states):
                g = np.random.default_rng(i)  # made outside the timed call
                if k == GENERIC:
                    t0 = clock()
                    sol = generic[scene].solve(state, rng=g, params={"others": positions})
                else:
                    t0 = clock()
                    sol = mpcs[k].solve(state, scene, positions, rng=g)
                seconds.append(clock() - t0)
                if r == 0:
                    costs[k].append(sol.cost)
                    last[k].append(sol.result.costs)
            per_pass.append(seconds)
        times[k] = list(np.median(np.array(per_pass), axis=0))
    split = step_split(mpcs[default], states, passes) if default == "numba" else None
    generic_identical = all(np.array_equal(a, b) for a, b in zip(last[GENERIC], last["numpy"],
                                                                  strict=True))
    if len(kernels) == 2:
        identical = all(np.array_equal(a, b) for a, b in zip(last["numpy"], last["numba"],
                                                             strict=True))
    for i, (scene, state, positions) in enumerate(states):
        ref_costs = last[kernels[0]][i]
        prob = mpcs[kernels[0]].problem(state, scene, positions)
        restart = warm is None or scene is not prev_scene or not prob.space.contains(warm)[0]
        if restart:  # the best percentile sample (the same draw as in the timed solve)
            warm = prob.space.sample(PROBLEM.n_samples, np.random.default_rng(i))[
                np.argmin(ref_costs)]
        # the peers restart from the same point where the IPOPT NMPC does, else warm-start
        # themselves (do-mpc from its previous solution)
        others.step(prob, warm if restart else None)
        t0 = clock()
        nlp = get_refiner(prob, settings)
        r = nlp.refine(prob, warm[None])[0]
        ipopt_t.append(clock() - t0)
        x = r.x if r.x is not None else warm
        ipopt_cost.append(float(prob.cost(x[None])[0]))
        ipopt_ok.append(bool(r.success))
        warm, prev_scene = x, scene
    res: dict[str, Any] = {"n_states": len(states), "kernels": {}, "machine": machine_info(),
                           "passes": passes}
    for k in rows:
        t = np.array(times[k]) * 1e3
        res["kernels"][k] = {
            "median_ms": float(np.median(t)),
            "p95_ms": float(np.percentile(t, 95)),
            "mean_cost": float(np.mean(costs[k])),
        }
    default_ms = res["kernels"][default]["median_ms"]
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
        "over_default": float(np.median(ti) / default_ms),
    }
    res["kernels_identical"] = identical
    res["generic_identical"] = generic_identical
    res["generic_over_numpy"] = (res["kernels"][GENERIC]["median_ms"]
                                 / res["kernels"]["numpy"]["median_ms"])
    res["generic_target"] = GENERIC_TARGET
    res["target_ms"] = TARGET_MS
    res["default_kernel"] = default
    res["violation_fraction"] = {k: float(np.mean(np.array(costs[k])
                                                  >= MPCConfig().infeasible_cost))
                                 for k in rows}
    res["speedup_over_ipopt"] = {}
    for name, k in (("default", default), ("numpy", "numpy")):
        ratio = res["ipopt"]["median_ms"] / res["kernels"][k]["median_ms"]
        res["speedup_over_ipopt"][name] = {"kernel": k, "ratio": float(ratio),
                                           "target": SPEEDUP_TARGETS[name],
                                           "pass": bool(ratio >= SPEEDUP_TARGETS[name])}
    if split is not None:
        kernel, rest = split[:, 0], split[:, 1]
        res["floor"] = {
            "kernel_median_ms": float(np.median(kernel)),
            "rest_median_ms": float(np.median(rest)),
            "parts_median_ms": float(np.median(kernel + rest)),
            "step_median_ms": res["kernels"][default]["median_ms"],
            "rest_over_kernel": float(np.median(rest) / np.median(kernel)),
            "states_rest_within_kernel": float(np.mean(rest <= kernel)),
            "target": FLOOR_TARGET,
            "pass": bool(np.median(rest) <= FLOOR_TARGET * np.median(kernel)),
        }
    res["peers"] = others.results(default_ms)
    res["batched"] = batched.run(quick=quick, seed=seed)
    res["mujoco"] = mujoco_peers(quick=quick, seed=seed)
    return res


def mujoco_peers(*, quick: bool, seed: int) -> dict[str, Any]:
    """The MuJoCo peers' rows (:func:`nmpc_gap.bench.mujoco.closed_loop_peers`), or a note
    when the ``mujoco`` extra is not installed."""
    import importlib.util

    if importlib.util.find_spec("mujoco") is None:
        return {"available": False,
                "note": 'MuJoCo peers skipped: mujoco is not installed (pip install '
                        '"nmpc-gap[mujoco]")'}
    from nmpc_gap.bench.mujoco import closed_loop_peers

    return {"available": True, **closed_loop_peers(quick=quick, seed=seed)}


def report(res: dict[str, Any]) -> str:
    """Markdown summary of :func:`run`."""
    default_ms = res["kernels"][res["default_kernel"]]["median_ms"]
    viol = res["violation_fraction"]
    rows = []
    for k, r in res["kernels"].items():
        name = f"{k} (waypoint_sampling_mpc)" if k == GENERIC else f"percentile MPC, {k}"
        if k == res["default_kernel"]:
            name += " (default)"
        if k == LINE_OF_SIGHT:
            name = (f"percentile MPC, {res['default_kernel']}, line-of-sight rule (the "
                    "package's default problem)")
        rows.append([name, f"{r['median_ms']:.3f}", f"{r['p95_ms']:.3f}",
                     f"{r['mean_cost']:.4f}", f"{viol[k]:.1%}",
                     f"{r['median_ms'] / default_ms:.2f}x",
                     "yes" if r["median_ms"] <= TARGET_MS else "no"])
    ip = res["ipopt"]
    rows.append(["IPOPT NMPC (CasADi, warm start)", f"{ip['median_ms']:.3f}",
                 f"{ip['p95_ms']:.3f}", f"{ip['mean_cost']:.4f}",
                 f"{ip['infeasible_fraction']:.1%}", f"{ip['over_default']:.1f}x", "-"])
    notes = []
    for name, pr in res["peers"].items():
        if not pr["available"]:
            rows.append([name, "-", "-", "-", "-", "-", "-"])
            notes.append(f"{name}: {pr['note']}.")
            continue
        rows.append([name, f"{pr['median_ms']:.3f}", f"{pr['p95_ms']:.3f}",
                     f"{pr['mean_cost']:.4f}", f"{pr['violation_fraction']:.1%}",
                     f"{pr['over_default']:.1f}x", "-"])
        extra = f"{name}: solver success {pr['success_rate']:.1%}"
        if "models_built" in pr:
            extra += (f"; {pr['models_built']} do-mpc model(s) built (one per number of "
                      f"obstacle cells and agents), set-up {pr['setup_s_median'] * 1e3:.0f} ms "
                      f"median, {pr['setup_s_total']:.2f} s in all, not in the step times; "
                      f"IPOPT's own wall time {pr['ipopt_wall_median_ms']:.3f} ms median per "
                      f"step, the rest is do-mpc's step overhead")
        notes.append(extra + ".")
    targets = [[f"ours ({s['kernel']}{', default' if name == 'default' else ''}) vs IPOPT NMPC",
                f"{s['ratio']:.1f}x", f">= {s['target']:g}x", "pass" if s["pass"] else "fail"]
               for name, s in res["speedup_over_ipopt"].items()]
    m = res["machine"]
    return (
        f"MPC step latency on {res['n_states']} closed-loop states (N_p = 300, horizon 5), "
        f"all controllers side by side in one run (medians and ratios of the same run; ours: "
        f"each state's median over {res.get('passes', 1)} passes), on the "
        "paper's problem (eq. NMPC-B: the IPOPT NLPs cannot state the line-of-sight rule, "
        "whose row is the package default's timing on the same states).\n\n"
        + markdown_table(["controller", "median (ms)", "p95 (ms)", "mean J", "violations",
                          "median / ours (default)", "<= 0.2 ms"], rows)
        + "\n\n" + (" ".join(notes) + "\n\n" if notes else "")
        + markdown_table(["speed-up", "ratio of medians", "target", "result"], targets)
        + _floor_report(res.get("floor"))
        + f"\n\nnumpy and numba kernels gave identical costs: {res['kernels_identical']}; the "
        f"generic SamplingMPC of the same problem gave the numpy path's costs: "
        f"{res['generic_identical']}, in {res['generic_over_numpy']:.2f}x its median step time "
        f"(target <= {res['generic_target']}x). "
        f"IPOPT: success {ip['success_rate']:.1%}, infeasible under the exact J "
        f"{ip['infeasible_fraction']:.1%}, lower J than the percentile MPC on "
        f"{ip['better_than_percentile']:.1%} of states, median J difference "
        f"{ip['median_cost_difference']:+.4f} m.\n\n"
        + batched.report(res["batched"])
        + _mujoco_report(res.get("mujoco"))
        + f"\nMachine: {m['cpu']}, {m['cores']} cores, "
        f"Python {m['python']}, numpy {m['numpy']}.\n"
    )


def _mujoco_report(res: dict[str, Any] | None) -> str:
    if res is None:
        return ""
    if not res["available"]:
        return f"\n{res['note']}.\n"
    from nmpc_gap.bench.mujoco import peers_report

    return "\n" + peers_report(res)


def _floor_report(floor: dict[str, Any] | None) -> str:
    if floor is None:
        return ""
    return (
        f"\n\nThe floor: the default step's compiled call (draw transform, feasibility, cost, "
        f"choice and control, numba's argument unboxing included) takes "
        f"{floor['kernel_median_ms'] * 1e3:.1f} us at the median state; the rest of the step "
        f"(the generator's draw, input checks, set-up and the record) "
        f"{floor['rest_median_ms'] * 1e3:.1f} us = {floor['rest_over_kernel']:.2f}x the "
        f"compiled call (target <= {floor['target']:g}x: "
        f"{'pass' if floor['pass'] else 'fail'}; within the compiled call's time on "
        f"{floor['states_rest_within_kernel']:.0%} of the states). The parts are the calls of "
        f"the step timed one by one in sequence: together a median "
        f"{floor['parts_median_ms'] * 1e3:.1f} us, against "
        f"{floor['step_median_ms'] * 1e3:.1f} us for the whole step."
    )
