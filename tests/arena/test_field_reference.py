"""The grid distance field is, within a stated tolerance, what it was before its compiled build was
sped up (the fixture ``data/field_reference.npz``, recorded with the earlier build; see
``field_reference.py``), and the compiled obstacle fill picks scipy's nearest node.

Tolerance: a field value is a shortest-path sum of at most a few hundred lattice-edge lengths
(each a correctly rounded constant), bilinear fills and a maximum, so another summation order
or CPU moves it by at most ~1e-13 relative; every node must agree within ``RTOL = 1e-12`` and
``ATOL = 1e-12`` (m). The sketches (integer-weighted dot products) must agree within what that
node tolerance allows plus the dot products' own rounding (``gamma_n = n eps / (1 - n eps)`` of
``sum |w_i v_i|``, for any summation order, both sides): a node changed by more than that
fails one of the 8 (a random node by ~1e-7 m: all 8 weights would have to be
below ~40 of 1000). Masks (obstacles, goals, reachable) exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from field_reference import CONFIGS, N_FULL, record, sketch, weights
from golden import assert_close

from nmpc_gap.arena.distance_field import DistanceField, _fill_obstacles
from nmpc_gap.arena.lattice_graph import lattice_geometry

pytestmark = pytest.mark.golden

RTOL = ATOL = 1e-12


def sketch_bad(got: np.ndarray, want: np.ndarray, scale: np.ndarray, n: int) -> np.ndarray:
    """Bool ``(fields, SKETCHES)``: sketches further apart than the node tolerance and the
    rounding of both dot products allow (``scale`` the recorded ``sum |w_i v_i|``)."""
    gamma = n * np.finfo(float).eps / (1 - n * np.finfo(float).eps)
    allowed = (RTOL + 2 * gamma) * scale + ATOL * np.abs(weights(n)).sum(axis=1)
    return ~(np.abs(got - want) <= allowed)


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
        if key.endswith("/sketch"):
            n = int(np.prod(reference[key[:-len("sketch")] + "reachable"].shape[1:]))
            bad = np.flatnonzero(np.any(sketch_bad(got[key], expected,
                                                   reference[key[:-len("sketch")] + "scale"],
                                                   n), axis=1))
            assert bad.size == 0, f"{key}: {bad.size} fields differ, first mask {bad[:1]}"
        elif key.endswith("/scale"):
            n = int(np.prod(reference[key[:-len("scale")] + "reachable"].shape[1:]))
            gamma = n * np.finfo(float).eps / (1 - n * np.finfo(float).eps)
            assert_close(got[key], expected, rtol=RTOL + 2 * gamma, atol=ATOL * 1000 * n,
                         what=key)
        else:  # masks exactly, full values and the unreachable constant within the tolerance
            assert_close(got[key], expected, rtol=RTOL, atol=ATOL, what=key)


def test_a_sketch_catches_one_changed_node(reference):
    """A single node moved by 1e-7 m fails the sketch comparison, wherever it is."""
    values = reference["5x8/k8_r4/values"][0]
    want, scale = sketch(values)
    rng = np.random.default_rng(3)
    for node in rng.choice(values.size, 50, replace=False):
        changed = values.copy().ravel()
        changed[node] += 1e-7
        got, _ = sketch(changed)
        assert sketch_bad(got[None], want[None], scale[None], values.size).any(), node
    assert not sketch_bad(sketch(values * (1 + 1e-14))[0][None], want[None], scale[None],
                          values.size).any()


def test_reference_covers_squeezes_unreachable_goals_and_every_config(reference):
    """The fixture's masks have squeeze corners (obstacles touching at a corner) and free nodes
    with no path to a goal; every config is recorded."""
    obstacles = reference["5x8/obstacles"]
    assert obstacles.shape[0] > 200 and reference["5x8/k8_r4/values"].shape[0] == N_FULL
    for k, r in CONFIGS:
        assert f"4x6/k{k}_r{r}/sketch" in reference and f"7x9/k{k}_r{r}/sketch" in reference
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
