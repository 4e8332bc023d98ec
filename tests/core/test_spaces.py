import itertools
import math

import numpy as np
import pytest
from scipy import stats

from nmpc_gap import Annulus, Box, Finite, Permutations


def test_box_uniform_and_contains():
    box = Box([-1, 0, 2], [1, 5, 3])
    x = box.sample(20000, np.random.default_rng(0))
    assert x.shape == (20000, 3)
    assert box.contains(x).all()
    for j in range(3):
        u = (x[:, j] - box.low[j]) / (box.high[j] - box.low[j])
        assert stats.kstest(u, "uniform").pvalue > 1e-3
    assert not box.contains([[2.0, 1.0, 2.5]])[0]


def test_box_cube_fast_path_matches_general():
    cube = Box([-2, -2], [2, 2])
    x = cube.sample(5000, np.random.default_rng(1))
    assert cube.contains(x).all()
    assert stats.kstest((x[:, 1] + 2) / 4, "uniform").pvalue > 1e-3


@pytest.mark.parametrize("center", [(0.0, 0.0, 1.0), (1.55, 0.0, 0.0), (-1.5, 1.1, 2.0),
                                    (1.6, -1.2, 0.5)])
def test_unchecked_annulus_is_the_validated_one(center):
    low, high = np.array([-1.6, -1.2]), np.array([1.6, 1.2])
    fast = Annulus.unchecked(np.array(center), 0.05, 0.2, low, high)
    ref = Annulus(center[:2], 0.05, 0.2, bounds=(low, high))
    assert repr(fast) == repr(ref)
    np.testing.assert_array_equal(fast.sample(500, np.random.default_rng(1)),
                                  ref.sample(500, np.random.default_rng(1)))


@pytest.mark.parametrize(
    ("low", "high", "message"),
    [
        ([0, 0], [1, 0], "low must be < high"),
        ([0], [1, 2], "same shape"),
        ([0, np.nan], [1, 1], "finite"),
    ],
)
def test_box_errors(low, high, message):
    with pytest.raises(ValueError, match=message):
        Box(low, high)


def test_annulus_radial_cdf():
    ann = Annulus([0.3, -0.2], 0.05, 0.2)
    x = ann.sample(20000, np.random.default_rng(2))
    r = np.linalg.norm(x - ann.center, axis=1)
    assert ((r >= 0.05 - 1e-12) & (r <= 0.2 + 1e-12)).all()
    # uniform in area: P[R <= r] = (r^2 - r_min^2) / (r_max^2 - r_min^2)
    cdf = lambda t: (np.clip(t, 0.05, 0.2) ** 2 - 0.05**2) / (0.2**2 - 0.05**2)  # noqa: E731
    assert stats.kstest(r, cdf).pvalue > 1e-3
    ang = np.mod(np.arctan2(x[:, 1] + 0.2, x[:, 0] - 0.3), 2 * np.pi) / (2 * np.pi)
    assert stats.kstest(ang, "uniform").pvalue > 1e-3


def test_annulus_intersected_with_box_is_uniform_on_intersection():
    ann = Annulus([1.55, 0.0], 0.05, 0.2, bounds=([-1.6, -1.2], [1.6, 1.2]))
    x = ann.sample(20000, np.random.default_rng(3))
    assert ann.contains(x).all()
    assert (x[:, 0] <= 1.6).all()
    # within the clipped region the radial law is unchanged on the un-clipped half plane
    left = x[x[:, 0] < 1.55]
    r = np.linalg.norm(left - ann.center, axis=1)
    cdf = lambda t: (np.clip(t, 0.05, 0.2) ** 2 - 0.05**2) / (0.2**2 - 0.05**2)  # noqa: E731
    assert stats.kstest(r, cdf).pvalue > 1e-3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (([0, 0], -0.1, 1.0), "r_min must be finite and >= 0"),
        (([0, 0], 0.5, 0.2), "r_min must be <= r_max"),
        (([0, 0, 0], 0.1, 0.2), "center must be"),
        (([0, 0], 0.0, 0.0), "r_max must be finite and > 0"),
    ],
)
def test_annulus_errors(args, message):
    with pytest.raises(ValueError, match=message):
        Annulus(*args)


def test_annulus_disjoint_bounds_refused():
    with pytest.raises(ValueError, match="do not overlap"):
        Annulus([0, 0], 0.1, 0.2, bounds=([1, 1], [2, 2]))


def test_permutations_uniform_chi_square():
    space = Permutations(4)
    x = space.sample(24000, np.random.default_rng(4))
    assert space.contains(x).all()
    index = {p: i for i, p in enumerate(itertools.permutations(range(4)))}
    counts = np.bincount([index[tuple(row)] for row in x], minlength=24)
    assert stats.chisquare(counts).pvalue > 1e-3


def test_permutations_fixed_first():
    space = Permutations(5, fixed_first=2)
    x = space.sample(1000, np.random.default_rng(5))
    assert (x[:, 0] == 2).all()
    assert space.contains(x).all()
    assert space.size == math.factorial(4)
    assert not space.contains([[0, 1, 2, 3, 4]])[0]
    assert not Permutations(3).contains([[0, 0, 1]])[0]
    with pytest.raises(ValueError, match="fixed_first must be in"):
        Permutations(3, fixed_first=3)


def test_finite_uniform():
    space = Finite([[0, 0], [1, 1], [2, 5]])
    x = space.sample(9000, np.random.default_rng(6))
    assert space.contains(x).all()
    counts = np.array([(x == v).all(1).sum() for v in space.values])
    assert stats.chisquare(counts).pvalue > 1e-3
    assert not space.contains([[0, 1]])[0]
    assert Finite([1.0, 2.0, 3.0]).dim == 1
    with pytest.raises(ValueError, match="non-empty"):
        Finite([])


def test_sampling_reproducible():
    a = Annulus([0, 0], 0.1, 0.3).sample(10, 42)
    b = Annulus([0, 0], 0.1, 0.3).sample(10, 42)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(TypeError, match="rng must be"):
        Box([0], [1]).sample(3, rng="seed")
