"""``nmpc-gap bench env``: ``nmpc_gap/UnicycleGrid-v0``'s step and reset against CartPole-v1.

Both environments are built by :func:`gymnasium.make` (the same wrappers: ``TimeLimit``,
``OrderEnforcing``, ``PassiveEnvChecker``) and timed side by side in one run, interleaved in
blocks of 100 calls so that a change of the machine's load hits both alike: ``env.step`` with
actions drawn beforehand from each action space (an episode that ends is reset outside the
timing) and ``env.reset()`` (ours draws a new scene and builds its distance field ``S`` each
time). Reported: median and p95 per call in microseconds, the ratio of the medians, and the
targets of issue 16 (step <= :data:`STEP_RATIO_TARGET` x CartPole's, reset <=
:data:`RESET_TARGET_US` us).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from nmpc_gap.bench.timing import machine_info
from nmpc_gap.reporting import markdown_table

STEP_RATIO_TARGET = 5.0
"""Target: our median step over CartPole-v1's median step."""
RESET_TARGET_US = 1000.0
"""Target: our median reset, microseconds."""
OURS = "nmpc_gap/UnicycleGrid-v0"
CARTPOLE = "CartPole-v1"
_BLOCK = 100


def _timed_steps(env: Any, actions: list[Any], out: list[float]) -> None:
    clock = time.perf_counter
    for action in actions:
        t0 = clock()
        _, _, terminated, truncated, _ = env.step(action)
        out.append(clock() - t0)
        if terminated or truncated:
            env.reset()


def _timed_resets(env: Any, n: int, out: list[float]) -> None:
    clock = time.perf_counter
    for _ in range(n):
        t0 = clock()
        env.reset()
        out.append(clock() - t0)


def _summary(seconds: list[float]) -> dict[str, float]:
    us = np.array(seconds) * 1e6
    return {"median_us": float(np.median(us)), "p95_us": float(np.percentile(us, 95)),
            "n": int(us.size)}


def run(*, quick: bool = False, seed: int = 0) -> dict[str, Any]:
    """Time ``step`` and ``reset`` of our environment and CartPole-v1, interleaved."""
    import gymnasium as gym

    import nmpc_gap.envs  # noqa: F401  (registers the environment)

    n_steps, n_resets = (1000, 100) if quick else (20_000, 1000)
    envs = {OURS: gym.make(OURS), CARTPOLE: gym.make(CARTPOLE)}
    actions = {}
    for name, env in envs.items():
        env.reset(seed=seed)
        env.action_space.seed(seed)
        actions[name] = [env.action_space.sample() for _ in range(n_steps)]
        _timed_steps(env, actions[name][:_BLOCK], [])  # warm up (compiled kernels, caches)
        _timed_resets(env, 5, [])
    steps: dict[str, list[float]] = {name: [] for name in envs}
    resets: dict[str, list[float]] = {name: [] for name in envs}
    for start in range(0, n_steps, _BLOCK):
        for name, env in envs.items():
            _timed_steps(env, actions[name][start:start + _BLOCK], steps[name])
    for start in range(0, n_resets, _BLOCK // 10):
        for name, env in envs.items():
            _timed_resets(env, min(_BLOCK // 10, n_resets - start), resets[name])
    for env in envs.values():
        env.close()
    out: dict[str, Any] = {
        "environments": {name: {"step": _summary(steps[name]), "reset": _summary(resets[name])}
                         for name in envs},
        "quick": quick,
        "seed": seed,
        "machine": machine_info(),
    }
    ours, cart = out["environments"][OURS], out["environments"][CARTPOLE]
    step_ratio = ours["step"]["median_us"] / cart["step"]["median_us"]
    out["step_ratio"] = step_ratio
    out["reset_ratio"] = ours["reset"]["median_us"] / cart["reset"]["median_us"]
    out["targets"] = {
        "step": {"value": step_ratio, "target": STEP_RATIO_TARGET,
                 "pass": step_ratio <= STEP_RATIO_TARGET},
        "reset": {"value": ours["reset"]["median_us"], "target": RESET_TARGET_US,
                  "pass": ours["reset"]["median_us"] <= RESET_TARGET_US},
    }
    return out


def report(res: dict[str, Any]) -> str:
    """Markdown summary of :func:`run`."""
    rows = []
    for name, r in res["environments"].items():
        rows.append([name, f"{r['step']['median_us']:.1f}", f"{r['step']['p95_us']:.1f}",
                     f"{r['reset']['median_us']:.1f}", f"{r['reset']['p95_us']:.1f}"])
    t = res["targets"]
    targets = [
        ["step: ours / CartPole-v1 (medians)", f"{t['step']['value']:.2f}x",
         f"<= {t['step']['target']:g}x", "pass" if t["step"]["pass"] else "fail"],
        ["reset: ours (median)", f"{t['reset']['value']:.0f} us",
         f"<= {t['reset']['target']:g} us", "pass" if t["reset"]["pass"] else "fail"],
    ]
    m = res["machine"]
    n_steps = res["environments"][OURS]["step"]["n"]
    n_resets = res["environments"][OURS]["reset"]["n"]
    return (
        f"Environment step and reset, `gymnasium.make` of both, side by side in one run "
        f"({n_steps} random-action steps and {n_resets} resets each, interleaved in blocks; "
        "microseconds per call).\n\n"
        + markdown_table(["environment", "step median", "step p95", "reset median",
                          "reset p95"], rows)
        + f"\n\nRatio of the medians, ours / CartPole-v1: step {res['step_ratio']:.2f}x, "
        f"reset {res['reset_ratio']:.0f}x (ours draws a scene and builds its distance field "
        "on every reset).\n\n"
        + markdown_table(["target (issue 16)", "measured", "target", "result"], targets)
        + f"\n\nMachine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, "
        f"numpy {m['numpy']}, {m['platform']}.\n"
    )
