"""The environment's observations, rewards, termination and ``info`` are, within a stated
tolerance, those it gave before its step and reset were sped up (the fixture
``data/env_reference.npz``, recorded with the earlier implementation on an AVX-512 machine; see
``reference_rollouts.py``).

Tolerances (numpy's SIMD ``sin``/``cos`` round differently in the last bit on AVX-512, AVX2 and
the x86-64-v2 baseline, and the others' feedback law closes the loop):

- float64 (poses, S, h, velocities, rewards): ``RTOL = ATOL = 1e-9``. The rollouts are open loop
  in the controlled robot's actions and episodes last at most 100 steps of a few dozen
  operations; the largest deviation measured between an AVX-512 recording and AVX2 / baseline
  replays is 9e-16 (no growth to speak of), so 1e-9 leaves six orders of magnitude, while any
  change of the dynamics, the others' law, S or h moves these numbers by far more than 1e-9.
- float32 observations: ``RTOL32 = 2**-22`` (two float32 ulp): a 1e-15 change of the float64
  pose may round to the neighbouring float32.
- discrete outcomes (row kind, terminated, truncated, collision kind, goal reached, the types
  ``step`` returns) exactly, except at a *fragile* row: one whose recorded position lies within
  ``ATOL`` of a boundary that decides them (W's edge, an obstacle, a goal: the decision changes
  under a shift of ``ATOL``) or whose distance to the nearest other robot is within ``ATOL`` of
  the collision distance. After such a flip the episode (and the environment's random stream)
  legitimately goes another way, so the case is compared up to that row only; at most
  ``MAX_FLIPS`` per case, and the fixture holds at most ``MAX_FRAGILE`` fragile rows in all.
- the scenes of every reset: same keys and integers, floats within ``RTOL``/``ATOL``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from golden import assert_close, json_differences
from reference_rollouts import CASES, FIXTURE, record

from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.unicycle import COLLISION_DISTANCE

pytestmark = pytest.mark.golden

RTOL = ATOL = 1e-9
RTOL32 = 2.0**-22
MAX_FLIPS = 1
MAX_FRAGILE = 5
DISCRETE = ("kind", "terminated", "truncated", "collision", "reached_goal")
FLOAT32 = ("agent", "others", "obstacles", "goals")
_SHIFTS = ATOL * np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]])


@pytest.fixture(scope="module")
def reference():
    with np.load(FIXTURE) as data:
        return {key: data[key] for key in data.files}


def _case(reference: dict, case: str) -> dict[str, np.ndarray]:
    return {key.split("/", 1)[1]: value for key, value in reference.items()
            if key.startswith(case + "/")}


def fragile_rows(rows: dict[str, np.ndarray]) -> np.ndarray:
    """Bool per row: a shift of the recorded position by ``ATOL`` changes whether it is in W, an
    obstacle or a goal, or its distance to the nearest other robot is within ``ATOL`` of the
    collision distance."""
    episode = np.cumsum(rows["kind"] == 0) - 1
    out = np.abs(rows["min_agent_distance"] - COLLISION_DISTANCE) <= ATOL
    for e, text in enumerate(rows["scenes"]):
        scene = Scene.from_dict(json.loads(str(text)))
        at = episode == e
        p = rows["agent_state"][at, :2]
        shifted = p[:, None, :] + _SHIFTS[None]
        for query in (scene.in_workspace, scene.in_obstacle, scene.in_goal):
            out[at] |= np.any(query(shifted) != query(p)[:, None], axis=1)
    return out


def _first_discrete_difference(got: dict, want: dict) -> int | None:
    n = min(len(got["kind"]), len(want["kind"]))
    types_got = got["type_names"][got["types"][:n]]
    types_want = want["type_names"][want["types"][:n]]
    differ = types_got != types_want
    for key in DISCRETE:
        differ |= got[key][:n] != want[key][:n]
    bad = np.flatnonzero(differ)
    if bad.size:
        return int(bad[0])
    return None if len(got["kind"]) == len(want["kind"]) else n


@pytest.mark.parametrize("case", sorted(CASES))
def test_rollouts_equal_the_recorded_implementation(case, reference):
    got, want = record(case), _case(reference, case)
    assert sorted(got) == sorted(want)
    for key, value in want.items():
        assert got[key].dtype == value.dtype, key
    r = _first_discrete_difference(got, want)
    n = len(want["kind"])
    if r is not None:  # a flip: allowed only where the recorded margin is within the tolerance
        assert r < n and fragile_rows(want)[r], (
            f"{case}: discrete outcomes differ first at row {r} (not a fragile row)")
        n = r + 1
    flips = int(r is not None)
    assert flips <= MAX_FLIPS
    for key, value in want.items():
        if key in ("type_names", "types", "scenes"):
            continue
        rtol = RTOL32 if key in FLOAT32 else RTOL
        g, w = got[key][:n], value[:n]
        if r is not None and key in DISCRETE:  # the flipped row itself may differ
            g, w = g[:r], w[:r]
        assert_close(g, w, rtol=rtol, atol=ATOL, what=f"{case}: {key}")
    scenes = int(np.sum(want["kind"][:n] == 0))
    for i, (a, b) in enumerate(zip(got["scenes"][:scenes], want["scenes"][:scenes],
                                   strict=True)):
        diffs = json_differences(json.loads(str(a)), json.loads(str(b)), rtol=RTOL, atol=ATOL)
        assert not diffs, f"{case}: scene {i}: {diffs[:3]}"
    assert np.all(np.isfinite(got["distance"])) and np.all(np.isfinite(got["reward"]))


def test_the_fixture_has_few_fragile_rows(reference):
    """The exceptions above are bounded: few recorded rows sit within ATOL of a boundary."""
    counts = {case: int(fragile_rows(_case(reference, case)).sum()) for case in CASES}
    assert sum(counts.values()) <= MAX_FRAGILE, counts


def test_fragile_rows_are_found():
    """Positions on either side of an obstacle's decision boundary (its edge plus the arena's
    1e-9 m edge tolerance) by less than ATOL are fragile; one well inside a free cell is not."""
    scene = Scene(obstacles=[(2, 4)], goals=[(0, 0)], agent=(-1.4, 0.0, 0.0))
    low, high = scene.cell_bounds(2, 4)
    points = np.array([[low[0] + 1.5e-9, 0.0], [low[0] + 0.5e-9, 0.0], [low[0] - 0.05, 0.0]])
    rows = {"kind": np.array([0, 1, 1]), "min_agent_distance": np.full(3, np.inf),
            "agent_state": np.column_stack([points, np.zeros(3)]),
            "scenes": np.array([json.dumps(scene.to_dict())])}
    assert fragile_rows(rows).tolist() == [True, True, False]


def test_the_comparison_catches_a_change(reference):
    """A shift of 1e-8 m in one recorded pose fails the comparison."""
    want = _case(reference, "default")["agent_state"]
    with pytest.raises(AssertionError, match="agent_state"):
        assert_close(want + np.where(np.arange(want.size).reshape(want.shape) == 50, 1e-8, 0.0),
                     want, rtol=RTOL, atol=ATOL, what="default: agent_state")


def test_reference_covers_every_way_an_episode_ends(reference):
    """The fixture exercises truncation, goals and all three kinds of collision."""
    collisions = np.concatenate([reference[f"{c}/collision"] for c in CASES])
    assert set(np.unique(collisions).tolist()) == {0, 1, 2, 3}
    assert sum(int(reference[f"{c}/reached_goal"].sum()) for c in CASES) >= 3
    assert sum(int(reference[f"{c}/truncated"].sum()) for c in CASES) >= 10
