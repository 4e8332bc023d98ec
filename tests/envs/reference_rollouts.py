"""Seeded rollouts of ``nmpc_gap/UnicycleGrid-v0`` recorded number for number.

``tests/envs/data/env_reference.npz`` holds what :func:`record` returned for every case of
:data:`CASES` with the environment *before* its step and reset were sped up (issue 16);
``test_env_reference.py`` records the same rollouts with the current code and compares them
exactly. Regenerate only when the environment's behaviour is meant to change::

    python tests/envs/reference_rollouts.py
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

import gymnasium as gym
import numpy as np

import nmpc_gap.envs  # noqa: F401  (registers the environment)
from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.shape_scenes import ShapeSceneDistribution

FIXTURE = pathlib.Path(__file__).parent / "data" / "env_reference.npz"
SEEDS = (0, 1, 2, 3)
N_STEPS = 300
COLLISIONS = (None, "workspace", "obstacle", "agent")

# the scene of the environment tests: robots pressed against obstacle edges (start-cell repair)
_OBSTACLES = ((2, 4), (0, 6), (0, 7), (4, 0), (4, 1), (1, 0), (3, 6), (4, 4))
_GOALS = ((2, 2), (0, 3), (4, 7))
_EDGE_OTHERS = tuple((0.0, y, h) for y in (-0.2, 0.0, 0.2) for h in (0.0, 0.3, 5.9)) + (
    (0.0, -0.24, 0.0), (0.0, 0.24, 0.0), (-0.4, 0.3, 3.1), (0.4 + 1e-4, -0.1, 3.0))
EDGE_SCENE = Scene(obstacles=_OBSTACLES, goals=_GOALS, agent=(-1.4, 0.0, 0.0),
                   others=_EDGE_OTHERS)

CASES: dict[str, dict[str, Any]] = {
    "default": {"kwargs": {}, "sticky": False},
    "default_sticky": {"kwargs": {}, "sticky": True},
    "crowd": {"kwargs": {"n_others": 3, "others_gain": 3.0, "others_max_speed": 0.2,
                         "min_separation": 0.18}, "sticky": True},
    "no_others": {"kwargs": {"n_others": 0}, "sticky": True},
    "static": {"kwargs": {"n_others": 2, "others_motion": "static"}, "sticky": True},
    "long_dt": {"kwargs": {"n_others": 2, "dt": 0.1, "n_obstacles": 12}, "sticky": True},
    "edge_scene": {"kwargs": {"n_others": len(_EDGE_OTHERS), "others_max_speed": 0.2,
                              "others_gain": 3.0}, "sticky": True, "scene": EDGE_SCENE},
    "general": {"kwargs": {"scene_distribution": ShapeSceneDistribution(
        workspace=((-2.0, -1.0), (2.0, 1.0)), n_others=2)}, "sticky": True},
}
"""Environment arguments; ``sticky`` actions keep a random action for ~10 steps (so episodes
reach obstacles, goals and the border); ``scene`` resets every episode to that scene."""


def _actions(seed: int, sticky: bool) -> np.ndarray:
    """Random actions up to 1.5x the bounds of U (so clipping is exercised), float32."""
    rng = np.random.default_rng(1000 + seed)
    high = np.array([0.3, 1.5 * np.pi])
    draws = rng.uniform(-high, high, size=(N_STEPS, 2)).astype(np.float32)
    if not sticky:
        return draws
    keep = rng.random(N_STEPS) < 0.9
    keep[0] = False
    index = np.maximum.accumulate(np.where(keep, 0, np.arange(N_STEPS)))
    return draws[index]


def _types(obs: dict, reward: Any, term: Any, trunc: Any, info: dict) -> str:
    """Type (and dtype / shape of arrays) of everything ``step`` returned, as one string."""
    def name(v: Any) -> str:
        if isinstance(v, np.ndarray):
            return f"ndarray[{v.dtype},{v.shape},{v.flags.writeable}]"
        return type(v).__name__

    parts = [f"obs.{k}={name(obs[k])}" for k in sorted(obs)]
    parts += [f"reward={name(reward)}", f"terminated={name(term)}", f"truncated={name(trunc)}"]
    parts += [f"info.{k}={name(info[k])}" for k in info]  # in the order info lists them
    return ";".join(parts)


def record(case: str) -> dict[str, np.ndarray]:
    """Every reset and step of ``case`` for each seed of :data:`SEEDS`, as flat arrays.

    Episodes are truncated at 100 steps (so truncation and repeated resets are covered); after
    an episode ends the next reset continues the environment's random stream.
    """
    spec = CASES[case]
    env = gym.make("nmpc_gap/UnicycleGrid-v0", max_episode_steps=100, **spec["kwargs"])
    options = {"scene": spec["scene"]} if "scene" in spec else None
    rows: dict[str, list[Any]] = {k: [] for k in (
        "kind", "agent", "others", "obstacles", "goals", "reward", "terminated", "truncated",
        "distance", "barrier", "others_velocity", "collision", "reached_goal",
        "min_agent_distance", "agent_state", "others_state")}
    scenes: list[str] = []
    types: list[str] = []

    def add(kind: int, obs: dict, reward: float, term: bool, trunc: bool, info: dict) -> None:
        rows["kind"].append(kind)
        for key in ("agent", "others", "obstacles", "goals"):
            rows[key].append(obs[key])
        rows["reward"].append(reward)
        rows["terminated"].append(term)
        rows["truncated"].append(trunc)
        for key in ("distance", "barrier", "others_velocity", "reached_goal",
                    "min_agent_distance", "agent_state", "others_state"):
            rows[key].append(info[key])
        rows["collision"].append(COLLISIONS.index(info["collision"]))
        types.append(_types(obs, reward, term, trunc, info))

    for seed in SEEDS:
        actions = _actions(seed, spec["sticky"])
        obs, info = env.reset(seed=seed, options=options)
        scenes.append(json.dumps(info["scene"].to_dict(), sort_keys=True))
        add(0, obs, 0.0, False, False, info)
        for action in actions:
            obs, reward, term, trunc, info = env.step(action)
            add(1, obs, reward, term, trunc, info)
            if term or trunc:
                obs, info = env.reset(options=options)
                scenes.append(json.dumps(info["scene"].to_dict(), sort_keys=True))
                add(0, obs, 0.0, False, False, info)
    env.close()
    out = {}
    for key, values in rows.items():
        arr = np.array(values)
        if arr.dtype == object:
            raise TypeError(f"{key} does not stack")
        out[key] = arr
    out["type_names"], out["types"] = np.unique(np.array(types), return_inverse=True)
    out["scenes"] = np.array(scenes)
    return out


def write_fixture(path: pathlib.Path = FIXTURE) -> None:
    """Record every case into ``path`` (``case/field`` keys)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"{case}/{key}": value for case in CASES for key, value in record(case).items()}
    np.savez_compressed(path, **arrays)


if __name__ == "__main__":
    write_fixture()
    print(f"wrote {FIXTURE}")
