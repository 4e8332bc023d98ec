"""Batched robots for ``nmpc-gap bench mpc``: one ``act`` over a vector env's batch vs a loop.

``gymnasium.make_vec("nmpc_gap/UnicycleGrid-v0", num_envs=16, vectorization_mode="sync")`` is
driven for ``steps`` steps by one :meth:`PercentileMPC.act` call per step on the batched
observation and ``info`` (robots whose episode just ended get a zero action: the vector env
resets them on that step and ignores it). The first batches in which every robot is live are
recorded; on each, side by side in the same run, one batched ``act`` is timed against a loop of
16 single-robot ``act`` calls on the same robots (the batch split by
:func:`~nmpc_gap.arena.observations.split_batch` outside the timing), each with its own
controller seeded alike; each batch is timed once (a repeat on the same input would time the
controller's per-state caches). Reported: per-robot median time of both, their ratio (target
>= :data:`BATCH_TARGET`), whether both gave the same controls, and the rollout's robot-steps per
second (act and ``env.step`` together, and each alone) and its episodes and successes.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from nmpc_gap.arena.observations import batch_inputs, split_batch
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC
from nmpc_gap.arena.waypoint_batch import batch_kernel
from nmpc_gap.reporting import markdown_table

__all__ = ["NUM_ENVS", "BATCH_TARGET", "select", "compiled_share", "run", "report"]

NUM_ENVS = 16
BATCH_TARGET = 3.0
"""Target of the loop's per-robot time over the batched call's."""


def select(observation: Mapping[str, Any], info: Mapping[str, Any], index: np.ndarray
           ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The sub-batch of robots ``index`` of a vector env's observation and ``info`` (every
    per-robot array, masks ``"_key"`` included, cut to ``index``; copies)."""
    size = int(np.shape(observation["agent"])[0])
    obs = {k: np.array(v)[index] for k, v in observation.items()}
    sub = {}
    for k, v in info.items():
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == size:
            sub[k] = v[index]
        else:
            sub[k] = v
    return obs, sub


def _rollout(mpc: PercentileMPC, steps: int, seed: int, record: int) -> dict[str, Any]:
    import gymnasium as gym

    from nmpc_gap.envs import UNICYCLE_GRID_ID

    envs = gym.make_vec(UNICYCLE_GRID_ID, num_envs=NUM_ENVS, vectorization_mode="sync")
    clock = time.perf_counter
    try:
        obs, info = envs.reset(seed=seed)
        pending = np.zeros(NUM_ENVS, dtype=bool)  # ended last step: reset (action ignored) now
        everyone = np.arange(NUM_ENVS)
        recorded: list[tuple[dict[str, Any], dict[str, Any]]] = []
        t_act = t_env = 0.0
        episodes = successes = 0
        for _ in range(steps):
            live = np.flatnonzero(~pending)
            if live.size == NUM_ENVS and len(recorded) < record:
                recorded.append(select(obs, info, everyone))
            action = np.zeros((NUM_ENVS, 2))
            t0 = clock()
            if live.size:
                action[live] = mpc.act(*select(obs, info, live)) if live.size < NUM_ENVS \
                    else mpc.act(obs, info)
            t1 = clock()
            obs, _, terminated, truncated, info = envs.step(action)
            t_env += clock() - t1
            t_act += t1 - t0
            done = np.asarray(terminated | truncated)
            reached = np.asarray(info.get("reached_goal", np.zeros(NUM_ENVS, dtype=bool)))
            episodes += int(done.sum())
            successes += int((np.asarray(terminated) & reached & done).sum())
            pending = done
    finally:
        envs.close()
    robot_steps = NUM_ENVS * steps
    return {
        "steps": steps,
        "robot_steps_per_s": robot_steps / (t_act + t_env),
        "act_robot_steps_per_s": robot_steps / t_act,
        "env_robot_steps_per_s": robot_steps / t_env,
        "episodes_ended": episodes,
        "successes": successes,
        "recorded": recorded,
    }


def compiled_share(mpc: PercentileMPC, batches: list) -> np.ndarray | None:
    """Per-robot ms of the batch's compiled call alone
    (:func:`~nmpc_gap.arena.waypoint_batch.batch_kernel`, unthreaded) on each recorded batch,
    its arguments prepared outside the timing; None when the batch does not run compiled. No
    batching can take a robot's step below this: it is each robot's own draw transform,
    feasibility test, cost and choice."""
    step = mpc.compiled_steps()[1]
    clock = time.perf_counter
    out = []
    for i, (obs, info) in enumerate(batches):
        scenes, states, others, vels = batch_inputs(obs, info, NUM_ENVS)
        layouts = step.layouts(scenes)
        if layouts is None:
            return None
        args = step.arguments(states, scenes, others, vels, np.random.default_rng(i), layouts)
        kernel = batch_kernel(False)
        t0 = clock()
        kernel(*args)
        out.append((clock() - t0) * 1e3 / NUM_ENVS)
    return np.array(out) if out else None


