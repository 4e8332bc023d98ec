"""Reproducer of the N_p = 300 validation investigation (issue 24, last bullet of "What to build").

Question: ``nmpc-gap calibrate --environments 5000 --samples 200 300 500 --confidence 0.99
--seed 60606`` then ``nmpc-gap validate ... --environments 5000 --seed 70707`` refutes the
N_p = 300 certificate (bound 0.02258 m; 81 validation gaps above it, 74 above 0.0234 m). Does
something couple the percentile (controller) stream to the problem, or is it chance?

What this script computes (start poses, the package defaults, as the CLI runs them):

``records SEED KIND``
    Every environment's gaps, reference value and percentile cost for N_p = 200, 300, 500,
    by :func:`nmpc_gap.calibration.environments.compute_environment` itself (the recorded run).
``law SEED KIND``
    The exact conditional law of each problem's percentile solve, without any controller
    stream: the costs ``J`` on an area-uniform polar grid over the annulus (kept where it lies
    in ``W``) give ``q_j(t) = P_w[J(w) <= J*_j + t]`` for ``w`` uniform on annulus ∩ W, the
    controller's sampling law. Then ``p_j(t) = P[gap_j > t] = (1 - q_j(t))^N_p`` (every one of
    the N_p i.i.d. samples misses the sub-level set) and, given the problems, the count of gaps
    above ``t`` is Poisson-binomial; its pmf is computed exactly by sequential convolution.
``report``
    Recorded count, exact mean / sd and exact one-sided tails for every problem set computed,
    the pooled replication test, and the look-elsewhere figures (beta-binomial).
``variants SEED``
    Paired counts on the validation problems for other derivations of the controller stream
    (other spawn keys, another seed, Philox on the recorded SeedSequence, both kernels).

Run from the repository root, e.g. (each ``records`` / ``law`` takes a few minutes on 2 cores)::

    python reproduction/np300/np300_investigation.py records 70707 validation
    python reproduction/np300/np300_investigation.py law 70707 validation
    python reproduction/np300/np300_investigation.py report

Results go to ``$NP300_OUT`` (default ``/tmp/np300``). The findings are in
``reproduction/np300/README.md``.
"""

from __future__ import annotations

import glob
import os
import sys
import time

import numpy as np

from nmpc_gap.arena.waypoint import PercentileMPC, WaypointProblem
from nmpc_gap.calibration.environments import compute_environment
from nmpc_gap.calibration.spec import SCENE_STREAM, VALIDATION_KEY, make_spec

OUT = os.environ.get("NP300_OUT", "/tmp/np300")
N_PS = (200, 300, 500)
THRESHOLDS = np.array([0.0, 0.005, 0.01, 0.015, 0.02, 0.02258, 0.0234, 0.025, 0.03])
R = 5000


def _spec(seed: int, kind: str, n_samples=N_PS):
    return make_spec(R, list(n_samples), seed=seed, kind=kind, dense_check=0.0)


def _path(what: str, seed: int, kind: str) -> str:
    return os.path.join(OUT, f"{what}_{kind}_{seed}.npz")


def records(seed: int, kind: str) -> None:
    """The recorded run: gaps, reference (search value) and percentile costs per N_p."""
    spec = _spec(seed, kind)
    gap, pc = np.full((R, 3), np.nan), np.full((R, 3), np.nan)
    ref = np.full(R, np.nan)
    for j in range(R):
        r = compute_environment(spec, j)
        if not r["ok"]:
            print("failed", j, r["reason"])
            continue
        gap[j], pc[j], ref[j] = r["gap"], r["percentile_cost"], r["search_value"][0]
    np.savez(_path("records", seed, kind), gap=gap, ref=ref, pc=pc)
    for k, n in enumerate(N_PS):
        print(f"N_p={n}: gaps > 0.0234: {int(np.sum(gap[:, k] > 0.0234))}, "
              f"> 0.02258: {int(np.sum(gap[:, k] > 0.02258))}")


def law(seed: int, kind: str, n_r: int = 250, n_t: int = 800) -> None:
    """``q_j(t)`` on an ``n_r x n_t`` area-uniform polar grid (200 000 points by default)."""
    d = np.load(_path("records", seed, kind))
    spec = _spec(seed, kind)
    c = spec.mpc
    r = np.sqrt(c.r_min**2 + (np.arange(n_r) + 0.5) / n_r * (c.r_max**2 - c.r_min**2))
    th = 2 * np.pi * (np.arange(n_t) + 0.5) / n_t
    off = np.stack([np.outer(r, np.cos(th)).ravel(), np.outer(r, np.sin(th)).ravel()], 1)
    q = np.full((R, THRESHOLDS.size), np.nan)
    t0 = time.perf_counter()
    for j in range(R):
        scene = spec.scene_distribution.sample(spec.generator(j, SCENE_STREAM))
        prob = WaypointProblem(scene, scene.agent, scene.other_positions, c)
        W = off + prob.state[:2]
        inside = np.all((W >= scene.workspace_low) & (W <= scene.workspace_high), axis=1)
        cost = np.sort(prob.cost(W[inside]))
        q[j] = np.searchsorted(cost, d["ref"][j] + THRESHOLDS, side="right") / cost.size
        if j % 1000 == 0:
            print(j, f"{time.perf_counter() - t0:.0f} s", flush=True)
    np.savez(_path("law", seed, kind), q=q, thresholds=THRESHOLDS)


