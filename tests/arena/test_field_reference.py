"""The grid distance field is, number for number, what it was before its compiled build was sped
up (the fixture ``data/field_reference.npz``, recorded with the earlier build; see
``field_reference.py``), and the compiled obstacle fill picks scipy's nearest node."""

from __future__ import annotations

import numpy as np
import pytest
from field_reference import CONFIGS, N_FULL, record

from nmpc_gap.arena.distance_field import DistanceField, _fill_obstacles
from nmpc_gap.arena.lattice_graph import lattice_geometry


@pytest.fixture(scope="module")
def reference():
    from field_reference import FIXTURE

    with np.load(FIXTURE) as data:
        return {key: data[key] for key in data.files}


@pytest.mark.parametrize("compiled", [None, False])
def test_fields_equal_the_recorded_build(compiled, reference):
    if compiled is None:
        pytest.importorskip("numba")
    got = record(compiled)
    assert sorted(got) == sorted(reference)
    for key, expected in reference.items():
        assert got[key].shape == expected.shape, key
        if key.endswith("/digest"):
            bad = np.flatnonzero(got[key] != expected)
            assert bad.size == 0, f"{key}: {bad.size} fields differ, first mask {bad[:1]}"
        else:
            assert np.array_equal(got[key], expected), key


def test_reference_covers_squeezes_unreachable_goals_and_every_config(reference):
    """The fixture's masks have squeeze corners (obstacles touching at a corner) and free nodes
    with no path to a goal; every config is recorded."""
    obstacles = reference["5x8/obstacles"]
    assert obstacles.shape[0] > 200 and reference["5x8/k8_r4/values"].shape[0] == N_FULL
    for k, r in CONFIGS:
        assert f"4x6/k{k}_r{r}/digest" in reference and f"7x9/k{k}_r{r}/digest" in reference
    fields = [DistanceField._build(obstacles[i], reference["5x8/goals"][i], subdivisions=8,
                                   max_offset=4) for i in range(40)]
    # free nodes with no path to a goal hold the unreachable constant
    assert any(np.any(f.values == f.unreachable_value) for f in fields)
    squeeze = obstacles[0]
    assert squeeze[1, 1] and squeeze[2, 2] and not squeeze[1, 2] and not squeeze[2, 1]


def _random_fill_cases(n: int) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Random blocked masks (pixels, blocks, lines, single free nodes) and samplings."""
    rng = np.random.default_rng(16)
    cases = []
    for t in range(n):
        shape = (int(rng.integers(1, 45)), int(rng.integers(1, 70)))
        kind = t % 3
        if kind == 0:
            blocked = rng.random(shape) < rng.uniform(0.2, 0.99)
        elif kind == 1:  # rectangles, as obstacle cells
            blocked = np.zeros(shape, dtype=bool)
            for _ in range(int(rng.integers(1, 6))):
                r0, c0 = int(rng.integers(0, shape[0])), int(rng.integers(0, shape[1]))
                blocked[r0:r0 + int(rng.integers(1, 12)), c0:c0 + int(rng.integers(1, 12))] = True
        else:  # all blocked but a few nodes
            blocked = np.ones(shape, dtype=bool)
            blocked.flat[rng.integers(0, blocked.size, int(rng.integers(1, 4)))] = False
        if blocked.all():
            continue
        hy, hx = (0.06, 0.05) if t % 2 else tuple(rng.choice([1.0, 0.06, 0.05, 0.3], 2))
        cases.append((blocked, rng.uniform(0.0, 5.0, shape), float(hy), float(hx)))
    return cases


def test_compiled_obstacle_fill_equals_scipy():
    """scipy's feature transform, ties and anisotropic sampling included, bit for bit."""
    kernels = pytest.importorskip("nmpc_gap.arena.field_kernels")
    geo = lattice_geometry(5, 8, 8, 4)
    n_blocked = 0
    for blocked, values, hy, hx in _random_fill_cases(3000):
        want = values.copy()
        _fill_obstacles(want, blocked, type("G", (), {"hy": hy, "hx": hx})())
        got = values.copy()
        assert kernels.fill_obstacles(got, blocked, hy, hx)
        assert np.array_equal(got, want), (blocked.shape, hy, hx)
        n_blocked += int(blocked.sum())
    assert n_blocked > 100_000
    # nothing free: the compiled fill declines and leaves the values alone
    values = np.zeros((geo.ny, geo.nx))
    assert not kernels.fill_obstacles(values, np.ones(values.shape, dtype=bool), geo.hy, geo.hx)
    assert not values.any()


def test_padded_offsets_are_the_csr_edges():
    """Every CSR entry u -> v is one fixed padded offset with its length and pattern."""
    geo = lattice_geometry(5, 8, 8, 4)
    n_off = geo.pad_delta.size
    u = np.repeat(np.arange(geo.nx * geo.ny), np.diff(geo.csr_indptr))
    v = geo.csr_indices
    delta = geo.pad_node[v] - geo.pad_node[u]
    o = np.searchsorted(np.sort(geo.pad_delta), delta)
    order = np.argsort(geo.pad_delta)
    o = order[o]
    assert np.array_equal(geo.pad_delta[o], delta)
    assert np.array_equal(geo.pad_length[o], geo.csr_length)
    assert np.array_equal(geo.pad_pattern[geo.pad_node[u] * n_off + o], geo.csr_pattern)
    # per node, as many padded offsets land on lattice nodes as it has CSR entries
    on_lattice = np.zeros(geo.n_padded, dtype=bool)
    on_lattice[geo.pad_node] = True
    hits = on_lattice[geo.pad_node[:, None] + geo.pad_delta[None, :]].sum(axis=1)
    assert np.array_equal(hits, np.diff(geo.csr_indptr)) and n_off == 48