def run(*, quick: bool = False, seed: int = 0) -> dict[str, Any]:
    """Time a batched ``act`` against a loop of single calls, and a driven make_vec rollout."""
    steps, record, repeats = (40, 5, 1) if quick else (300, 120, 1)
    roll = _rollout(PercentileMPC(MPCConfig(), rng=seed), steps, seed, record)
    batches = roll.pop("recorded")
    batched = PercentileMPC(MPCConfig(), rng=seed + 1)
    looped = PercentileMPC(MPCConfig(), rng=seed + 1)
    if batches:  # compile (or load) the threaded kernel outside the timing
        PercentileMPC(MPCConfig(), rng=0, batch_parallel=True).act(*batches[0])
    threaded = PercentileMPC(MPCConfig(), rng=seed + 1, batch_parallel=True)
    clock = time.perf_counter
    t_batch: list[float] = []
    t_loop: list[float] = []
    t_threads: list[float] = []
    same = True
    for i, (obs, info) in enumerate(batches):
        singles = split_batch(obs, info, NUM_ENVS)
        for r in range(repeats):
            order = (0, 1, 2) if (i + r) % 2 == 0 else (2, 1, 0)  # alternate who goes first
            for which in order:
                t0 = clock()
                if which == 0:
                    a_batch = batched.act(obs, info)
                    t_batch.append(clock() - t0)
                elif which == 1:
                    a_loop = np.array([looped.act(o, f) for o, f in singles])
                    t_loop.append(clock() - t0)
                else:
                    a_threads = threaded.act(obs, info)
                    t_threads.append(clock() - t0)
            same &= bool(np.array_equal(a_batch, a_loop) and np.array_equal(a_threads, a_loop))
    compiled = compiled_share(batched, batches)
    tb = np.array(t_batch) * 1e3 / NUM_ENVS
    tl = np.array(t_loop) * 1e3 / NUM_ENVS
    tt = np.array(t_threads) * 1e3 / NUM_ENVS
    return {
        "threads_per_robot_ms": float(np.median(tt)),
        "threads_ratio": float(np.median(tl) / np.median(tt)),
        "num_envs": NUM_ENVS,
        "n_batches": len(batches),
        "repeats": repeats,
        "batched_per_robot_ms": float(np.median(tb)),
        "loop_per_robot_ms": float(np.median(tl)),
        "batched_p95_per_robot_ms": float(np.percentile(tb, 95)) if tb.size else float("nan"),
        "loop_p95_per_robot_ms": float(np.percentile(tl, 95)) if tl.size else float("nan"),
        "ratio": float(np.median(tl) / np.median(tb)),
        "target": BATCH_TARGET,
        "same_controls": same,
        "rollout": roll,
        **({} if compiled is None else {
            "compiled_per_robot_ms": float(np.median(compiled)),
            "bound": float(np.median(tl) / np.median(compiled)),
        }),
    }


def report(res: dict[str, Any]) -> str:
    """Markdown of :func:`run`."""
    ok = "pass" if res["ratio"] >= res["target"] else "fail"
    rows = [
        [f"one act() on the batch of {res['num_envs']}", f"{res['batched_per_robot_ms']:.3f}",
         f"{res['batched_p95_per_robot_ms']:.3f}"],
        [f"loop of {res['num_envs']} single act()", f"{res['loop_per_robot_ms']:.3f}",
         f"{res['loop_p95_per_robot_ms']:.3f}"],
    ]
    if "threads_per_robot_ms" in res:
        rows.insert(1, ["one act() on the batch, batch_parallel=True (numba's threads)",
                        f"{res['threads_per_robot_ms']:.3f}", "-"])
    ro = res["rollout"]
    return (
        f"Batched robots: {res['n_batches']} recorded batched observations of a "
        f"make_vec({res['num_envs']}) rollout, each timed {res['repeats']}x.\n\n"
        + markdown_table(["controller", "per-robot median (ms)", "per-robot p95 (ms)"], rows)
        + f"\n\nLoop over batched: {res['ratio']:.2f}x per robot (target >= {res['target']:g}x:"
        f" {ok}); over the threaded batch: {res.get('threads_ratio', float('nan')):.2f}x; same "
        f"controls from all (same seed): {res['same_controls']}.\n\n"
        + (f"The batch's compiled call alone (each robot's own draw transform, feasibility, "
           f"cost and choice) takes {res['compiled_per_robot_ms']:.3f} ms per robot: no "
           f"batching without threads can make the loop more than {res['bound']:.2f}x slower "
           f"than the batch on this machine.\n\n" if "bound" in res else "")
        + f"make_vec rollout of {res['num_envs']} envs for {ro['steps']} steps driven by the "
        f"batched act: {ro['robot_steps_per_s']:.0f} robot-steps/s (act alone "
        f"{ro['act_robot_steps_per_s']:.0f}/s, env.step alone {ro['env_robot_steps_per_s']:.0f}"
        f"/s); {ro['episodes_ended']} episodes ended, {ro['successes']} reached a goal.\n"
    )
