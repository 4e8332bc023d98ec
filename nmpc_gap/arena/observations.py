"""The arena seen through the Gymnasium environment's observation (gymnasium is not imported).

An observation of ``nmpc_gap/UnicycleGrid-v0`` is a dict with ``agent`` (3,), ``others``
(m, 3), ``obstacles`` and ``goals`` (rows, cols) 0/1 masks; a vector env's
(``gymnasium.make_vec(..., vectorization_mode="sync")``) has the same keys with a leading batch
axis, and its ``info`` holds one array per key (an object array for scenes) with a bool mask
``"_key"`` of the sub-environments that set it. :func:`scene_from_observation` rebuilds the
grid scene from the masks (cached per layout, so a step pays one dictionary look-up) and
:func:`split_batch` cuts a batched observation and ``info`` into per-robot ones.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np

from nmpc_gap.arena.scene import Scene

__all__ = ["observation_batch_size", "scene_from_observation", "split_batch", "batch_inputs",
           "info_column"]

NEEDS = ("act needs the environment's observation: a dict with keys 'agent', 'others', "
         "'obstacles' and 'goals' (info, optional, may add 'scene' and the exact state)")


@functools.lru_cache(maxsize=256)
def _scene_cached(obstacles: bytes, goals: bytes, shape: tuple[int, int]) -> Scene:
    def cells(mask: bytes) -> tuple[tuple[int, int], ...]:
        r, c = np.nonzero(np.frombuffer(mask, dtype=bool).reshape(shape))
        return tuple(zip(r.tolist(), c.tolist(), strict=True))

    return Scene(obstacles=cells(obstacles), goals=cells(goals), agent=(0.0, 0.0, 0.0),
                 grid_shape=shape)


def _mask(observation: Mapping[str, Any], key: str) -> np.ndarray:
    m = np.asarray(observation[key])
    if m.ndim != 2:
        raise ValueError(f"observation[{key!r}] must be a (rows, cols) mask, got shape {m.shape}")
    return m != 0


def scene_from_observation(observation: Mapping[str, Any]) -> Scene:
    """The grid :class:`Scene` (obstacle and goal cells) of one observation's masks.

    Its agents are placeholders: plan with the observation's poses. Cached per layout. Exact for
    the paper's grid scenes; a general scene (other workspace, shapes) is not in the masks but
    only rasterised into them, so use the environment's ``info["scene"]`` there.
    """
    try:
        obstacles, goals = _mask(observation, "obstacles"), _mask(observation, "goals")
    except (KeyError, TypeError, IndexError):
        raise ValueError(NEEDS) from None
    if goals.shape != obstacles.shape:
        raise ValueError(f"observation masks must have one shape, got obstacles "
                         f"{obstacles.shape} and goals {goals.shape}")
    return _scene_cached(obstacles.tobytes(), goals.tobytes(), obstacles.shape)


def observation_batch_size(observation: Mapping[str, Any]) -> int | None:
    """The batch size of a vector env's observation (``agent`` of shape (B, 3)), None for one
    robot's (``agent`` of shape (3,))."""
    try:
        agent = np.shape(observation["agent"])
    except (KeyError, TypeError, IndexError):
        raise ValueError(NEEDS) from None
    if agent == (3,):
        return None
    if len(agent) == 2 and agent[1] == 3:
        return agent[0]
    raise ValueError(f"observation['agent'] must be a pose (3,) or a batch of poses (B, 3), got "
                     f"shape {agent}")


def info_column(info: Mapping[str, Any], key: str, size: int) -> tuple[Any, np.ndarray]:
    """``(values, present)`` of a vector env's ``info[key]``: ``present[i]`` where robot ``i``
    has the key (its ``"_key"`` mask, if any, is True); nothing present unless ``info[key]``
    has one entry per robot."""
    v = info.get(key)
    if v is None or np.ndim(v) < 1 or len(v) != size:
        return None, np.zeros(size, dtype=bool)
    mask = info.get(f"_{key}")
    return v, np.ones(size, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)


def split_batch(
    observation: Mapping[str, Any], info: Mapping[str, Any] | None, size: int
) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """Per-robot ``(observation, info)`` pairs of a batched observation and vector-env ``info``
    (a key is kept for robot ``i`` where :func:`info_column` says it is present)."""
    info = {} if info is None else info
    columns = [(k, *info_column(info, k, size)) for k in info if not k.startswith("_")]
    out = []
    for i in range(size):
        obs_i = {k: v[i] for k, v in observation.items()}
        out.append((obs_i, {k: v[i] for k, v, present in columns if present[i]}))
    return out


def batch_inputs(
    observation: Mapping[str, Any], info: Mapping[str, Any] | None, size: int
) -> tuple[list[Any], np.ndarray, list[Any], list[Any]]:
    """``(scenes, states (B, 3), others, others_velocity)`` of a vector env's batch: what
    :func:`split_batch` then ``PercentileMPC.planning_state`` give robot by robot (the exact
    ``info`` state where its mask is set, else the observation; the scene from ``info`` or
    the robot's masks), gathered per key instead of per robot."""
    info = {} if info is None else info

    def column(key: str) -> tuple[Any, np.ndarray]:
        return info_column(info, key, size)

    try:
        agent, others = observation["agent"], observation["others"]
    except (KeyError, TypeError):
        raise ValueError(NEEDS) from None
    exact, has = column("agent_state")
    states = np.array(agent, dtype=float).reshape(size, 3)
    if has.any():
        states[has] = np.asarray(exact, dtype=float)[has]
    o_exact, o_has = column("others_state")
    other_rows = [o_exact[i] if o_has[i] else others[i] for i in range(size)]
    sc, sc_has = column("scene")
    scenes = [sc[i] if sc_has[i] else
              scene_from_observation({k: v[i] for k, v in observation.items()})
              for i in range(size)]
    vel, vel_has = column("others_velocity")
    vels = [vel[i] if vel_has[i] else None for i in range(size)]
    return scenes, states, other_rows, vels
