"""The environment's observations, rewards, termination and ``info`` are, number for number, those
it gave before its step and reset were sped up (the fixture ``data/env_reference.npz``, recorded
with the earlier implementation; see ``reference_rollouts.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from reference_rollouts import CASES, FIXTURE, record


@pytest.fixture(scope="module")
def reference():
    with np.load(FIXTURE) as data:
        return {key: data[key] for key in data.files}


@pytest.mark.parametrize("case", sorted(CASES))
def test_rollouts_equal_the_recorded_implementation(case, reference):
    got = record(case)
    expected = {key.split("/", 1)[1]: value for key, value in reference.items()
                if key.startswith(case + "/")}
    assert sorted(got) == sorted(expected)
    for key, value in expected.items():
        assert got[key].dtype == value.dtype, key
        assert got[key].shape == value.shape, key
        # bit for bit (array_equal treats equal infinities as equal; no NaN is recorded)
        assert np.array_equal(got[key], value), (
            f"{case}: {key} differs first at row "
            f"{int(np.flatnonzero(np.any((got[key] != value).reshape(len(value), -1), 1))[0])}")
    assert np.all(np.isfinite(got["distance"])) and np.all(np.isfinite(got["reward"]))


def test_reference_covers_every_way_an_episode_ends(reference):
    """The fixture exercises truncation, goals and all three kinds of collision."""
    collisions = np.concatenate([reference[f"{c}/collision"] for c in CASES])
    assert set(np.unique(collisions).tolist()) == {0, 1, 2, 3}
    assert sum(int(reference[f"{c}/reached_goal"].sum()) for c in CASES) >= 3
    assert sum(int(reference[f"{c}/truncated"].sum()) for c in CASES) >= 10