def poisson_binomial_pmf(p: np.ndarray) -> np.ndarray:
    """Exact pmf of a sum of independent Bernoulli(p_j) (sequential convolution, O(n^2))."""
    pmf = np.zeros(p.size + 1)
    pmf[0] = 1.0
    top = 0
    for pj in p[p > 0]:
        top += 1
        pmf[1:top + 1] = pmf[1:top + 1] * (1 - pj) + pmf[:top] * pj
        pmf[0] *= 1 - pj
    return pmf


def report() -> None:
    """Recorded counts against their exact conditional law; replication; look-elsewhere."""
    from scipy import stats

    from nmpc_gap.certify.binomial import clopper_pearson

    rows = []
    for f in sorted(glob.glob(os.path.join(OUT, "law_*.npz"))):
        kind, seed = os.path.basename(f)[4:-4].split("_")
        d, g = np.load(_path("records", int(seed), kind)), np.load(f)
        for t in (0.02258, 0.0234):
            i = int(np.argmin(abs(g["thresholds"] - t)))
            for k, n in enumerate(N_PS):
                p = (1 - g["q"][:, i]) ** n
                pmf = poisson_binomial_pmf(p)
                x = int(np.sum(d["gap"][:, k] > t))
                mu, sd = p.sum(), np.sqrt((p * (1 - p)).sum())
                rows.append((kind, int(seed), t, n, x, mu, sd, pmf[x:].sum(), pmf[:x + 1].sum()))
                print(f"{kind:11s} {seed:>6s} t={t:.5f} N_p={n}: recorded {x:4d}, exact mean "
                      f"{mu:6.1f} sd {sd:5.2f}, z {(x - mu) / sd:+5.2f}, "
                      f"P[X>=x] {pmf[x:].sum():.3g}, P[X<=x] {pmf[:x + 1].sum():.3g}")
    for t in (0.02258, 0.0234):
        sel = [r for r in rows if r[0] == "validation" and r[2] == t and r[3] == 300]
        others = [r for r in sel if r[1] != 70707]
        if others:
            z_o = sum(r[4] - r[5] for r in others) / np.sqrt(sum(r[6] ** 2 for r in others))
            print(f"t={t}: validation seeds other than 70707, N_p=300, pooled z {z_o:+.2f}")
    n = R
    kstar = next(x for x in range(n) if clopper_pearson(n - x, n, 0.95)[1] < 0.99)
    bb = stats.betabinom(n, 34, n - 34 + 1)
    print(f"refutation at R=5000 validation needs >= {kstar} gaps above the bound")
    print(f"honest rank-34-of-5000 certificate: P[refuted] = {bb.sf(kstar - 1):.3g}, "
          f"P[>= 81 above] = {bb.sf(80):.3g}")


def variants(seed: int) -> None:
    """Paired N_p = 300 counts for other derivations of the controller stream."""
    kind, root = "validation", (VALIDATION_KEY,)
    d = np.load(_path("records", seed, kind))
    spec = _spec(seed, kind, (300,))

    def ss(*key, s=seed):
        return np.random.SeedSequence(s, spawn_key=(*root, *key))

    makers = {
        "recorded PCG64(SS(seed, (2^31, j, 3, 300)))":
            lambda j: np.random.default_rng(ss(j, 3, 300)),
        "(2^31, j, 3, 301)": lambda j: np.random.default_rng(ss(j, 3, 301)),
        "(2^31, j, 3, 299)": lambda j: np.random.default_rng(ss(j, 3, 299)),
        "(2^31, j, 4, 300)": lambda j: np.random.default_rng(ss(j, 4, 300)),
        "(2^31, j, 3, 300, 0)": lambda j: np.random.default_rng(ss(j, 3, 300, 0)),
        "seed + 1": lambda j: np.random.default_rng(ss(j, 3, 300, s=seed + 1)),
        "Philox(recorded SS)": lambda j: np.random.Generator(np.random.Philox(ss(j, 3, 300))),
    }
    mpcs = {k: PercentileMPC(config=spec.mpc_config(300), kernel=k) for k in ("numba", "numpy")}
    pc = {k: np.empty(R) for k in [*makers, "recorded, kernel='numpy'"]}
    for j in range(R):
        scene = spec.scene_distribution.sample(spec.generator(j, SCENE_STREAM))
        for name, make in makers.items():
            pc[name][j] = mpcs["numba"].solve(scene.agent, scene, scene.other_positions,
                                              rng=make(j)).cost
        pc["recorded, kernel='numpy'"][j] = mpcs["numpy"].solve(
            scene.agent, scene, scene.other_positions,
            rng=np.random.default_rng(ss(j, 3, 300))).cost
    for name, v in pc.items():
        gap = v - np.minimum(d["ref"], v)
        print(f"{name:45s} > 0.0234: {int(np.sum(gap > 0.0234)):3d}   > 0.02258: "
              f"{int(np.sum(gap > 0.02258)):3d}")


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "records":
        records(int(args[0]), args[1])
    elif cmd == "law":
        law(int(args[0]), args[1])
    elif cmd == "report":
        report()
    elif cmd == "variants":
        variants(int(args[0]))
    else:
        raise SystemExit(f"unknown command {cmd!r}; use records, law, report or variants")
